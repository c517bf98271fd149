"""The plant's real-time loop (ROS-free): a sample every period of the wall clock.

Each sample is stamped with its nominal instant t_0 + k ε; a command takes effect when it
arrives, part-way through the period (as on real hardware), and 0 V replaces a command older
than ``realtime.command_timeout_s``. :func:`integrate_events` is the one definition of
integrating up to a grid instant with commands that switch part-way through a period (the
``fjr/SimPlant`` hardware's real-time read integrates with it too). The node that runs the
loop is a :class:`~fjr_plant.run.PlantRun`.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np

from fjr_hardware.interface import AppliedVoltage
from fjr_msgs_py.contract import ERROR, OK, WARN
from fjr_msgs_py.convert import NS_PER_S
from fjr_msgs_py.exit_codes import ExitCode
from fjr_plant.core import PlantCore
from fjr_plant.run import PlantRun, Timer, percentiles_ms
from fjr_robot.errors import PlantDivergedError

#: Samples whose answers are still being counted.
PENDING_SAMPLES = 1000
#: A tick this fraction of a period early still takes its sample (float rounding).
TICK_TOLERANCE = 1e-6


class AppliedRecord:
    """The voltage each motor received, kept as the plant applies commands (ROS-free).

    What :class:`fjr_hardware.interface.AppliedVoltage` reports: ∫ v dt [V s] from t_0,
    the voltage in force and since when [s after t_0]. :func:`integrate_events` updates it
    period by period from the same switches the plant integrates with.
    """

    def __init__(self, n: int) -> None:
        self.volt_seconds = np.zeros(n)
        self.volts = np.zeros(n)
        self.since_s = np.zeros(n)

    def set(self, v: np.ndarray, t: float) -> None:
        """Every motor gets ``v`` [V] from ``t`` [s] on (nothing integrated)."""
        self.volts[:] = v
        self.since_s[:] = t

    def period(self, t0: float, eps: float, switches: list[tuple[float, int, float]]) -> None:
        """Integrate one period of length ``eps`` [s] from ``t0`` [s].

        ``switches``: (offset [s], joint, volts) in time order, offsets clipped to [0, ε]
        as the plant clips them.
        """
        at = np.zeros(len(self.volts))  # where each joint's current piece started
        for off, j, volts in switches:
            off = min(max(off, 0.0), eps)
            self.volt_seconds[j] += self.volts[j] * (off - at[j])
            at[j] = off
            self.volts[j] = volts
            self.since_s[j] = t0 + off
        self.volt_seconds += self.volts * (eps - at)

    def snapshot(self, t0_ns: int) -> AppliedVoltage:
        """The record as the sample's :class:`AppliedVoltage` (stamps' clock from ``t0_ns``)."""
        return AppliedVoltage(
            self.volt_seconds.copy(),
            self.volts.copy(),
            t0_ns + np.round(self.since_s * NS_PER_S).astype(np.int64),
        )


def integrate_events(
    core: PlantCore,
    v: np.ndarray,
    events: list[tuple[float, int, float]],
    k_due: int,
    before_period: Callable[[int, np.ndarray], None] | None = None,
    after_period: Callable[[int], object] | None = None,
    applied: AppliedRecord | None = None,
) -> np.ndarray:
    """Integrate ``core`` period by period up to step ``k_due``; the voltages [V] in force then.

    Parameters
    ----------
    core : PlantCore
    v : ndarray, shape (n,)
        The voltages [V] in force at the current step.
    events : list of (time [s] since t_0, joint index, volts [V])
        Commands in time order; those before the end of an integrated period are taken from
        the list and switch within their period (:meth:`PlantCore.advance`).
    k_due : int
        The step to integrate to.
    before_period : callable, optional
        ``before_period(p, v)`` at the start of each period p; may change ``v`` in place
        (``applied`` then records such a change as a switch at the period's start).
    after_period : callable, optional
        ``after_period(p)`` once period p is integrated (e.g. the sensors sampling every
        period, read or not).
    applied : AppliedRecord, optional
        Updated with each period's switches (the voltage the motors received).

    Raises
    ------
    PlantDivergedError
        As :meth:`PlantCore.advance`; the steps integrated so far stay integrated.
    """
    eps = core.eps
    while core.k < k_due:
        p = core.k
        switches: list[tuple[float, int, float]] = []
        if before_period is not None:
            before_period(p, v)
            if applied is not None:  # e.g. 0 V by a command timeout, from the period's start
                switches += [
                    (0.0, int(j), float(v[j])) for j in np.flatnonzero(v != applied.volts)
                ]
        end = (p + 1) * eps
        n_set = len(switches)
        while events and events[0][0] < end:
            t, j, volts = events.pop(0)
            switches.append((t - p * eps, j, volts))
        v = core.advance(v, switches[n_set:])
        if applied is not None:
            applied.period(p * eps, eps, switches)
        if after_period is not None:
            after_period(p)
    return v


class RealtimeLoop:
    """Wall clock: a sample every period; commands applied on arrival, part-way through.

    Sample k is stamped ``t0 + k · period_ns`` (t0: the ROS clock when the run starts) and
    taken at the steady-clock instant ``wall0 + k ε``. A command is accepted only if it
    answers a sample this plant published and is newer than the joint's last one; it takes
    effect at its arrival, measured on the steady clock. Its latency is the arrival minus its
    sample's instant; it is *late* when it arrives after the next sample's instant. A period k
    is *served* when every joint answered sample k, *served in time* when every answer arrived
    before t_{k+1}.
    """

    def __init__(self, node: PlantRun) -> None:
        self.node = node
        n = len(node.names)
        self.t0_ns = 0
        self.wall0 = 0.0
        self.published_k = -1
        self.v = np.zeros(n)
        #: What each motor received (published with each sample: ``<joint>_applied``).
        self.applied = AppliedRecord(n)
        self.events: list[tuple[float, int, float]] = []  # (time since wall0 [s], joint, v)
        self.last_cmd_k = [-1] * n
        self.pending: dict[int, tuple[int, int]] = {}  # sample -> (answers, answers in time)
        self.served = 0
        self.served_in_time = 0
        self.missed = 0
        self.published = 0
        self.late = [0] * n
        self.answered = [0] * n
        self.stale_steps = [0] * n
        self.stale: list[str] = []
        self.latency: list[list[float]] = [[] for _ in range(n)]
        self.reported = [0] * n  # latencies already summarised in a progress report
        self.tick_lateness: list[float] = []
        self._timer: Timer | None = None
        self.started = False

    def diagnostics_stamp(self) -> int:
        """The ROS clock now [ns]."""
        return self.node.ros_now_ns()

    def start(self, now: float) -> None:
        """Start the steady timer at the control rate; its first tick takes sample 0."""
        self.started = True
        self._timer = self.node.start_timer(self.node.eps, self.tick)

    def _anchor(self) -> None:
        """At the first tick: anchor the sample grid on the timer's own schedule.

        rcl timers keep their phase, so a tick's lateness is then the executor's, not the
        timer's phase.
        """
        node = self.node
        now = time.monotonic()
        ros_now = node.ros_now_ns()
        assert self._timer is not None, 'start() first'
        until_next = self._timer.time_until_next_call() or 0
        scheduled = now + until_next / NS_PER_S - node.eps
        if not now - node.eps < scheduled <= now:
            scheduled = now
        self.wall0 = scheduled
        self.t0_ns = ros_now - round((now - scheduled) * NS_PER_S)
        self._publish(0)

    def _publish(self, k: int) -> None:
        self.node.publish_sample(
            self.t0_ns + k * self.node.period_ns, self.applied.snapshot(self.t0_ns)
        )
        self.published_k = k
        self.published += 1

    def current_step(self) -> int:
        """Index of the newest published sample."""
        return self.published_k

    def stamp_of(self, k: int) -> int:
        """Stamp [ns] of sample ``k``."""
        return self.t0_ns + k * self.node.period_ns

    def stop_all(self) -> int:
        """Emergency stop: 0 V on every motor from this instant (a switch now, in its period).

        Returns the first step whose period is at 0 V throughout: the next one.
        """
        if self.published_k < 0:
            self.v[:] = 0.0
            return 0
        arrival = time.monotonic() - self.wall0
        self.events += [(arrival, j, 0.0) for j in range(len(self.node.names))]
        return int(arrival / self.node.eps) + 1

    def zero(self, joints: list[int]) -> None:
        """0 V on these motors from now on (pending commands for them dropped)."""
        self.events = [e for e in self.events if e[1] not in joints]
        for i in joints:
            self.v[i] = 0.0

    def watchdog(self, now: float) -> None:
        """Nothing to watch: the timer drives the loop."""

    def command(self, joint: int, stamp: int, v: float) -> None:
        """Apply a command from now on, if it answers a published sample newer than the last."""
        node = self.node
        arrival = time.monotonic() - self.wall0
        k, rem = divmod(stamp - self.t0_ns, node.period_ns)
        if rem or k < 0 or k > self.published_k:
            node.reject(
                f'command from {node.names[joint]}: stamp {stamp} ns answers no '
                'sample this plant published'
            )
            return
        if k <= self.last_cmd_k[joint]:
            node.reject(f'command from {node.names[joint]}: sample {k} already answered')
            return
        self.last_cmd_k[joint] = k
        if node.estop.admits(k):
            self.events.append((arrival, joint, v))
        latency = arrival - k * node.eps
        self.latency[joint].append(latency)
        self.answered[joint] += 1
        late = latency > node.eps
        if late:
            self.late[joint] += 1
        answered, in_time = self.pending.get(k, (0, 0))
        answered, in_time = answered + 1, in_time + (not late)
        if answered == len(node.names):
            self.served += 1
            self.served_in_time += in_time == answered
            self.pending.pop(k, None)
        else:
            self.pending[k] = (answered, in_time)
        if len(self.pending) > PENDING_SAMPLES:  # samples never completed: forget the oldest
            self.pending.pop(min(self.pending))

    def tick(self) -> None:
        """The timer's tick: integrate up to the period due, publish its sample."""
        node, core = self.node, self.node.core
        if node.finished is not None:
            return
        if self.published_k < 0:
            self._anchor()
            return
        now = time.monotonic() - self.wall0
        k_due = int(now / node.eps + TICK_TOLERANCE)
        if node.n_steps:
            k_due = min(k_due, node.n_steps)
        if k_due <= core.k:
            return
        self.tick_lateness.append(now - k_due * node.eps)
        timeout = node.p.realtime.command_timeout_s
        first = core.k
        try:
            self.v = integrate_events(
                core,
                self.v,
                self.events,
                k_due,
                lambda p, v: self._timeouts(p, timeout, v),
                applied=self.applied,
            )
        except PlantDivergedError as exc:
            node.finish(ExitCode.DIVERGED, str(exc), ERROR)
            return
        self.missed += k_due - first - 1
        if node.n_steps and core.k >= node.n_steps:
            self._publish(core.k)
            node.finish(
                0,
                f'run complete: {core.t:.3f} s at real time, '
                f'{self.served} of {core.k} periods served, {self.missed} samples '
                'missed',
            )
            return
        self._publish(core.k)
        node.progress()

    def _timeouts(self, p: int, timeout: float, v: np.ndarray) -> None:
        """0 V in ``v`` for a motor whose last command answers a sample older than ``timeout``."""
        node = self.node
        stale = []
        for j, name in enumerate(node.names):
            k = max(self.last_cmd_k[j], 0)  # before a first command: from the start
            if (p - k) * node.eps > timeout:
                v[j] = 0.0
                stale.append(name)
                self.stale_steps[j] += 1
        if stale != self.stale:
            self.stale = stale
            if stale:
                node.warn(
                    f'no command within realtime.command_timeout_s = {timeout} s from '
                    f'{", ".join(stale)}: applying 0 V to its motor'
                )
            node.diagnostics(
                WARN if stale else OK,
                f'0 V (stale command): {", ".join(stale)}' if stale else 'every motor commanded',
                self.counters(),
            )

    def health(self) -> tuple[int, str]:
        """Level and message of a progress report."""
        if self.stale:
            return WARN, f'0 V (stale command): {", ".join(self.stale)}'
        return OK, 'running'

    def counters(self) -> dict[str, Any]:
        """Cumulative counters of the run, per joint where they are per joint."""
        node = self.node
        periods = node.core.k
        out: dict[str, Any] = {
            'periods': periods,
            'served_periods': self.served,
            'served_fraction': self.served / periods if periods else 0.0,
            'served_in_time_periods': self.served_in_time,
            'served_in_time_fraction': self.served_in_time / periods if periods else 0.0,
            'missed_steps': self.missed,
            'published_samples': self.published,
            'stale_command_joints': ','.join(self.stale) or '-',
        }
        for j, name in enumerate(node.names):
            out[f'skipped_samples.{name}'] = max(0, self.published - self.answered[j])
            out[f'late_commands.{name}'] = self.late[j]
            out[f'stale_command_steps.{name}'] = self.stale_steps[j]
        return out

    def stats(self, final: bool) -> dict[str, Any]:
        """Counters, plus latency [ms] per joint: whole run if ``final``, else since last."""
        out = self.counters()
        lateness: list[float] = self.tick_lateness
        out.update(percentiles_ms(lateness, 'tick_lateness'))
        self.tick_lateness = []
        everyone: list[float] = []
        for j, name in enumerate(self.node.names):
            samples = self.latency[j] if final else self.latency[j][self.reported[j] :]
            self.reported[j] = len(self.latency[j])
            out.update(percentiles_ms(samples, 'latency', f'.{name}'))
            everyone.extend(samples)
        out.update(percentiles_ms(everyone, 'latency'))
        return out
