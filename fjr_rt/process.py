"""The real-time set-up of the controller manager's process and its companions (Linux).

Measured with :mod:`fjr_rt.trace` (docs/performance.md, "Real time under load"):
with only the loop thread at SCHED_FIFO, the periods a loaded machine made it miss were
not late wake-ups but steps that took 2–35 ms, almost all inside a publish, the thread off
the CPU by its own wait (a voluntary context switch), never preempted: the loop blocked on
a lock of the DDS library held by one of the process's other threads — receive, event,
flow-controller threads at normal priority, which the load preempts (priority inversion;
not the GIL: no other thread of the process runs Python while the loop steps). And the
periods it served were not all answered: the trajectory node, at normal priority in its own
process, sent its reference windows late. So, each step where the OS allows it:

- :func:`other_threads_realtime`: every other thread of the manager's process gets
  SCHED_FIFO at a lower priority (``realtime.other_threads_priority``) and the CPUs but the
  loop's: the load cannot preempt a lock holder any more, and the loop still preempts them;
  threads created later inherit the policy of the thread that creates them;
- :func:`companion_priority` / :func:`process_realtime`: ``fjr run --realtime --composed``
  starts the trajectory node and the recorder at SCHED_FIFO below that, off the loop's CPU
  (or, :data:`COMPANION_NICE`, at normal scheduling with a nice value: :func:`companion_nice`),
  and an external driver (``--hardware fjr/TopicBridge``) above it, below the loop thread:
  the loop's ``read`` waits for the driver's sample and its ``write`` is the driver's command,
  so a driver the manager's other threads could preempt (they share its CPU) would delay the
  very sample the loop waits for (:data:`COMPANION_OFFSET`).
"""

from __future__ import annotations

import os
import threading


def other_threads_realtime(priority: int, cpus: set[int], loop_cpu: int | None) -> str:
    """SCHED_FIFO ``priority`` and the CPUs of ``cpus`` but ``loop_cpu`` for the other threads.

    Every thread of the process but the calling one. Returns what was done, for the log
    (threads the OS refused are counted, not fatal).
    """
    me = threading.get_native_id()
    others = {c for c in cpus if c != loop_cpu} or set(cpus)
    done = refused = 0
    try:
        tids = [int(t) for t in os.listdir('/proc/self/task')]
    except OSError as exc:
        return f'other threads unchanged ({exc.strerror})'
    for tid in tids:
        if tid == me:
            continue
        try:
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))
            if loop_cpu is not None:
                os.sched_setaffinity(tid, others)
            done += 1
        except (OSError, AttributeError):
            refused += 1  # a thread that ended meanwhile, or not allowed
    said = f'{done} other threads SCHED_FIFO {priority}'
    if loop_cpu is not None:
        said += f' on CPU {",".join(map(str, sorted(others)))}'
    return said + (f' ({refused} refused)' if refused else '')


#: ``fjr run --realtime --composed``: the processes on the loop's critical path or its record
#: get SCHED_FIFO this much above (> 0) or below (< 0) the manager's other threads, on the
#: CPUs but the loop's: the trajectory node (its reference windows; at the start, t_0 and
#: windows 0 and 1 answer the first sample), the recorder (the bag must hold every served
#: sample however loaded the machine is) and, with ``--hardware fjr/TopicBridge``, the driver
#: (fjr's plant node). The driver *above* the manager's other threads (45 with the defaults:
#: loop 50, other threads 40): its sample publish and its command receipt are the loop's
#: ``read`` and ``write``, on the loop's critical path every period, while those threads are
#: not; at 30 they could preempt it on the CPU they share. Below the loop thread, and not at
#: its 50: side by side (docs/manager.md, "Real-time priorities") 45 did no worse than 30 on a
#: loaded machine (not measurably better either: the driver's ~50-ms stalls there are the
#: kernel's real-time throttling of that CPU, at any priority), while at 50 the stalls were
#: longer (median longest 260 ms against 51–52) and 4 of 10 runs failed.
COMPANION_OFFSET = {'trajectory': -10, 'plant': 5, 'recorder': -20}

#: ``fjr run --realtime --composed``: companions started at normal scheduling (SCHED_OTHER)
#: with this nice value, on every CPU, instead of SCHED_FIFO (a name in both: this one); empty
#: as shipped. Measured for the recorder (docs/manager.md, "Real-time priorities"; ``python -m
#: bench.hardware_study realtime DIR --recorder-scheduling fifo nice``): off SCHED_FIFO its bag
#: writing no longer takes CPU 0's real-time budget, and the driver's ~50-ms stalls of the
#: kernel's throttling vanish, but the driver graph diverged more often, not less.
COMPANION_NICE: dict[str, int] = {}
#: The nice value ``--recorder-scheduling nice`` of the benchmark gives the recorder.
RECORDER_NICE = -10


def companion_priority(name: str, other_threads_priority: int) -> int:
    """SCHED_FIFO priority of companion process ``name`` (0: normal scheduling).

    :data:`COMPANION_OFFSET` from ``other_threads_priority``, within SCHED_FIFO's 1–99.
    """
    offset = COMPANION_OFFSET.get(name)
    if offset is None or other_threads_priority <= 0 or name in COMPANION_NICE:
        return 0
    return min(99, max(1, other_threads_priority + offset))


def companion_nice(name: str, other_threads_priority: int) -> int:
    """Nice value of companion process ``name`` at normal scheduling (0: unchanged).

    :data:`COMPANION_NICE` when the manager's other threads are real-time
    (``other_threads_priority`` > 0), as :func:`companion_priority`.
    """
    return COMPANION_NICE.get(name, 0) if other_threads_priority > 0 else 0


def process_nice(nice: int) -> None:
    """Nice value ``nice`` for the calling process; quietly where refused.

    For a child between fork and exec: every thread the program creates inherits it.
    """
    try:
        os.setpriority(os.PRIO_PROCESS, 0, nice)
    except (OSError, AttributeError):
        pass  # the parent reads it back and says so


def process_realtime(priority: int, cpus: set[int] | None) -> None:
    """SCHED_FIFO ``priority`` (and ``cpus``) for the calling process; quietly where refused.

    For a child between fork and exec (``subprocess.Popen(preexec_fn=...)``): every thread
    the program creates inherits both.
    """
    try:
        if cpus:
            os.sched_setaffinity(0, cpus)
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (OSError, AttributeError):
        pass  # the parent reads the policy back and says so


def off_loop_cpus() -> set[int]:
    """The CPUs of this process but the last (the real-time loop's); all if only one."""
    cpus = sorted(os.sched_getaffinity(0))
    return set(cpus[:-1]) or set(cpus)


def describe_policy(pid: int) -> str:
    """``SCHED_FIFO 30 on CPU 0`` or ``normal scheduling``: what process ``pid`` runs with."""
    try:
        if os.sched_getscheduler(pid) != os.SCHED_FIFO:
            return 'normal scheduling (SCHED_FIFO refused)'
        prio = os.sched_getparam(pid).sched_priority
        cpus = ','.join(map(str, sorted(os.sched_getaffinity(pid))))
    except OSError as exc:
        return f'unknown ({exc.strerror})'
    return f'SCHED_FIFO {prio} on CPU {cpus}'


def describe_nice(pid: int) -> str:
    """``normal scheduling, nice -10, every CPU``: what a :func:`process_nice` child got."""
    try:
        nice = os.getpriority(os.PRIO_PROCESS, pid)
        cpus = ','.join(map(str, sorted(os.sched_getaffinity(pid))))
    except OSError as exc:
        return f'unknown ({exc.strerror})'
    return f'normal scheduling, nice {nice}, CPU {cpus}'


#: Fast DDS's publication mode variable (rmw_fastrtps): SYNCHRONOUS sends in ``publish``.
PUBLICATION_MODE_ENV = 'RMW_FASTRTPS_PUBLICATION_MODE'


def publication_env(commands_latency_critical: bool) -> dict[str, str]:
    """The real-time manager's publication mode, unless the user's environment sets one.

    ASYNCHRONOUS: a publish hands the message to the library's flow-controller thread
    (SCHED_FIFO below the loop with :func:`other_threads_realtime`) instead of sending it on
    the loop thread, where a synchronous send waits for locks that thread shares (measured:
    step p99 0.48 → 0.32 ms, no blocked publish). Not where a publish *is* the command (a
    hardware that publishes the commands, ``fjr/TopicBridge``): there the hand-over would
    add to the sample→command latency.
    """
    if commands_latency_critical or os.environ.get(PUBLICATION_MODE_ENV):
        return {}
    return {PUBLICATION_MODE_ENV: 'ASYNCHRONOUS'}
