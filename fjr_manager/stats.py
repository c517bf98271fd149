"""Loop statistics and their thresholds, as ros2_control's controller manager keeps them.

:class:`LoopStats` accumulates, per step, without allocating containers (no collector
work inside the loop): the periodicity (time between successive reads), the execution time
(read start to write end), overruns, missed periods, served periods and the sample→command
latency. :meth:`LoopStats.values` gives the ``/diagnostics`` keys documented in
docs/manager.md; :func:`fjr_rt.thresholds.verdict` compares them with the thresholds.
"""

from __future__ import annotations

import math

import numpy as np

from fjr_msgs_py.chatter import CHATTER_FROM_S, CHATTER_JUMP_V

#: Latencies kept for the percentiles: the last this many periods (131 s at 1 kHz).
LATENCY_WINDOW = 1 << 17


class _Running:
    """Count, mean, variance (Welford), min and max of a stream of numbers."""

    __slots__ = ('n', 'mean', 'm2', 'min', 'max')

    def __init__(self) -> None:
        self.n, self.mean, self.m2 = 0, 0.0, 0.0
        self.min, self.max = math.inf, -math.inf

    def add(self, x: float) -> None:
        self.n += 1
        d = x - self.mean
        self.mean += d / self.n
        self.m2 += d * (x - self.mean)
        if x < self.min:
            self.min = x
        if x > self.max:
            self.max = x

    @property
    def std(self) -> float:
        return math.sqrt(self.m2 / (self.n - 1)) if self.n > 1 else 0.0


class LoopStats:
    """Statistics of a control loop (all times in ns in, ms out).

    Parameters
    ----------
    joint_names : list of str
    period_ns : int
        The nominal period.
    jump_v : float
        A change of a joint's voltage above this [V] between consecutive steps is a jump.
    chatter_from_s : float
        Jumps are counted from this long after the first sample on (the start-up transient
        is not chatter; the metrics' chattering index starts at 1 s too).
    """

    def __init__(
        self,
        joint_names: list[str],
        period_ns: int,
        jump_v: float = CHATTER_JUMP_V,
        chatter_from_s: float = CHATTER_FROM_S,
    ) -> None:
        n = len(joint_names)
        self.names = joint_names
        self.period_ns = period_ns
        self.jump_v = jump_v
        self.periodicity = _Running()
        self.execution = _Running()
        self.steps = 0
        self.served = 0
        self.served_in_time = 0
        self.missed = 0
        self.overruns = 0
        self.first_stamp: int | None = None
        self.last_stamp: int | None = None
        self._last_read: int | None = None
        self.latency = np.zeros(LATENCY_WINDOW)
        self._lat_i = 0
        self._reported_i = 0
        self.jumps = np.zeros(n, dtype=np.int64)
        self.chatter_from_ns = round(chatter_from_s * 1e9)
        self.zeroed = [0] * n
        self._v_prev = np.zeros(n)
        self._dv = np.zeros(n)

    def record(
        self,
        stamp_ns: int,
        t_read_ns: int,
        t_end_ns: int,
        latency_ns: int,
        v: np.ndarray,
        served: bool,
    ) -> None:
        """One step: its sample stamp, wall read start and write end, latency, voltages."""
        period = self.period_ns
        if self.last_stamp is not None:
            gap = round((stamp_ns - self.last_stamp) / period)
            if gap > 1:
                self.missed += gap - 1
        else:
            self.first_stamp = stamp_ns
        self.last_stamp = stamp_ns
        if self._last_read is not None:
            self.periodicity.add(t_read_ns - self._last_read)
        self._last_read = t_read_ns
        execution = t_end_ns - t_read_ns
        self.execution.add(execution)
        if execution > period:
            self.overruns += 1
        self.steps += 1
        if served:
            self.served += 1
            if latency_ns <= period:
                self.served_in_time += 1
        self.latency[self._lat_i % LATENCY_WINDOW] = latency_ns
        self._lat_i += 1
        if self.steps > 1 and stamp_ns - self.first_stamp >= self.chatter_from_ns:
            np.subtract(v, self._v_prev, out=self._dv)
            np.abs(self._dv, out=self._dv)
            self.jumps += self._dv > self.jump_v
        self._v_prev[:] = v

    def record_block(
        self, stamps_ns: np.ndarray, t_read_ns: int, each_ns: int, v: np.ndarray
    ) -> None:
        """Consecutive served steps at once, as :meth:`record` of each would count them.

        Step i read at ``t_read_ns + i * each_ns``, its execution and latency ``each_ns``;
        ``v`` (shape (B, n)) their voltages.
        """
        b = int(stamps_ns.shape[0])
        if not b:
            return
        period = self.period_ns
        if self.last_stamp is not None:
            gap = round((int(stamps_ns[0]) - self.last_stamp) / period)
            if gap > 1:
                self.missed += gap - 1
        else:
            self.first_stamp = int(stamps_ns[0])
        self.last_stamp = int(stamps_ns[-1])
        if self._last_read is not None:
            self.periodicity.add(t_read_ns - self._last_read)
        for _ in range(b - 1):
            self.periodicity.add(each_ns)
        self._last_read = t_read_ns + (b - 1) * each_ns
        for _ in range(b):
            self.execution.add(each_ns)
        if each_ns > period:
            self.overruns += b
        before = self.steps
        self.steps += b
        self.served += b
        if each_ns <= period:
            self.served_in_time += b
        self.latency[(self._lat_i + np.arange(b)) % LATENCY_WINDOW] = each_ns
        self._lat_i += b
        counted = (before + np.arange(1, b + 1) > 1) & (
            stamps_ns - self.first_stamp >= self.chatter_from_ns
        )
        dv = np.abs(np.diff(np.vstack((self._v_prev[None, :], v)), axis=0))
        self.jumps += ((dv > self.jump_v) & counted[:, None]).sum(axis=0)
        self._v_prev[:] = v[-1]

    @property
    def periods(self) -> int:
        """Periods the run spanned: the steps taken plus the missed ones."""
        return self.steps + self.missed

    def values(self, since_last: bool = False) -> dict[str, float | int | str]:
        """The statistics as ``/diagnostics`` values (keys in docs/manager.md).

        Counters and moments are of the whole run; the latency percentiles too, or, with
        ``since_last``, of the steps since the last such call (cheap enough between periods).
        """
        ms = 1e-6
        p, e = self.periodicity, self.execution
        periods = self.periods
        span_s = (
            (self.last_stamp - self.first_stamp - self.chatter_from_ns) / 1e9
            if self.steps
            else 0.0
        )
        out: dict[str, float | int | str] = {
            'periods': periods,
            'steps': self.steps,
            'missed_periods': self.missed,
            'overruns': self.overruns,
            'served_periods': self.served,
            'served_fraction': self.served / periods if periods else 0.0,
            'served_in_time_fraction': self.served_in_time / periods if periods else 0.0,
            'periodicity.mean_ms': p.mean * ms,
            'periodicity.std_ms': p.std * ms,
            'periodicity.min_ms': (p.min if p.n else 0.0) * ms,
            'periodicity.max_ms': (p.max if p.n else 0.0) * ms,
            'execution_time.mean_ms': e.mean * ms,
            'execution_time.std_ms': e.std * ms,
            'execution_time.max_ms': (e.max if e.n else 0.0) * ms,
        }
        k = min(self._lat_i - (self._reported_i if since_last else 0), LATENCY_WINDOW)
        if since_last:
            self._reported_i = self._lat_i
        if k:
            idx = np.arange(self._lat_i - k, self._lat_i) % LATENCY_WINDOW
            lat = self.latency[idx] * ms
            out.update(
                {
                    'latency.p50_ms': float(np.percentile(lat, 50)),
                    'latency.p99_ms': float(np.percentile(lat, 99)),
                    'latency.max_ms': float(lat.max()),
                }
            )
        worst = int(np.argmax(self.jumps)) if self.jumps.size else 0
        out['chatter.jumps_per_s'] = float(self.jumps[worst] / span_s) if span_s > 0 else 0.0
        out['chatter.worst_joint'] = self.names[worst] if self.names else '-'
        for j, name in enumerate(self.names):
            out[f'zeroed_periods.{name}'] = self.zeroed[j]
        return out
