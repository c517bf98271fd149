"""Shared helpers of the benchmark: timing, ROS domain, process CPU sampling, system state."""

from __future__ import annotations

import contextlib
import fcntl
import math
import os
from pathlib import Path
import platform
import re
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from typing import Any, Callable, Iterator

#: ROS_DOMAIN_IDs this benchmark may use (the project's own runs lease from 1-101 via lock
#: files in the same directory, so holding the lock keeps `fjr run` off our domain).
BENCH_DOMAINS = range(70, 80)
LOCK_DIR = Path(tempfile.gettempdir()) / 'fjr-domains'
CLK_TCK = os.sysconf('SC_CLK_TCK')


def log(msg: str) -> None:
    """Progress to stderr (stdout carries only the JSON document)."""
    print(f'[bench {time.strftime("%H:%M:%S")}] {msg}', file=sys.stderr, flush=True)


def set_ros_env(domain_id: int) -> None:
    """Localhost-only discovery and our own domain for this process and its children."""
    from fjr_bringup.rosenv import localhost_env

    localhost_env(os.environ)
    os.environ['ROS_DOMAIN_ID'] = str(domain_id)


@contextlib.contextmanager
def bench_domain() -> Iterator[int]:
    """Hold an exclusive lock on a free domain in :data:`BENCH_DOMAINS` while in use."""
    LOCK_DIR.mkdir(parents=True, exist_ok=True)
    for did in BENCH_DOMAINS:
        handle = open(LOCK_DIR / f'{did}.lock', 'w')  # noqa: SIM115 - released below
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            handle.close()
            continue
        try:
            set_ros_env(did)
            yield did
        finally:
            handle.close()
        return
    raise RuntimeError(f'no free ROS_DOMAIN_ID in {BENCH_DOMAINS.start}-{BENCH_DOMAINS.stop - 1}')


_COMPLETE = re.compile(
    r'run complete: [\d.]+ s at real time, (\d+) of (\d+) periods served, '
    r'(\d+) missed'
)


def manager_counts(log_text: str) -> dict[str, int] | None:
    """Served, periods, missed of a real-time manager's final log line (None: no such line)."""
    found = _COMPLETE.findall(log_text)
    if not found:
        return None
    served, periods, missed = map(int, found[-1])
    return {'served_periods': served, 'periods': periods, 'missed_periods': missed}


def print_on_a_domain(run: Callable[[int], dict[str, Any]]) -> int:
    """A stand-alone section's ``main``: ``run(domain)`` on a leased domain, JSON on stdout."""
    import json

    with bench_domain() as did:
        doc = run(did)
        doc['ros_domain_id'] = did
    json.dump(doc, sys.stdout, indent=1)
    sys.stdout.write('\n')
    return 0


def stop_processes(procs: list[subprocess.Popen], grace_s: float = 60.0) -> None:
    """SIGTERM every process of ``procs``, then wait for each (SIGKILL after ``grace_s``)."""
    for p in procs:
        p.terminate()
    for p in procs:
        try:
            p.wait(grace_s)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait()


def best_of(fn: Callable[[], Any], repeat: int) -> float:
    """Minimum wall time [s] of ``repeat`` calls of ``fn`` (robust to other load)."""
    best = float('inf')
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def ratio(a: float | None, b: float | None) -> float | None:
    """a / b rounded, or None when either is missing."""
    if a is None or b is None or b == 0:
        return None
    return round(a / b, 4)


def rnd(x: float | None, digits: int = 4) -> float | None:
    """Round to significant-ish digits for the JSON (None passes)."""
    if x is None:
        return None
    if x == 0 or not isinstance(x, float):
        return x
    if not math.isfinite(x):
        return None  # a figure the run did not report (JSON has no NaN)
    from math import floor, log10

    return round(x, max(0, digits - 1 - int(floor(log10(abs(x))))))


# --------------------------------------------------------------------------------------------
# System state (the machine is shared: say how loaded it was)
# --------------------------------------------------------------------------------------------


def _cpu_times() -> tuple[float, float, float]:
    """(busy, idle, steal) jiffies of all CPUs from /proc/stat."""
    with open('/proc/stat') as f:
        parts = f.readline().split()[1:]
    vals = [float(p) for p in parts]
    idle = vals[3] + vals[4]
    steal = vals[7] if len(vals) > 7 else 0.0
    busy = sum(vals[:8]) - idle - steal
    return busy, idle, steal


def steal_s_per_cpu() -> list[float]:
    """Time [s] the hypervisor stole from each CPU since boot (``/proc/stat``'s steal column,
    as :func:`_cpu_times` reads it for all CPUs together)."""
    with open('/proc/stat') as f:
        return [
            float(line.split()[8]) / CLK_TCK
            for line in f
            if line.startswith('cpu') and line[3].isdigit()
        ]


class LoadMonitor:
    """Machine-wide CPU busy fraction between :meth:`start` and :meth:`stop` (all processes)."""

    def __init__(self) -> None:
        self._t0: tuple[float, float, float] | None = None

    def start(self) -> 'LoadMonitor':
        self._t0 = _cpu_times()
        self._rusage0 = _self_cpu()
        self._w0 = time.monotonic()
        return self

    def stop(self) -> dict[str, Any]:
        assert self._t0 is not None
        b1, i1, s1 = _cpu_times()
        b0, i0, s0 = self._t0
        tot = (b1 - b0) + (i1 - i0) + (s1 - s0)
        wall = time.monotonic() - self._w0
        own = _self_cpu() - self._rusage0
        ncpu = os.cpu_count() or 1
        busy_cores = (b1 - b0) / tot * ncpu if tot else None
        return {
            'machine_busy_cores': rnd(busy_cores, 3),
            'this_benchmark_cores': rnd(own / wall, 3) if wall > 0 else None,
            'other_processes_cores': rnd(max(0.0, busy_cores - own / wall), 3)
            if busy_cores is not None and wall > 0
            else None,
            'steal_fraction': rnd((s1 - s0) / tot, 3) if tot else None,
        }


def _self_cpu() -> float:
    import resource

    s = resource.getrusage(resource.RUSAGE_SELF)
    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return s.ru_utime + s.ru_stime + c.ru_utime + c.ru_stime


def system_info() -> dict[str, Any]:
    """Host, interpreter and library versions, and the load average."""
    info: dict[str, Any] = {
        'python': platform.python_version(),
        'cpus': os.cpu_count(),
        'platform': platform.platform(),
    }
    try:
        with open('/proc/cpuinfo') as f:
            for line in f:
                if line.startswith('model name'):
                    info['cpu'] = line.split(':', 1)[1].strip()
                    break
    except OSError:
        pass
    info['loadavg_1_5_15'] = list(os.getloadavg())
    for mod in ('numpy', 'numba', 'pinocchio', 'rclpy', 'rosbags'):
        try:
            m = __import__(mod)
            info[f'{mod}_version'] = getattr(m, '__version__', 'unknown')
        except Exception:  # noqa: BLE001 - report what is there
            info[f'{mod}_version'] = None
    info['rmw_implementation'] = os.environ.get('RMW_IMPLEMENTATION', '(default)')
    return info


# --------------------------------------------------------------------------------------------
# Per-process CPU of the child processes of a run (sampled from /proc while it runs)
# --------------------------------------------------------------------------------------------


def _children_map() -> dict[int, list[int]]:
    kids: dict[int, list[int]] = {}
    for d in os.listdir('/proc'):
        if not d.isdigit():
            continue
        try:
            with open(f'/proc/{d}/stat') as f:
                stat = f.read()
        except OSError:
            continue
        ppid = int(stat[stat.rfind(')') + 2 :].split()[1])
        kids.setdefault(ppid, []).append(int(d))
    return kids


def _descendants(root: int) -> list[int]:
    kids = _children_map()
    out, todo = [], [root]
    while todo:
        p = todo.pop()
        for c in kids.get(p, []):
            out.append(c)
            todo.append(c)
    return out


def _proc_cpu_s(pid: int) -> float | None:
    try:
        with open(f'/proc/{pid}/stat') as f:
            stat = f.read()
    except OSError:
        return None
    fields = stat[stat.rfind(')') + 2 :].split()
    return (float(fields[11]) + float(fields[12])) / CLK_TCK  # utime + stime


def _node_label(pid: int) -> str | None:
    try:
        with open(f'/proc/{pid}/cmdline', 'rb') as f:
            argv = f.read().split(b'\0')
    except OSError:
        return None
    args = [a.decode(errors='replace') for a in argv if a]
    for a in args:
        if a.startswith('__node:='):
            return a.split(':=', 1)[1]
    if '-m' in args:
        i = args.index('-m')
        if i + 1 < len(args):
            return args[i + 1]
    return None


class ChildCpuSampler:
    """Samples the CPU seconds of every descendant process (labelled by ROS node name).

    ``samples[label]`` is a list of ``(monotonic_time, cpu_seconds)``; the last sample before
    a process exits bounds its total (sampling period ``period`` s).
    """

    def __init__(self, period: float = 0.1) -> None:
        self.period = period
        self.samples: dict[str, list[tuple[float, float]]] = {}
        self._labels: dict[int, str | None] = {}
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> 'ChildCpuSampler':
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        me = os.getpid()
        while not self._stop.is_set():
            now = time.monotonic()
            for pid in _descendants(me):
                if pid not in self._labels:
                    self._labels[pid] = _node_label(pid)
                label = self._labels[pid]
                if label is None:
                    continue
                cpu = _proc_cpu_s(pid)
                if cpu is not None:
                    self.samples.setdefault(label, []).append((now, cpu))
            self._stop.wait(self.period)

    def summary(self, steady_s: float | None = None) -> dict[str, Any]:
        """Total CPU seconds per node and its CPU share over the last ``steady_s`` wall seconds
        of the node's life (skipping the final 10 %: shutdown), i.e. while it was stepping."""
        out: dict[str, Any] = {}
        for label, s in sorted(self.samples.items()):
            total = s[-1][1]
            row: dict[str, Any] = {
                'cpu_s_total': rnd(total, 3),
                'lifetime_s_observed': rnd(s[-1][0] - s[0][0], 3),
            }
            if steady_s and steady_s > 0:
                t_end = s[-1][0] - 0.1 * steady_s
                t_beg = s[-1][0] - 0.9 * steady_s
                win = [p for p in s if t_beg <= p[0] <= t_end]
                if len(win) >= 2 and win[-1][0] > win[0][0]:
                    row['cpu_percent_while_stepping'] = rnd(
                        100.0 * (win[-1][1] - win[0][1]) / (win[-1][0] - win[0][0]), 3
                    )
            out[label] = row
        return out


def children_rusage_s() -> float:
    """CPU seconds (user + system) of all reaped child processes so far."""
    import resource

    c = resource.getrusage(resource.RUSAGE_CHILDREN)
    return c.ru_utime + c.ru_stime


def summarize(values: list[float]) -> dict[str, float | None]:
    """p50 / p99 / max / mean of a list (None if empty)."""
    if not values:
        return {'p50': None, 'p99': None, 'max': None, 'mean': None, 'n': 0}
    v = sorted(values)
    p99 = v[min(len(v) - 1, int(round(0.99 * (len(v) - 1))))]
    return {
        'p50': rnd(statistics.median(v)),
        'p99': rnd(p99),
        'max': rnd(v[-1]),
        'mean': rnd(statistics.fmean(v)),
        'n': len(v),
    }


def node_pid(out_dir: Path, node: str) -> int | None:
    """PID of the graph process running ``node`` for the run in ``out_dir``."""
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit():
            continue
        try:
            argv = (entry / 'cmdline').read_bytes().split(b'\0')
        except OSError:
            continue
        if f'__node:={node}'.encode() in argv and any(str(out_dir).encode() in a for a in argv):
            return int(entry.name)
    return None
