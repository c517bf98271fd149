"""How the controller manager's process spins: lockstep slices, or real-time pacing.

Lockstep: a steady timer steps the loop for up to :data:`SLICE_S` of wall time, then lets
the executor run every other callback (the reference windows, an in-process recorder).
Real time, as ros2_control's controller manager keeps its rate: the loop thread gets
SCHED_FIFO and a CPU of its own where the OS allows (:func:`fjr_msgs_py.spin.realtime_priority`),
the garbage collector runs only between periods (a young-generation pass at most every
:data:`GC_PERIOD_S`, never inside a step), other callbacks run while the next period is more
than :data:`TICK_GUARD_S` away, and the last stretch is waited out on the clock.
"""

from __future__ import annotations

import gc
import sys
import time
from typing import Any, Callable

import rclpy
import rclpy.clock
from rclpy.executors import Executor

from fjr_msgs_py.spin import make_executor, realtime_priority

#: The manager node (:class:`fjr_manager.node.ControllerManager`), not imported here: its
#: ``main`` imports this module.
ControllerManager = Any

#: Wall bound [s] on one executor wait (stop requests are seen within it).
SPIN_PERIOD_S = 0.1
#: Lockstep: period [s] of the stepping timer and the wall time [s] of one slice of steps.
POLL_S = 0.001
SLICE_S = 0.02
#: Real time: the last stretch [s] before a period waited out without the executor.
TICK_GUARD_S = 0.0003
#: Real time: a young-generation collection every GC_PERIOD_S [s], when the next period is
#: at least GC_BUDGET_S [s] + TICK_GUARD_S away.
GC_PERIOD_S = 0.05
GC_BUDGET_S = 0.0003


def spin_manager(manager: ControllerManager, until: Callable[[], bool] = lambda: False,
                 executor: Executor | None = None) -> None:
    """Run the manager (and its hosted controllers) until it finished or ``until()``.

    ``executor``: one that already holds other nodes of the process (``fjr run --composed``);
    default a new one (:func:`fjr_msgs_py.spin.make_executor`).
    """
    own = executor is None
    executor = executor or make_executor()
    nodes = [manager, *manager.controllers]
    for node in nodes:
        executor.add_node(node)
    realtime = manager.mode == 'realtime'
    steady = rclpy.clock.Clock(clock_type=rclpy.clock.ClockType.STEADY_TIME)
    timer = None if realtime else manager.create_timer(POLL_S, lambda: _slice(manager),
                                                       clock=steady)
    gc.freeze()  # what start-up built is never collected: shorter collector pauses
    try:
        while rclpy.ok() and manager.finished is None and not until():
            if realtime and manager.started:
                _realtime(manager, executor, until)
            elif realtime:
                if not manager.ready():
                    executor.spin_once(timeout_sec=POLL_S * 10)
            else:
                executor.spin_once(timeout_sec=SPIN_PERIOD_S)
    finally:
        gc.enable()
        if getattr(manager, 'holding', None) is not None:  # on_fault = hold, now stopped
            manager.on_shutdown()
        if timer is not None:
            manager.destroy_timer(timer)
        if own:
            for node in nodes:
                executor.remove_node(node)
            executor.shutdown()


def _slice(manager: ControllerManager) -> None:
    """Lockstep: step for up to SLICE_S of wall time (or until a reference is awaited)."""
    if manager.finished is not None or (not manager.started and not manager.ready()):
        return
    deadline = time.monotonic() + SLICE_S
    while manager.finished is None and time.monotonic() < deadline and manager.step():
        pass
    manager.progress()


def _realtime(manager: ControllerManager, executor: Executor,
              until: Callable[[], bool]) -> None:
    """Real time: pace the loop on the steady clock (module docstring)."""
    p = manager.p
    if p.realtime.priority > 0 or p.realtime.pin_cpu:
        said = realtime_priority(pin_cpu=p.realtime.pin_cpu, priority=p.realtime.priority)
        print(f'controller_manager: {said}', file=sys.stderr, flush=True)
    gc.disable()  # no collector pauses inside the loop: a young-generation pass between ticks
    last_gc = time.monotonic()
    wall0 = manager.mono0_ns / 1e9  # the manager's clock: its grid and this pacing agree
    k = int((time.monotonic() - wall0) / manager.eps)
    while rclpy.ok() and manager.finished is None and not until():
        due = wall0 + k * manager.eps
        now = time.monotonic()
        remaining = due - now
        if remaining > TICK_GUARD_S + GC_BUDGET_S and now - last_gc > GC_PERIOD_S:
            gc.collect(0)
            last_gc = now
            continue
        if remaining > TICK_GUARD_S:
            executor.spin_once(timeout_sec=remaining - TICK_GUARD_S)
            continue
        while time.monotonic() < due:
            pass
        manager.step(k)
        # the next period after the sample just taken (missed ones are skipped)
        k = max(k + 1, int((time.monotonic() - wall0) / manager.eps))
        manager.progress()
