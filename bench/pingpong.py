"""Investigation: bare rclpy + Fast DDS round trip, without any fjr code.

``python -m bench.pingpong [--executor single|events] [--inproc] [--n N]`` runs an echo node
(subscribes ``/bench_ping``, republishes on ``/bench_pong``) and a client that sends the next
JointState as soon as the previous echo arrives, with the project's STREAM_QOS. Prints one JSON
line: round-trip p50/p99/max [ms] and round trips per second. ``--inproc`` puts both nodes in
one process on one executor (the composed case); otherwise the echo runs in a child process.
The caller must set ROS_DOMAIN_ID / ROS_AUTOMATIC_DISCOVERY_RANGE (bench.common.bench_domain).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

import rclpy
from rclpy.node import Node
from sensor_msgs.msg import JointState

from fjr_msgs_py.contract import STREAM_QOS
from fjr_msgs_py.ros import qos_profile


def make_executor(kind: str):  # noqa: ANN201
    if kind == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    from rclpy.executors import SingleThreadedExecutor
    return SingleThreadedExecutor()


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
        self.msg = JointState(name=['joint1', 'joint2', 'joint3'], position=[0.1, 0.2, 0.3],
                              velocity=[0.1, 0.2, 0.3], effort=[0.1, 0.2, 0.3])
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


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument('role', nargs='?', default='client', choices=('client', 'echo'))
    ap.add_argument('--executor', default='single', choices=('single', 'events'))
    ap.add_argument('--inproc', action='store_true')
    ap.add_argument('--echo-executor', choices=('single', 'events'),
                    help='executor of the echo process (default: --executor)')
    ap.add_argument('--n', type=int, default=2000)
    ap.add_argument('--timeout', type=float, default=120.0)
    args = ap.parse_args()
    rclpy.init()
    ex = make_executor(args.executor)
    if args.role == 'echo':
        ex.add_node(Echo())
        try:
            ex.spin()
        except KeyboardInterrupt:
            pass
        return 0
    child = None
    if args.inproc:
        ex.add_node(Echo())
    else:
        child = subprocess.Popen([sys.executable, '-m', 'bench.pingpong', 'echo', '--executor',
                                  args.echo_executor or args.executor], env=dict(os.environ))
    client = Client(args.n)
    ex.add_node(client)
    t0 = None
    deadline = time.monotonic() + args.timeout
    while not client.done and time.monotonic() < deadline:
        ex.spin_once(timeout_sec=0.1)
        if t0 is None and client.k >= 50:
            t0 = time.monotonic()
            k0 = client.k
    wall = time.monotonic() - (t0 or time.monotonic())
    k0 = k0 if t0 is not None else 0
    if child is not None:
        child.terminate()
        try:
            child.wait(10)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
    r = sorted(x * 1e3 for x in client.rtt)
    out = {'executor': args.executor, 'inproc': args.inproc, 'n': len(r),
           'echo_executor': None if args.inproc else (args.echo_executor or args.executor),
           'completed': client.done, 'round_trips_done': client.k}
    if r:
        out.update(p50_ms=round(r[len(r) // 2], 4), p99_ms=round(r[int(0.99 * (len(r) - 1))], 4),
                   max_ms=round(r[-1], 3), round_trips_per_s=round((client.k - k0) / wall, 1))
    print(json.dumps(out), flush=True)
    rclpy.try_shutdown()
    return 0


if __name__ == '__main__':
    sys.exit(main())
