"""Investigation: bare rclpy + Fast DDS round trip, without any fjr code.

``python -m bench.pingpong [--executor single|events] [--inproc] [--n N]`` runs an echo node
(subscribes ``/bench_ping``, republishes on ``/bench_pong``) and a client that sends the next
JointState as soon as the previous echo arrives, with the project's STREAM_QOS. Prints one JSON
line: round-trip p50/p99/max [ms] and round trips per second. ``--inproc`` puts both nodes in
one process on one executor (the composed case); otherwise the echo runs in a child process.
The caller must set ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE (bench.common.bench_domain).

No echo process outlives the client, however the client ends: it stops the child in a
``finally`` (SIGTERM, then SIGKILL), and the child gets SIGTERM from the kernel when the client
dies (PR_SET_PDEATHSIG). SIGINT/SIGTERM only stop the spin loops (rclpy's handlers are not
installed), so both processes clean up and the client still prints its JSON line; it then
exits 128 + the signal number. Both loops use ``spin_once``: ``EventsExecutor.spin()`` of
rclpy 7.1.5 busy-loops at 100 % CPU without delivering messages.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import time
from types import FrameType

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from sensor_msgs.msg import JointState

from fjr_msgs_py.contract import STREAM_QOS
from fjr_ros.ros import qos_profile
from fjr_ros.spin import make_executor

#: prctl(2) option: signal sent to this process when its parent dies (Linux).
PR_SET_PDEATHSIG = 1
#: Wait [s] for the echo process to exit after SIGTERM before SIGKILL.
CHILD_GRACE_S = 5.0


class StopFlag:
    """SIGINT/SIGTERM handler that only records the signal; the spin loops poll it."""

    def __init__(self) -> None:
        self.signum = 0

    def __call__(self, signum: int, frame: FrameType | None) -> None:
        self.signum = self.signum or signum

    def install(self) -> StopFlag:
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, self)
        return self

    @staticmethod
    def ignore() -> None:
        # SIG_IGN survives interpreter finalization (Python handlers are reset to SIG_DFL).
        for s in (signal.SIGINT, signal.SIGTERM):
            signal.signal(s, signal.SIG_IGN)


def _die_with_parent(parent: int) -> None:
    """In the echo child, before exec: SIGTERM when the client dies, however it dies."""
    try:
        import ctypes

        libc = ctypes.CDLL('libc.so.6', use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM)
    except OSError:
        pass
    if os.getppid() != parent:  # the client died before prctl took effect
        os.kill(os.getpid(), signal.SIGTERM)


def start_echo(executor: str) -> subprocess.Popen[bytes]:
    """The echo process, tied to this one's life."""
    parent = os.getpid()
    return subprocess.Popen(
        [sys.executable, '-m', 'bench.pingpong', 'echo', '--executor', executor],
        env=dict(os.environ),
        stdin=subprocess.DEVNULL,
        preexec_fn=lambda: _die_with_parent(parent),
    )


def stop_echo(child: subprocess.Popen[bytes]) -> None:
    """SIGTERM the echo process, SIGKILL it after :data:`CHILD_GRACE_S`, and reap it."""
    if child.poll() is not None:
        return
    child.terminate()
    try:
        child.wait(CHILD_GRACE_S)
    except subprocess.TimeoutExpired:
        child.kill()
        child.wait()


class Echo(Node):
    def __init__(self) -> None:
        super().__init__('bench_echo')
        qos = qos_profile(STREAM_QOS)
        self.pub = self.create_publisher(JointState, '/bench_pong', qos)
        self.create_subscription(JointState, '/bench_ping', self._on_ping, qos)

    def _on_ping(self, msg: JointState) -> None:
        self.pub.publish(msg)


class Client(Node):
    def __init__(self, n: int) -> None:
        super().__init__('bench_client')
        qos = qos_profile(STREAM_QOS)
        self.n = n
        self.pub = self.create_publisher(JointState, '/bench_ping', qos)
        self.create_subscription(JointState, '/bench_pong', self._on_pong, qos)
        self.rtt: list[float] = []
        self.k = 0
        self.sent_at = 0.0
        self.done = False
        self.started = False
        self.msg = JointState(
            name=['joint1', 'joint2', 'joint3'],
            position=[0.1, 0.2, 0.3],
            velocity=[0.1, 0.2, 0.3],
            effort=[0.1, 0.2, 0.3],
        )
        self.timer = self.create_timer(0.05, self._start)

    def _start(self) -> None:
        if self.started:
            if time.monotonic() - self.sent_at > 0.5:  # lost during discovery: resend
                self._send()
            return
        if self.pub.get_subscription_count() >= 1 and self.count_publishers('/bench_pong') >= 1:
            self.started = True
            self._send()

    def _send(self) -> None:
        self.msg.header.stamp.sec = self.k
        self.sent_at = time.monotonic()
        self.pub.publish(self.msg)

    def _on_pong(self, msg: JointState) -> None:
        if msg.header.stamp.sec != self.k:
            return
        now = time.monotonic()
        if self.k >= 50:  # warm-up excluded
            self.rtt.append(now - self.sent_at)
        self.k += 1
        if self.k >= self.n + 50:
            self.done = True
            return
        self._send()


def run_echo(kind: str, stop: StopFlag) -> int:
    """The echo role: spin until SIGINT/SIGTERM or shutdown."""
    ex = make_executor(kind)
    echo = Echo()
    ex.add_node(echo)
    try:
        while not stop.signum and rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
    except ExternalShutdownException:
        pass
    finally:
        ex.remove_node(echo)
        ex.shutdown()
        echo.destroy_node()
    return 0


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('role', nargs='?', default='client', choices=('client', 'echo'))
    ap.add_argument('--executor', default='single', choices=('single', 'events'))
    ap.add_argument('--inproc', action='store_true')
    ap.add_argument(
        '--echo-executor',
        choices=('single', 'events'),
        help='executor of the echo process (default: --executor)',
    )
    ap.add_argument('--n', type=int, default=2000)
    ap.add_argument('--timeout', type=float, default=120.0)
    args = ap.parse_args()
    stop = StopFlag().install()
    rclpy.init(signal_handler_options=SignalHandlerOptions.NO)
    try:
        if args.role == 'echo':
            return run_echo(args.executor, stop)
        return run_client(args, stop)
    finally:
        rclpy.try_shutdown()
        stop.ignore()


def run_client(args: argparse.Namespace, stop: StopFlag) -> int:
    """The client role: measure, print the JSON line; the echo child never outlives it."""
    ex = make_executor(args.executor)
    child = None
    nodes: list[Node] = []
    client = None
    t0 = None
    k0 = 0
    try:
        if args.inproc:
            nodes.append(Echo())
            ex.add_node(nodes[-1])
        else:
            child = start_echo(args.echo_executor or args.executor)
            print(f'pingpong: echo process {child.pid}', file=sys.stderr, flush=True)
        client = Client(args.n)
        nodes.append(client)
        ex.add_node(client)
        deadline = time.monotonic() + args.timeout
        while not client.done and not stop.signum and time.monotonic() < deadline and rclpy.ok():
            ex.spin_once(timeout_sec=0.1)
            if t0 is None and client.k >= 50:
                t0 = time.monotonic()
                k0 = client.k
    except ExternalShutdownException:
        pass
    finally:
        if child is not None:
            stop_echo(child)
        for node in nodes:
            ex.remove_node(node)
            node.destroy_node()
        ex.shutdown()
    wall = time.monotonic() - (t0 or time.monotonic())
    r = sorted(x * 1e3 for x in client.rtt)
    out = {
        'executor': args.executor,
        'inproc': args.inproc,
        'n': len(r),
        'echo_executor': None if args.inproc else (args.echo_executor or args.executor),
        'completed': client.done,
        'round_trips_done': client.k,
    }
    if stop.signum:
        out['interrupted'] = signal.Signals(stop.signum).name
    if r:
        out.update(
            p50_ms=round(r[len(r) // 2], 4),
            p99_ms=round(r[int(0.99 * (len(r) - 1))], 4),
            max_ms=round(r[-1], 3),
        )
        if wall > 0:
            out['round_trips_per_s'] = round((client.k - k0) / wall, 1)
    print(json.dumps(out), flush=True)
    return 128 + stop.signum if stop.signum else 0


if __name__ == '__main__':
    sys.exit(main())
