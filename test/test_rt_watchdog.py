"""The CPU watchdog of real-time processes (fjr_rt/watchdog.py): a spinning SCHED_FIFO thread
is demoted to normal scheduling, a thread that sleeps is left alone, the watchdog ends with
its process. No ROS 2.
"""

from __future__ import annotations

import os
from pathlib import Path
import subprocess
import sys
import time

import pytest

from fjr_rt.watchdog import BusyMonitor, ensure_watchdog, main, thread_cpu_ns, thread_ids

ROOT = Path(__file__).resolve().parents[1]
#: Upper bound [s] on every wait below (each waits for its event, never for a time).
WAIT_S = 120.0


def test_busy_monitor_judges_only_full_windows():
    m = BusyMonitor(window_s=2.0, fraction=0.8)
    assert m.sample(0.0, {1: 0, 2: 0}) == []
    assert m.sample(1.0, {1: int(1e9), 2: int(0.1e9)}) == []  # half a window: no verdict
    busy = m.sample(2.0, {1: int(1.9e9), 2: int(0.2e9), 3: int(5e9)})
    # thread 1: 1.9 s of CPU in 2 s; 2: 10 %; 3: not there at the window's start
    assert [t for t, _ in busy] == [1]
    assert busy[0][1] == pytest.approx(0.95)
    # the window slides: from t = 1 to t = 3, thread 1 used 1.0 s (50 %) -> not busy
    assert m.sample(3.0, {1: int(2.0e9), 2: int(0.3e9)}) == []
    m.reset()
    assert m.sample(4.0, {1: int(9e9)}) == []  # afresh: no full window yet


def test_busy_monitor_bar_is_inclusive_and_per_cpu():
    m = BusyMonitor(window_s=1.0, fraction=0.8)
    m.sample(10.0, {7: 0, 8: 0})
    busy = dict(m.sample(11.0, {7: int(0.8e9), 8: int(0.79e9)}))
    assert list(busy) == [7]


def test_thread_cpu_times_of_this_process_grow():
    tids = thread_ids(os.getpid())
    assert os.getpid() in tids
    before = thread_cpu_ns(os.getpid(), os.getpid())
    t_end = time.thread_time() + 0.05
    while time.thread_time() < t_end:
        pass
    after = thread_cpu_ns(os.getpid(), os.getpid())
    assert before is not None and after is not None and after - before >= 40e6
    assert thread_cpu_ns(os.getpid(), 2**22 + 12345) is None  # no such thread
    assert thread_ids(2**22 + 12345) == []


def test_thread_cpu_time_without_schedstat_comes_from_stat(monkeypatch):
    import builtins

    from fjr_rt import watchdog

    real_open = builtins.open

    def no_schedstat(path, *args, **kwargs):
        if str(path).endswith('/schedstat'):
            raise FileNotFoundError(path)
        return real_open(path, *args, **kwargs)

    t_end = time.thread_time() + 0.05
    while time.thread_time() < t_end:
        pass
    monkeypatch.setattr(builtins, 'open', no_schedstat)
    ns = watchdog.thread_cpu_ns(os.getpid(), os.getpid())
    monkeypatch.undo()
    # clock ticks (10 ms at USER_HZ 100): within a tick or two of the thread's CPU time
    now = time.thread_time_ns()
    assert ns is not None and abs(ns - now) <= max(3e7, 0.02 * now), (ns, now)


def test_usage_errors(capsys):
    assert main([]) == 2
    assert main(['x1']) == 2
    assert main(['--help']) == 0
    assert 'python -m fjr_rt.watchdog PID' in capsys.readouterr().err


def test_switched_off_by_the_environment(monkeypatch):
    monkeypatch.setenv('FJR_RT_WATCHDOG', '0')
    assert 'off' in ensure_watchdog(1)


_SPINNER = r"""
import os, sys, time
sys.path.insert(0, {root!r})
from fjr_rt.watchdog import ensure_watchdog
try:
    os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(1))
except OSError:
    print('no-fifo', flush=True)
    sys.exit(0)
print(ensure_watchdog(), flush=True)
mode = sys.argv[1]
deadline = time.monotonic() + {wait}
if mode == 'spin':  # a thread that no longer blocks, until it is demoted
    while os.sched_getscheduler(0) == os.SCHED_FIFO:
        if time.monotonic() > deadline:
            print('never demoted', flush=True)
            sys.exit(1)
    print('demoted', flush=True)
else:  # a real-time thread that works 20 % of each period: never demoted
    end = time.monotonic() + float(sys.argv[2])
    while time.monotonic() < end:
        t = time.monotonic() + 0.002
        while time.monotonic() < t:
            pass
        time.sleep(0.008)
    print('fifo' if os.sched_getscheduler(0) == os.SCHED_FIFO else 'demoted', flush=True)
"""


def _spinner(*args: str) -> subprocess.CompletedProcess:
    code = _SPINNER.format(root=str(ROOT), wait=WAIT_S)
    return subprocess.run(
        [sys.executable, '-c', code, *args],
        capture_output=True,
        text=True,
        timeout=WAIT_S + 30,
        env={k: v for k, v in os.environ.items() if k != 'FJR_RT_WATCHDOG'},
    )


def _wait_gone(pid: int) -> None:
    deadline = time.monotonic() + WAIT_S
    while Path(f'/proc/{pid}').exists():
        if Path(f'/proc/{pid}/stat').read_text().rsplit(')', 1)[-1].split()[0] == 'Z':
            return  # ended (a zombie until its parent reaps it)
        assert time.monotonic() < deadline, f'watchdog {pid} still running'
        time.sleep(0.05)


def test_a_spinning_fifo_thread_is_demoted_and_said_so():
    r = _spinner('spin')
    if 'no-fifo' in r.stdout:
        pytest.skip('SCHED_FIFO refused here')
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert 'demoted' in r.stdout.splitlines()
    assert 'fjr_rt.watchdog: ERROR: thread' in r.stderr, r.stderr
    assert f' ({Path(sys.executable).name}) used ' in r.stderr  # `python -c`: the program
    assert 'demoted to normal scheduling (SCHED_OTHER)' in r.stderr
    pid = int(r.stdout.split('CPU watchdog pid ')[1].split()[0])
    _wait_gone(pid)  # the watchdog ended with its process


def test_a_fifo_thread_that_sleeps_every_period_is_left_alone():
    r = _spinner('periodic', '4.0')  # longer than the watchdog's 3-s window
    if 'no-fifo' in r.stdout:
        pytest.skip('SCHED_FIFO refused here')
    assert r.returncode == 0, (r.stdout, r.stderr)
    assert r.stdout.splitlines()[-1] == 'fifo', (r.stdout, r.stderr)
    assert 'fjr_rt.watchdog' not in r.stderr


def test_program_of_names_the_module_the_script_or_the_program() -> None:
    from fjr_rt.watchdog import process_name, program_of

    py = '/usr/bin/python3.11'
    assert program_of([py, '-m', 'fjr_manager.node', '--ros-args']) == 'fjr_manager.node'
    launch = [py, '-m', 'fjr_ros.launch', 'fjr_record.recorder', '--ros-args', '-r', 'x']
    assert program_of(launch) == 'fjr_record.recorder'
    assert program_of([py, '-m', 'fjr_ros.launch', '--help']) == 'fjr_ros.launch'
    assert program_of([py, '/x/examples/hardware_driver.py', '--mode', 'lockstep']) == (
        'hardware_driver.py'
    )
    assert program_of([py, '-c', 'pass']) == 'python3.11'
    assert program_of(['/usr/bin/stress-ng', '--cpu', '2']) == 'stress-ng'
    assert program_of([]) == '?'
    cmdline = Path(f'/proc/{os.getpid()}/cmdline').read_bytes().decode()
    assert process_name(os.getpid()) == program_of(cmdline.split('\0')[:-1])
    assert process_name(2**22 + 12345) == '?'  # no such process
