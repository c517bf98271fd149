"""The one spin/shutdown module: :func:`fjr_ros.spin.run_process` calls its hooks in order.

Each case runs a process of one node in a subprocess (its signal handlers are the process's
own), which prints every hook it reaches; a started process is recognised by its output line.
ROS_DOMAIN_ID and LOCALHOST discovery come from conftest.
"""

from __future__ import annotations

from pathlib import Path
import signal
import subprocess
import sys

import pytest

pytest.importorskip('rclpy')

ROOT = Path(__file__).resolve().parents[1]
#: Bound [s] on one process (import of rclpy on a loaded machine included).
TIMEOUT_S = 120.0

SCRIPT = """
import sys
from rclpy.node import Node
from fjr_ros.ros_params import ParameterStartupError
from fjr_ros.spin import NodeProcess, run_process

MODE = sys.argv[1]

def say(*what):
    print(*what, flush=True)

class P(NodeProcess):
    executable = 'probe'
    ticks = 0

    def build(self):
        say('build')
        if MODE == 'bad':
            raise ParameterStartupError('no good')
        self.nodes = [Node('probe')]
        if MODE == 'finish':
            self.nodes[0].create_timer(0.01, self.tick)

    def tick(self):
        self.ticks += 1

    def make_executor(self):
        say('make_executor')
        return super().make_executor()

    def spin(self, executor, until):
        say('spin')
        super().spin(executor, until)

    def exit_code(self):
        return 3 if self.ticks >= 3 else None

    def drain(self, executor, reason):
        say('drain', reason)

    def on_shutdown(self):
        say('on_shutdown')

    def close(self):
        say('close')
        return 4 if MODE == 'override' else None

sys.exit(run_process(P(), []))
"""


def _run(mode: str, stop: bool = False) -> tuple[int, list[str]]:
    proc = subprocess.Popen(
        [sys.executable, '-c', SCRIPT, mode],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    assert proc.stdout is not None
    lines = []
    try:
        for line in proc.stdout:
            lines.append(line.strip())
            if stop and line.strip() == 'spin':
                proc.send_signal(signal.SIGINT)
        return proc.wait(timeout=TIMEOUT_S), lines
    finally:
        if proc.poll() is None:
            proc.kill()


def test_a_process_that_finishes_goes_through_every_hook_in_order():
    code, lines = _run('finish')
    assert code == 3, lines
    assert lines == ['build', 'make_executor', 'spin', 'drain finished', 'on_shutdown', 'close']


def test_a_signal_ends_the_spin_and_the_clean_up_runs_with_its_name():
    code, lines = _run('wait', stop=True)
    assert code == 0, lines
    assert lines == ['build', 'make_executor', 'spin', 'drain SIGINT', 'on_shutdown', 'close']


def test_a_startup_error_is_said_and_only_close_runs():
    code, lines = _run('bad')
    assert code == 2, lines
    assert lines == ['build', 'probe: error: no good', 'close']


def test_close_may_override_the_exit_code():
    code, lines = _run('override', stop=True)
    assert code == 4, lines
    assert lines[-1] == 'close'
