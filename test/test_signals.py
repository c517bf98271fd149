"""Signals: node processes and the ping-pong bench stop cleanly however many signals arrive.

Real subprocesses, bounded by timeouts; a started process is recognised by an output line,
never by a sleep. ROS_DOMAIN_ID and LOCALHOST discovery come from conftest.
"""

from __future__ import annotations

from collections.abc import Iterator
import os
from pathlib import Path
import queue
import re
import signal
import subprocess
import sys
import threading
import time

import pytest

from fjr_sim.scenario import load_scenario, write_params_file

ROOT = Path(__file__).resolve().parents[1]
#: Bound [s] on start-up (import of rclpy and node construction, on a loaded machine).
START_TIMEOUT_S = 60.0
#: Bound [s] on the exit after the signals.
EXIT_TIMEOUT_S = 20.0
#: Interval [s] between the signals of a burst.
BURST_PERIOD_S = 0.002


class Output:
    """Every line a process writes (stdout and stderr merged), read by a daemon thread."""

    def __init__(self, proc: subprocess.Popen[str]) -> None:
        self.lines: list[str] = []
        self._queue: queue.Queue[str | None] = queue.Queue()
        self._eof = False
        self._thread = threading.Thread(target=self._read, args=(proc,), daemon=True)
        self._thread.start()

    def _read(self, proc: subprocess.Popen[str]) -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            self._queue.put(line)
        self._queue.put(None)

    def wait_line(self, pattern: str, timeout: float) -> re.Match[str] | None:
        """The first match of ``pattern`` in a new line; None at EOF or after ``timeout`` [s]."""
        deadline = time.monotonic() + timeout
        while not self._eof:
            try:
                line = self._queue.get(timeout=max(0.0, deadline - time.monotonic()))
            except queue.Empty:
                return None
            if line is None:
                self._eof = True
                return None
            self.lines.append(line)
            if m := re.search(pattern, line):
                return m
        return None

    def text(self) -> str:
        """Everything written so far (after the process exited: everything)."""
        self._thread.join(timeout=5.0)
        while True:
            try:
                line = self._queue.get_nowait()
            except queue.Empty:
                break
            if line is not None:
                self.lines.append(line)
        return ''.join(self.lines)


def start(argv: list[str]) -> tuple[subprocess.Popen[str], Output]:
    """Start ``argv`` in the repository root, in a process group of its own."""
    proc = subprocess.Popen(
        argv,
        cwd=ROOT,
        stdin=subprocess.DEVNULL,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        start_new_session=True,
    )
    return proc, Output(proc)


def kill_group(proc: subprocess.Popen[str]) -> None:
    """SIGKILL the process group of ``proc`` (if anything is left of it) and reap ``proc``."""
    try:
        os.killpg(proc.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    proc.wait(timeout=EXIT_TIMEOUT_S)


def send(proc: subprocess.Popen[str], how: str) -> None:
    """``SIGINT`` ... to the process; ``group:SIGINT`` to its process group."""
    target, _, name = how.rpartition(':')
    sig = getattr(signal, name)
    if target == 'group':
        os.killpg(proc.pid, sig)
    else:
        os.kill(proc.pid, sig)


def burst(proc: subprocess.Popen[str]) -> None:
    """Alternate SIGINT and SIGTERM every :data:`BURST_PERIOD_S` until ``proc`` exits.

    Bounded by :data:`EXIT_TIMEOUT_S`; signals keep arriving during the node's clean-up.
    """
    deadline = time.monotonic() + EXIT_TIMEOUT_S
    k = 0
    while proc.poll() is None and time.monotonic() < deadline:
        try:
            os.kill(proc.pid, (signal.SIGINT, signal.SIGTERM)[k % 2])
        except ProcessLookupError:
            return
        k += 1
        try:
            proc.wait(timeout=BURST_PERIOD_S)
        except subprocess.TimeoutExpired:
            pass


def wait_exit(proc: subprocess.Popen[str], out: Output, what: str) -> int:
    """The exit code of ``proc`` within :data:`EXIT_TIMEOUT_S`, else fail with its stacks.

    On a hang SIGABRT makes the process dump its Python stacks (faulthandler, which rclpy's
    EventsExecutor enables) into the output shown by the failure.
    """
    try:
        return proc.wait(timeout=EXIT_TIMEOUT_S)
    except subprocess.TimeoutExpired:
        os.kill(proc.pid, signal.SIGABRT)
        try:
            proc.wait(timeout=EXIT_TIMEOUT_S)
        except subprocess.TimeoutExpired:
            pass
        pytest.fail(f'no exit {EXIT_TIMEOUT_S} s after {what}:\n{out.text()}')


@pytest.fixture
def params_file(tmp_path: Path) -> Path:
    return write_params_file(
        load_scenario('sim1').node_params_for_graph(), tmp_path / 'params.yaml'
    )


@pytest.mark.parametrize(
    'signals',
    [
        ('SIGINT', 'SIGINT'),
        ('SIGINT', 'SIGTERM'),
        ('SIGINT', 'group:SIGINT'),  # GNU timeout: to the child, then to its group
        ('SIGTERM', 'SIGTERM', 'SIGINT'),
        ('burst',),  # SIGINT and SIGTERM every BURST_PERIOD_S until the exit: hits the clean-up
    ],
    ids=lambda s: '+'.join(s),
)
def test_trajectory_node_exits_cleanly_on_repeated_signals(params_file, signals):
    proc, out = start(
        [
            sys.executable,
            '-m',
            'fjr_controller.trajectory_node',
            '--ros-args',
            '--params-file',
            str(params_file),
            '-r',
            '__node:=trajectory',
        ]
    )
    try:
        started = out.wait_line(r'\[trajectory\]', START_TIMEOUT_S)
        assert started, f'trajectory node did not start:\n{out.text()}'
        if signals == ('burst',):
            burst(proc)
        else:
            for how in signals:
                send(proc, how)
        code = wait_exit(proc, out, '+'.join(signals))
        text = out.text()
        assert code == 0, f'exit code {code}:\n{text}'
        assert 'Traceback' not in text, text
        assert 'FATAL' not in text, text
    finally:
        kill_group(proc)


def _alive(pid: int) -> bool:
    """Whether ``pid`` is a running (not zombie) bench.pingpong process."""
    try:
        stat = Path(f'/proc/{pid}/stat').read_text()
        cmdline = Path(f'/proc/{pid}/cmdline').read_bytes()
    except (FileNotFoundError, ProcessLookupError):
        return False
    state = stat.rpartition(')')[2].split()[0]
    return state not in ('Z', 'X') and b'bench.pingpong' in cmdline


def _wait_gone(pid: int, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while _alive(pid):
        if time.monotonic() > deadline:
            return False
        time.sleep(0.05)  # poll interval
    return True


@pytest.fixture
def pingpong() -> Iterator[tuple[subprocess.Popen[str], Output, int]]:
    """A two-process ping-pong bench that would run for a minute, and its echo child's pid."""
    proc, out = start(
        [
            sys.executable,
            '-m',
            'bench.pingpong',
            '--executor',
            'events',
            '--n',
            '1000000000',
            '--timeout',
            '60',
        ]
    )
    child = None
    try:
        m = out.wait_line(r'echo process (\d+)', START_TIMEOUT_S)
        assert m, f'pingpong did not start its echo process:\n{out.text()}'
        child = int(m.group(1))
        yield proc, out, child
    finally:
        kill_group(proc)
        if child is not None and _alive(child):
            os.kill(child, signal.SIGKILL)


@pytest.mark.parametrize(
    'signals, expected',
    [
        (('group:SIGINT', 'group:SIGINT'), 128 + signal.SIGINT),
        (('SIGINT', 'SIGTERM'), 128 + signal.SIGINT),
        (('SIGTERM',), 128 + signal.SIGTERM),
        (('SIGKILL',), -signal.SIGKILL),  # the child gets PR_SET_PDEATHSIG
        (('burst',), 128 + signal.SIGINT),
    ],
    ids=lambda v: '+'.join(v) if isinstance(v, tuple) else str(v),
)
def test_pingpong_leaves_no_child_process(pingpong, signals, expected):
    proc, out, child = pingpong
    if signals == ('burst',):
        burst(proc)
    else:
        for how in signals:
            send(proc, how)
    code = wait_exit(proc, out, '+'.join(signals))
    assert code == expected, out.text()
    assert _wait_gone(child, EXIT_TIMEOUT_S), f'echo process {child} left running'
    if expected != -signal.SIGKILL:
        assert '"interrupted"' in out.text()
