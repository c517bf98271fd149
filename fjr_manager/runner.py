"""How the controller manager's process spins: lockstep slices, or real-time pacing.

Lockstep: a steady timer steps the loop for up to :data:`SLICE_S` of wall time, then lets
the executor run every other callback (the reference windows, an in-process recorder).
Real time, as ros2_control's controller manager keeps its rate: the loop thread gets
SCHED_FIFO and a CPU of its own where the OS allows (:func:`fjr_ros.spin.realtime_priority`),
the process's other threads SCHED_FIFO below it on the other CPUs
(:func:`fjr_rt.process.other_threads_realtime`: no priority inversion through the
locks they share with the loop), the garbage collector runs only between periods (a
young-generation pass at most every :data:`GC_PERIOD_S`, never inside a step), other
callbacks run while the next period is more than :data:`TICK_GUARD_S` away, then the loop
sleeps to :data:`BUSY_TAIL_S` before the period and busy-waits the rest. With the
environment variable ``FJR_RT_TRACE=FILE.npz`` it records where each period went
(:mod:`fjr_rt.trace`).
"""

from __future__ import annotations

import gc
import os
import sys
import time
from typing import Any, Callable

import rclpy
import rclpy.clock
from rclpy.executors import Executor

from fjr_manager.node_params_gen import ManagerNodeParams
from fjr_ros.spin import realtime_priority, spin
from fjr_rt.process import PUBLICATION_MODE_ENV, other_threads_realtime
from fjr_rt.trace import TRACE_ENV, PacingTrace

#: The manager node (:class:`fjr_manager.node.ControllerManager`), not imported here: its
#: ``main`` imports this module.
ControllerManager = Any

#: Lockstep: period [s] of the stepping timer and the wall time [s] of one slice of steps.
POLL_S = 0.001
SLICE_S = 0.02
#: Real time: the last stretch [s] before a period waited out without the executor.
TICK_GUARD_S = 0.0003
#: Real time: a young-generation collection every GC_PERIOD_S [s], when the next period is
#: at least GC_BUDGET_S [s] + TICK_GUARD_S away.
GC_PERIOD_S = 0.05
GC_BUDGET_S = 0.0003
#: Real time: the last stretch [s] before a period busy-waited; before it the loop sleeps
#: (``time.sleep``: clock_nanosleep on the monotonic clock; a SCHED_FIFO thread has no timer
#: slack). Measured here: a FIFO thread's sleep overshoots by p50 24 µs, p99 61 µs.
BUSY_TAIL_S = 0.0001
#: Real time: the other threads' scheduling is set again this long [s] after the loop began.
RESCAN_S = 1.0
#: Real time with a hardware that paces the loop: the executor's callbacks run until this
#: long [s] before the next sample's nominal instant (its publication comes after it).
PACED_GUARD_S = 0.0001


def spin_manager(
    manager: ControllerManager,
    until: Callable[[], bool] = lambda: False,
    executor: Executor | None = None,
) -> None:
    """Run the manager (and its hosted controllers) until it finished or ``until()``.

    ``executor``: one that already holds other nodes of the process (``fjr run --composed``);
    default a new one. The loop is :func:`fjr_ros.spin.spin`'s, in lockstep its
    ``spin_once`` (the stepping timer's slices run in it), in real time the pacing.
    """
    realtime = manager.mode == 'realtime'
    steady = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
    timer = (
        None if realtime else manager.create_timer(POLL_S, lambda: _slice(manager), clock=steady)
    )

    def done() -> bool:
        return manager.finished is not None or until()

    def realtime_tick(executor: Executor) -> None:
        if manager.started:
            _realtime(manager, executor, done)
        elif not manager.ready():
            executor.spin_once(timeout_sec=POLL_S * 10)

    gc.freeze()  # what start-up built is never collected: shorter collector pauses
    try:
        spin([manager, *manager.controllers], done, executor, realtime_tick if realtime else None)
    finally:
        gc.enable()
        if getattr(manager, 'holding', None) is not None:  # on_fault = hold, now stopped
            manager.on_shutdown()
        if timer is not None:
            manager.destroy_timer(timer)


def _slice(manager: ControllerManager) -> None:
    """Lockstep: step for up to SLICE_S of wall time (or until a reference is awaited)."""
    if manager.finished is not None or (not manager.started and not manager.ready()):
        return
    deadline = time.monotonic() + SLICE_S
    # a block of steps in the compiled loop where the run allows it, else one step
    while manager.finished is None and time.monotonic() < deadline:
        ran = manager.step_block()
        if ran is None or not (ran or manager.step()):
            break  # a reference awaited
    manager.progress()


def _realtime_setup(p: ManagerNodeParams) -> Callable[[], str] | None:
    """The loop thread's (and the process's other threads') scheduling, said on stderr.

    Returns what sets the other threads again (None: they are left alone): threads the loop
    thread creates later (rclpy's EventsExecutor starts a timer thread per clock at its first
    wait) inherit the loop's priority and CPU, so the runner calls it once more after
    :data:`RESCAN_S`.
    """
    if p.realtime.priority <= 0 and not p.realtime.pin_cpu:
        return None
    cpus = set(os.sched_getaffinity(0))
    said = realtime_priority(pin_cpu=p.realtime.pin_cpu, priority=p.realtime.priority)
    others = None
    if p.realtime.priority > 0 and p.realtime.other_threads_priority > 0:
        loop_cpu = max(cpus) if p.realtime.pin_cpu and len(cpus) > 1 else None

        def others() -> str:
            return other_threads_realtime(p.realtime.other_threads_priority, cpus, loop_cpu)

        said += '; ' + others()
    mode = os.environ.get(PUBLICATION_MODE_ENV, '')
    print(
        f'controller_manager: {said}; {PUBLICATION_MODE_ENV}={mode or "(unset)"}',
        file=sys.stderr,
        flush=True,
    )
    return others


def _trace(manager: ControllerManager) -> PacingTrace | None:
    """The pacing trace of :data:`~fjr_rt.trace.TRACE_ENV` (None: not asked for)."""
    path = os.environ.get(TRACE_ENV, '')
    if not path:
        return None
    trace = PacingTrace(path)
    loop = manager.loop
    for name in ('read', 'update', 'write'):
        setattr(loop, name, trace.timed(name, getattr(loop, name)))
    manager.publish_step = trace.timed('publish', manager.publish_step)  # type: ignore[method-assign]
    return trace


def _realtime(manager: ControllerManager, executor: Executor, until: Callable[[], bool]) -> None:
    """Real time: pace the loop on the steady clock (module docstring).

    A hardware whose ``read`` waits for its own sample clock (``paces_loop``: fjr/TopicBridge)
    is read as soon as its next sample is due, one period after the last sample's stamp
    (less :data:`PACED_GUARD_S`), with no sleep of the manager's own: the loop follows the
    driver's clock instead of beating against it; the executor's callbacks (reference
    windows) run at least once per period.
    """
    rescan = _realtime_setup(manager.p)
    rescan_at = time.monotonic() + RESCAN_S
    trace = _trace(manager)
    paced = bool(getattr(manager.hardware, 'paces_loop', False))
    stats = manager.loop.stats
    eps = manager.eps
    gc.disable()  # no collector pauses inside the loop: a young-generation pass between ticks
    last_gc = time.monotonic()
    wall0 = manager.mono0_ns / 1e9  # the manager's clock: its grid and this pacing agree
    k = int((time.monotonic() - wall0) / eps)
    spun = False
    try:
        while rclpy.ok() and manager.finished is None and not until():
            guard = PACED_GUARD_S if paced else TICK_GUARD_S
            if paced:  # the next sample's nominal instant on the manager's clock
                due = (
                    wall0
                    if stats.last_stamp is None
                    else wall0 + (stats.last_stamp - manager.ros0_ns) / 1e9 + eps
                )
            else:
                due = wall0 + k * eps
            now = time.monotonic()
            remaining = due - now
            if remaining > TICK_GUARD_S + GC_BUDGET_S and now - last_gc > GC_PERIOD_S:
                t0 = time.monotonic_ns()
                gc.collect(0)
                last_gc = now
                if trace is not None:
                    trace.gc += time.monotonic_ns() - t0
                continue
            if remaining > guard:
                t0 = time.monotonic_ns()
                executor.spin_once(timeout_sec=remaining - guard)
                spun = True
                if trace is not None:
                    trace.spun(t0, time.monotonic_ns(), round((remaining - guard) * 1e9))
                continue
            t0 = time.monotonic_ns()
            if paced and not spun:  # no time left this period: the callbacks, not waiting
                executor.spin_once(timeout_sec=0)
            if not paced:
                if remaining > BUSY_TAIL_S:  # clock_nanosleep, then the wake-up jitter busy
                    time.sleep(remaining - BUSY_TAIL_S)
                while time.monotonic() < due:
                    pass
            before = trace.os_now() if trace is not None else None
            start = time.monotonic_ns()
            manager.step(k)
            spun = False
            step_end = time.monotonic_ns()
            k_done = k
            # the next period after the sample just taken (missed ones are skipped)
            k = max(k + 1, int((time.monotonic() - wall0) / eps))
            manager.progress()
            if rescan is not None and time.monotonic() > rescan_at:
                print(f'controller_manager: again, {rescan()}', file=sys.stderr, flush=True)
                rescan = None
            if trace is not None and before is not None:
                trace.step(
                    k_done,
                    round(due * 1e9),
                    start,
                    step_end,
                    time.monotonic_ns(),
                    start - t0,
                    before,
                    all(manager.loop.answered),
                )
    finally:
        if trace is not None:
            trace.save()
