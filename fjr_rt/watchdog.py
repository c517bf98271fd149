"""A real-time process that spins must not keep its CPU: an out-of-process CPU watchdog.

A SCHED_FIFO thread that stops blocking owns its CPU: nothing of normal priority runs there
any more -- not the shell, not ``ps``, not the kernel's per-CPU workers, which a process's exit
waits for. Seen once (session notes, a graph-tier run): a real-time run's manager, recorder and
trajectory node, orphaned, each used 100 % of a CPU at SCHED_FIFO; the machine hung for 40 min,
SIGKILL could not finish them, and demoting their threads to SCHED_OTHER ended it at once.
The kernel's throttling (``sched_rt_runtime_us``) did not save it, and ``RLIMIT_RTTIME`` would
not either: a thread that spins on a lock with short sleeps blocks now and then.

So every fjr process that goes real time starts one watchdog (:func:`ensure_watchdog`):
``python -m fjr_rt.watchdog PID``, a process of its own (a thread would need the GIL, which a
spinning extension may hold), sleeping :data:`SAMPLE_S` at a time at SCHED_FIFO
:data:`WATCHDOG_PRIORITY` on the CPUs but the last (the control loop's; all of them if only one),
so it runs whatever spins. Each sample it reads every thread's CPU time
(``/proc/PID/task/TID/schedstat``: no lock of the watched process's memory). A thread that is
real-time and used :data:`BUSY_FRACTION` of a CPU over the last :data:`WINDOW_S` -- an fjr
real-time thread sleeps every period (measured: the manager's loop thread at most 50 %, the
recorder 27 %) -- gets every thread of its
process demoted to normal scheduling (``SCHED_OTHER``), said on the process's stderr (its
log). The process goes on: what it does then is its own to judge (the manager's deadline
and thresholds, the driver's stale-command watchdog: 0 V). The watchdog ends when the
process ends; SIGINT and SIGTERM do not stop it (a run stopped with Ctrl-C is when a
process's shutdown could spin). ``FJR_RT_WATCHDOG=0`` starts none.
"""

from __future__ import annotations

from collections import deque
from dataclasses import dataclass, field
import os
import signal
import subprocess
import sys
import time

#: Seconds between two samples of the watched threads' CPU times.
SAMPLE_S = 0.25
#: Seconds [s] over which a thread's CPU use is judged.
WINDOW_S = 3.0
#: Fraction of one CPU over :data:`WINDOW_S` from which a real-time thread is spinning.
BUSY_FRACTION = 0.9
#: SCHED_FIFO priority of the watchdog (above every fjr thread: the loop's default is 50).
WATCHDOG_PRIORITY = 99
#: Environment variable: ``0`` starts no watchdog.
WATCHDOG_ENV = 'FJR_RT_WATCHDOG'
#: The scheduling policies the watchdog judges (the others cannot starve a CPU).
REALTIME_POLICIES = frozenset({os.SCHED_FIFO, os.SCHED_RR})

_started: dict[int, subprocess.Popen] = {}  # pid of this process -> its watchdog


@dataclass
class BusyMonitor:
    """Which threads used at least ``fraction`` of a CPU over the last ``window_s``.

    Pure: :meth:`sample` gets the time and every thread's CPU time; no process is read here.
    """

    window_s: float = WINDOW_S
    fraction: float = BUSY_FRACTION
    _history: deque[tuple[float, dict[int, int]]] = field(default_factory=deque)

    def sample(self, t_s: float, cpu_ns: dict[int, int]) -> list[tuple[int, float]]:
        """Add a sample; return ``(tid, fraction of a CPU)`` of every thread over the bar.

        Parameters
        ----------
        t_s : float
            Monotonic time of the sample [s].
        cpu_ns : dict of int to int
            Thread id -> CPU time used since it started [ns].

        Returns
        -------
        list of (int, float)
            Threads present at both ends of a full window, with the fraction of one CPU each
            used over it, where that is at least :attr:`fraction`; empty until a full window.
        """
        self._history.append((t_s, dict(cpu_ns)))
        while len(self._history) > 1 and t_s - self._history[1][0] >= self.window_s:
            self._history.popleft()
        t0, first = self._history[0]
        span = t_s - t0
        if span < self.window_s:
            return []
        busy = []
        for tid, now in cpu_ns.items():
            if tid in first:
                used = (now - first[tid]) / 1e9 / span
                if used >= self.fraction:
                    busy.append((tid, used))
        return busy

    def reset(self) -> None:
        """Forget every sample (after a demotion: judge afresh)."""
        self._history.clear()


def thread_ids(pid: int) -> list[int]:
    """The thread ids of process ``pid`` (empty once it is gone)."""
    try:
        return [int(t) for t in os.listdir(f'/proc/{pid}/task')]
    except OSError:
        return []


def thread_cpu_ns(pid: int, tid: int) -> int | None:
    """CPU time [ns] thread ``tid`` of ``pid`` used (None: gone or unreadable).

    ``schedstat`` (nanoseconds); where the kernel has none, ``stat``'s utime + stime (clock
    ticks).
    """
    base = f'/proc/{pid}/task/{tid}'
    try:
        with open(f'{base}/schedstat', 'rb') as f:
            return int(f.read().split()[0])
    except (OSError, ValueError, IndexError):
        pass
    try:
        with open(f'{base}/stat', 'rb') as f:
            fields = f.read().decode(errors='replace').rsplit(')', 1)[-1].split()
        return (int(fields[11]) + int(fields[12])) * 1_000_000_000 // os.sysconf('SC_CLK_TCK')
    except (OSError, ValueError, IndexError):
        return None


def is_realtime(tid: int) -> bool:
    """Whether thread ``tid`` runs at a real-time policy (False when gone)."""
    try:
        return os.sched_getscheduler(tid) in REALTIME_POLICIES
    except OSError:
        return False


def demote(pid: int) -> int:
    """Every thread of ``pid`` to normal scheduling (SCHED_OTHER); returns how many changed."""
    done = 0
    for tid in thread_ids(pid):
        try:
            if os.sched_getscheduler(tid) in REALTIME_POLICIES:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                done += 1
        except OSError:
            pass  # ended meanwhile
    return done


def _start_time(pid: int) -> str | None:
    """Field 22 of ``/proc/PID/stat`` (start time): tells a reused pid from the watched one.

    None once the process is gone or has ended (a zombie, until its parent reaps it: a
    parent that reads the process's stderr to its end waits for the watchdog to close it).
    """
    try:
        with open(f'/proc/{pid}/stat', 'rb') as f:
            text = f.read().decode(errors='replace')
    except OSError:
        return None
    fields = text.rsplit(')', 1)[-1].split()
    if len(fields) < 20 or fields[0] in ('Z', 'X', 'x'):
        return None
    return fields[19]


def _thread_name(pid: int, tid: int) -> str:
    try:
        with open(f'/proc/{pid}/task/{tid}/comm', 'rb') as f:
            return f.read().decode(errors='replace').strip()
    except OSError:
        return '?'


def process_name(pid: int) -> str:
    """What process ``pid`` runs (:func:`program_of` its command line); ``'?'`` unreadable."""
    try:
        with open(f'/proc/{pid}/cmdline', 'rb') as f:
            argv = [a.decode(errors='replace') for a in f.read().split(b'\0') if a]
    except OSError:
        return '?'
    return program_of(argv)


def program_of(argv: list[str]) -> str:
    """The module of ``python -m MODULE``, the script of ``python SCRIPT``, else the program.

    ``python -m fjr_ros.launch MODULE …`` (how fjr's graph starts a node): MODULE. ``'?'`` for
    an empty command line (a process that ended).
    """
    if not argv:
        return '?'
    program = os.path.basename(argv[0])
    if '-m' in argv[:-1]:
        i = argv.index('-m') + 1
        rest = [a for a in argv[i + 1 : i + 2] if not a.startswith('-')]
        return rest[0] if argv[i] == 'fjr_ros.launch' and rest else argv[i]
    if program.startswith('python') and len(argv) > 1 and not argv[1].startswith('-'):
        return os.path.basename(argv[1])
    return program


def _say(text: str) -> None:
    try:
        os.write(2, (text + '\n').encode())
    except OSError:
        pass


def watch(
    pid: int,
    sample_s: float = SAMPLE_S,
    window_s: float = WINDOW_S,
    fraction: float = BUSY_FRACTION,
) -> int:
    """Watch process ``pid`` until it ends (module docstring); returns how often it demoted."""
    started = _start_time(pid)
    name = process_name(pid)
    monitor = BusyMonitor(window_s, fraction)
    demotions = 0
    while started is not None and _start_time(pid) == started:
        cpu = {}
        for tid in thread_ids(pid):
            ns = thread_cpu_ns(pid, tid)
            if ns is not None:
                cpu[tid] = ns
        spinning = [(t, u) for t, u in monitor.sample(time.monotonic(), cpu) if is_realtime(t)]
        if spinning:
            tid, used = max(spinning, key=lambda tu: tu[1])
            n = demote(pid)
            demotions += 1
            monitor.reset()
            _say(
                f'fjr_rt.watchdog: ERROR: thread {tid} ({_thread_name(pid, tid)}) of process '
                f'{pid} ({name}) used {100 * used:.0f} % of a CPU for {window_s:g} s at real-time '
                f'priority (a thread that no longer blocks); {n} thread(s) of the process '
                'demoted to normal scheduling (SCHED_OTHER)'
            )
        time.sleep(sample_s)
    return demotions


def _own_priority() -> None:
    """SCHED_FIFO :data:`WATCHDOG_PRIORITY` on the CPUs but the last, where the OS allows."""
    try:
        cpus = sorted(os.sched_getaffinity(0))
        if len(cpus) > 1:
            os.sched_setaffinity(0, set(cpus[:-1]))
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(WATCHDOG_PRIORITY))
    except (OSError, AttributeError):
        pass  # at normal priority it still demotes whatever lets it run


def _normal_scheduling() -> None:
    """In the watchdog's child, before exec: start at normal priority on every CPU."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass
    try:
        os.sched_setaffinity(0, range(os.cpu_count() or 1))
    except (OSError, AttributeError, ValueError):
        pass  # a CPU set the process may not leave: the inherited one


def ensure_watchdog(pid: int | None = None) -> str:
    """Start the watchdog of this process (once; before it goes real time, ideally).

    Returns what was done, for the log: ``CPU watchdog pid N``, ``CPU watchdog off
    (FJR_RT_WATCHDOG=0)`` or why it could not start. The watchdog starts at normal priority
    on every CPU (whatever the calling thread has), then takes its own.
    """
    me = os.getpid() if pid is None else pid
    for watched, proc in list(_started.items()):  # reap the watchdogs whose process ended
        if watched != me and proc.poll() is not None:
            del _started[watched]
    if os.environ.get(WATCHDOG_ENV, '1') == '0':
        return f'CPU watchdog off ({WATCHDOG_ENV}=0)'
    running = _started.get(me)
    if running is not None and running.poll() is None:
        return f'CPU watchdog pid {running.pid}'
    try:
        proc = subprocess.Popen(
            [sys.executable, '-m', 'fjr_rt.watchdog', str(me)],
            stdin=subprocess.DEVNULL,
            stdout=subprocess.DEVNULL,
            start_new_session=True,  # not the terminal's Ctrl-C
            preexec_fn=_normal_scheduling,
            close_fds=True,
        )
    except OSError as exc:
        return f'no CPU watchdog ({exc.strerror})'
    _started[me] = proc
    return f'CPU watchdog pid {proc.pid}'


def main(argv: list[str] | None = None) -> int:
    """``python -m fjr_rt.watchdog PID``: watch PID until it ends (module docstring)."""
    args = sys.argv[1:] if argv is None else argv
    if len(args) != 1 or not args[0].isdigit():
        print(
            'usage: python -m fjr_rt.watchdog PID\n\n'
            + (__doc__ or '').split('\n\n')[2].replace('\n', ' '),
            file=sys.stderr,
        )
        return 0 if args and args[0] in ('-h', '--help') else 2
    for s in (signal.SIGINT, signal.SIGTERM):
        signal.signal(s, signal.SIG_IGN)
    _own_priority()
    watch(int(args[0]))
    return 0


if __name__ == '__main__':
    sys.exit(main())
