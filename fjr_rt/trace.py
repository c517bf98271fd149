"""Where a real-time loop's periods go: a per-period trace of the pacing (ROS-free).

Opt-in diagnostics of the real-time runner (:mod:`fjr_manager.runner`): with the
environment variable :data:`TRACE_ENV` set to a file name, the runner records, for every
step, what the loop thread did since the previous step began — the executor's callbacks
(``spin_once``: wall time, and how far the last one overshot its timeout), garbage
collection, the busy-wait tail, the step itself, the progress report — and what the OS did
to the thread meanwhile: its CPU time, its run-queue delay (``/proc/thread-self/schedstat``:
runnable but not running, i.e. preempted) and its voluntary and involuntary context switches
(``getrusage(RUSAGE_THREAD)``). Off-CPU time that is neither run-queue delay nor a wait the
loop asked for is time blocked on something (a lock, the GIL, a page fault).

At the end the trace is saved as a NumPy ``.npz`` (one array per column, :data:`COLUMNS`, ns)
and :func:`summarise` attributes each late step (a step that began more than one period
after its predecessor's period: the periods between were missed) to its largest cause.
"""

from __future__ import annotations

import os
import resource
import time
from typing import Any

import numpy as np

#: Environment variable: the ``.npz`` file the real-time runner writes its trace to.
TRACE_ENV = 'FJR_RT_TRACE'
#: Columns of the trace [ns, or counts], one row per step.
COLUMNS = (
    'k',
    'due',
    'start',
    'step_end',
    'end',
    'spin',
    'spin_overshoot',
    'n_spin',
    'gc',
    'busy',
    'cpu',
    'run_delay',
    'nivcsw',
    'nvcsw',
    'step_cpu',
    'step_run_delay',
    'step_nivcsw',
    'step_nvcsw',
    'read',
    'update',
    'write',
    'publish',
    'served',
)
#: Rows kept (a ring: the last this many steps).
ROWS = 1 << 19


class PacingTrace:
    """Per-step pacing record of the loop thread (module docstring); create it on that thread."""

    def __init__(self, path: str) -> None:
        self.path = path
        self.rows = np.zeros((ROWS, len(COLUMNS)), dtype=np.int64)
        self.i = 0
        self.col = {c: j for j, c in enumerate(COLUMNS)}
        try:
            self._fd: int | None = os.open('/proc/thread-self/schedstat', os.O_RDONLY)
        except OSError:
            self._fd = None
        self.spin = self.spin_overshoot = self.n_spin = self.gc = self.busy = 0
        self._mark = self.os_now()
        self.phase = {'read': 0, 'update': 0, 'write': 0, 'publish': 0}

    def timed(self, name: str, call: Any) -> Any:
        """``call`` wrapped: its wall time [ns] added to phase ``name`` of the step."""
        phase = self.phase

        def wrapper(*args: Any, **kwargs: Any) -> Any:
            t0 = time.monotonic_ns()
            try:
                return call(*args, **kwargs)
            finally:
                phase[name] += time.monotonic_ns() - t0

        return wrapper

    def os_now(self) -> tuple[int, int, int, int]:
        """(thread CPU time, run-queue delay, involuntary, voluntary switches) now."""
        delay = 0
        if self._fd is not None:
            delay = int(os.pread(self._fd, 128, 0).split()[1])
        ru = resource.getrusage(resource.RUSAGE_THREAD)
        return time.thread_time_ns(), delay, ru.ru_nivcsw, ru.ru_nvcsw

    def spun(self, t0: int, t1: int, timeout_ns: int) -> None:
        """One ``spin_once`` from ``t0`` to ``t1`` [ns] asked to wait at most ``timeout_ns``."""
        self.spin += t1 - t0
        self.n_spin += 1
        self.spin_overshoot = max(self.spin_overshoot, t1 - t0 - timeout_ns)

    def step(
        self,
        k: int,
        due: int,
        start: int,
        step_end: int,
        end: int,
        busy: int,
        before_step: tuple[int, int, int, int],
        served: bool,
    ) -> None:
        """A step of period ``k``: due, started, stepped, reported [ns]; ``busy`` waited.

        ``before_step``: :meth:`os_now` when the step began; ``served``: every controller
        answered.
        """
        now = self.os_now()
        r = self.rows[self.i % ROWS]
        m = self._mark
        r[:] = (
            k,
            due,
            start,
            step_end,
            end,
            self.spin,
            self.spin_overshoot,
            self.n_spin,
            self.gc,
            busy,
            before_step[0] - m[0],
            before_step[1] - m[1],
            before_step[2] - m[2],
            before_step[3] - m[3],
            now[0] - before_step[0],
            now[1] - before_step[1],
            now[2] - before_step[2],
            now[3] - before_step[3],
            *self.phase.values(),
            served,
        )
        for name in self.phase:
            self.phase[name] = 0
        self.i += 1
        self.spin = self.spin_overshoot = self.n_spin = self.gc = 0
        self._mark = now

    def save(self) -> None:
        """Write the trace (the last :data:`ROWS` steps, in order) to :attr:`path`."""
        n = min(self.i, ROWS)
        idx = np.arange(self.i - n, self.i) % ROWS
        data = self.rows[idx]
        columns: dict[str, Any] = {c: data[:, j] for j, c in enumerate(COLUMNS)}
        np.savez(self.path, **columns)
        if self._fd is not None:
            os.close(self._fd)
            self._fd = None


def summarise(trace: Any, period_ns: int) -> dict[str, Any]:
    """Attribute the missed periods of a saved trace to their largest cause.

    Periods are missed after step i when the next step's period index jumps by more than
    one: step i ended after the next period began. Why, from row i: it woke late —
    ``spin_overshoot`` (an executor callback ran past its timeout), ``gc``, ``late_wake``
    (none of these: the sleep's timer fired late, e.g. the virtual CPU descheduled by the
    host) — or took long:
    ``compute`` (its CPU time, and the progress report's), ``preempted`` (run-queue delay,
    before or inside the step), ``blocked`` (off the CPU by its own wait inside the step: a
    lock, a full buffer), ``unaccounted`` (neither running, runnable nor switched out in
    the kernel's view: the virtual CPU descheduled by the host, or interrupts). Returns the
    missed periods by cause and percentiles [ms] of the parts.
    """
    t = {c: np.asarray(trace[c]) for c in COLUMNS}
    if t['k'].size < 2:
        return {'steps': int(t['k'].size)}
    gap = np.diff(t['k'])
    i = np.flatnonzero(gap > 1)
    step = t['step_end'] - t['start']
    residual = np.maximum(step - t['step_cpu'] - t['step_run_delay'], 0)
    voluntary = t['step_nvcsw'] > 0
    overshoot = np.maximum(t['spin_overshoot'] - t['run_delay'], 0)
    late = t['start'] - t['due']
    parts = {
        # a callback past its timeout; time preempted meanwhile counts as preempted
        'spin_overshoot': overshoot[i],
        'gc': t['gc'][i],
        # woke late for no reason above: the sleep's timer fired late (the host, interrupts)
        'late_wake': np.maximum(late - overshoot - t['gc'] - t['run_delay'], 0)[i],
        'compute': (t['step_cpu'] + t['end'] - t['step_end'])[i],
        'preempted': (t['run_delay'] + t['step_run_delay'])[i],
        'blocked': np.where(voluntary, residual, 0)[i],
        'unaccounted': np.where(voluntary, 0, residual)[i],
    }
    names = list(parts)
    table = np.stack([parts[n] for n in names])
    cause = np.argmax(table, axis=0) if i.size else np.zeros(0, dtype=int)
    missed = gap[i] - 1
    ms = 1e-6

    def pct(x: np.ndarray) -> dict[str, float]:
        if x.size == 0:
            return {}
        return {
            'p50_ms': round(float(np.percentile(x, 50)) * ms, 4),
            'p99_ms': round(float(np.percentile(x, 99)) * ms, 4),
            'max_ms': round(float(x.max()) * ms, 4),
        }

    unserved = t['k'][t['served'] == 0] - t['k'][0]
    return {
        'steps': int(t['k'].size),
        'missed_periods': int(missed.sum()),
        'late_steps': int(i.size),
        'missed_periods_by_cause': {n: int(missed[cause == j].sum()) for j, n in enumerate(names)},
        'late_step_parts_ms': {n: pct(parts[n]) for n in names},
        'unserved_steps': int(unserved.size),
        'unserved_in_first_s': int((unserved < 1_000_000_000 // period_ns).sum()),
        'wake_late_ms': pct(late),
        'step_ms': pct(step[1:-1]),
        'publish_ms': pct(t['publish'][1:-1]),
        'step_blocked_steps': int(voluntary.sum()),
        'step_preempted_steps': int((t['step_run_delay'] > 0).sum()),
        'period_ns': period_ns,
    }
