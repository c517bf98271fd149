#!/usr/bin/env python3
"""A minimal hardware driver for fjr's controllers, written from docs/contract.md alone.

It imports nothing from fjr: only rclpy and the standard messages. Its "hardware" is a toy
(per joint, a geared DC motor driving a rigid inertia, no gravity, no spring), integrated
with explicit Euler; a real driver would read encoders and a current sensor instead and
write the voltages to its amplifiers.

    python examples/hardware_driver.py --mode lockstep --period 0.001 --duration 1.0
    python examples/hardware_driver.py --mode realtime ...

Lockstep: publish sample k (stamped k * period_ns, and ``/clock``), wait until every joint
answered stamp k, advance one period with those voltages, repeat; re-send a sample left
unanswered. Real time: a steady timer every period; sample k is stamped t0 + k * period_ns
on the system clock; a command takes effect when it arrives; 0 V after a command timeout.
At the end it prints one JSON line: samples published, commands received per joint, and
how many answered which stamp.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState

NS = 1_000_000_000
R, L, KB, KM, J, GEAR = 1.26, 2.5e-4, 0.26, 0.26, 1.0e-5, 0.01  # toy motor and gear
LINK_INERTIA = 0.05  # kg m^2 seen by each joint (toy)
COMMAND_TIMEOUT_S = 20.0  # lockstep: give up (exit 4) when a sample stays unanswered


def qos(reliable: bool, depth: int) -> QoSProfile:
    """KEEP_LAST ``depth``, VOLATILE; RELIABLE or BEST_EFFORT."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      durability=DurabilityPolicy.VOLATILE,
                      reliability=(ReliabilityPolicy.RELIABLE if reliable
                                   else ReliabilityPolicy.BEST_EFFORT))


class ToyArm:
    """Per joint: theta_m, omega_m (rotor), current; the link follows theta = r theta_m."""

    def __init__(self, n: int) -> None:
        self.tm = [0.0] * n
        self.wm = [0.0] * n
        self.ia = [0.0] * n

    def step(self, v: list[float], period: float, substeps: int = 20) -> None:
        """Explicit Euler over one period in substeps (L/R is 0.2 ms: keep h well below)."""
        h = period / substeps
        for _ in range(substeps):
            for i, vi in enumerate(v):
                dia = (vi - R * self.ia[i] - KB * self.wm[i]) / L
                dwm = KM * self.ia[i] / (J + GEAR * GEAR * LINK_INERTIA)
                self.ia[i] += h * dia
                self.wm[i] += h * dwm
                self.tm[i] += h * self.wm[i]


class Driver(Node):
    """Publishes /joint_states, subscribes /<joint>/voltage_command (docs/contract.md)."""

    def __init__(self, mode: str, joints: list[str], period: float, duration: float) -> None:
        super().__init__('plant')  # the name the controllers' graph expects of the driver
        self.mode, self.joints, self.period = mode, joints, period
        self.period_ns = round(period * NS)
        self.n_steps = round(duration / period)
        self.arm = ToyArm(len(joints))
        self.v = [0.0] * len(joints)
        self.k = 0
        self.t0 = 0
        self.done = False
        self.answers: dict[int, set[str]] = {}
        self.received = {j: 0 for j in joints}
        self.last_cmd_ns = {j: -1 for j in joints}
        self.published = 0
        self.pub = self.create_publisher(JointState, '/joint_states', qos(True, 1000))
        self.clock_pub = self.create_publisher(Clock, '/clock', qos(True, 10))
        for j in joints:
            self.create_subscription(JointState, f'/{j}/voltage_command',
                                     lambda m, j=j: self.on_command(j, m),
                                     qos(mode == 'lockstep', 10 if mode == 'lockstep' else 1))
        self.started = False
        self.failed = ''
        self.sent_at = 0.0
        self.step_at = 0.0
        self.wall0 = 0.0
        self.timer = self.create_timer(0.01 if mode == 'lockstep' else period, self.on_timer)

    def ready(self) -> bool:
        """Whether the graph is connected.

        Every controller (in real time the trajectory node too) subscribed to the samples,
        and every joint has a commander.
        """
        wanted = len(self.joints) + (1 if self.mode == 'realtime' else 0)
        return (self.pub.get_subscription_count() >= wanted
                and all(self.count_publishers(f'/{j}/voltage_command') > 0
                        for j in self.joints))

    def sample(self, stamp: int) -> None:
        """Publish the current state as the sample stamped ``stamp`` [ns]."""
        n = len(self.joints)
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, NS)
        msg.name = self.joints + [f'{j}_motor' for j in self.joints]
        theta = [GEAR * tm for tm in self.arm.tm]
        msg.position = theta + list(self.arm.tm)
        msg.velocity = [GEAR * w for w in self.arm.wm] + list(self.arm.wm)
        msg.effort = [0.0] * n + list(self.arm.ia)  # joint torque unknown here; currents
        if self.mode == 'lockstep':
            clock = Clock()
            clock.clock = msg.header.stamp
            self.clock_pub.publish(clock)
        self.pub.publish(msg)
        self.published += 1
        self.sent_at = time.monotonic()

    def on_command(self, joint: str, msg: JointState) -> None:
        """Check name, stamp and value; lockstep: advance once every joint answered k."""
        stamp = msg.header.stamp.sec * NS + msg.header.stamp.nanosec
        if list(msg.name) != [joint] or len(msg.effort) != 1 or not math.isfinite(
                msg.effort[0]) or stamp <= self.last_cmd_ns[joint] or self.done:
            return
        self.last_cmd_ns[joint] = stamp
        self.received[joint] += 1
        i = self.joints.index(joint)
        self.answers.setdefault(stamp, set()).add(joint)
        if self.mode == 'realtime':
            self.v[i] = float(msg.effort[0])
            return
        if stamp != self.k * self.period_ns:
            return
        self.v[i] = float(msg.effort[0])
        if len(self.answers[stamp]) == len(self.joints):
            if self.k >= self.n_steps:
                self.done = True
                return
            self.arm.step(self.v, self.period)
            self.k += 1
            self.step_at = time.monotonic()
            self.sample(self.k * self.period_ns)

    def on_timer(self) -> None:
        """Start once ready; lockstep: re-send an unanswered sample; real time: a tick."""
        if self.done:
            return
        if not self.started:
            if self.ready():
                self.started = True
                self.wall0 = time.monotonic()
                self.t0 = time.time_ns() if self.mode == 'realtime' else 0
                self.step_at = self.wall0
                self.sample(self.t0)
            return
        if self.mode == 'lockstep':
            if time.monotonic() - self.step_at > COMMAND_TIMEOUT_S:
                self.failed = f'no complete answer to sample {self.k} in {COMMAND_TIMEOUT_S} s'
                self.done = True
            elif time.monotonic() - self.sent_at > 0.25:
                self.sample(self.k * self.period_ns)  # unanswered: send it again
            return
        # The grid is anchored on the first tick (the timer keeps its phase), so a sample is
        # published right after its instant; round() absorbs the timer's jitter.
        k_due = round((time.monotonic() - self.wall0) / self.period)
        while self.k < k_due:
            timeout_ns = 50_000_000
            for i, j in enumerate(self.joints):
                if self.t0 + self.k * self.period_ns - self.last_cmd_ns[j] > timeout_ns:
                    self.v[i] = 0.0  # no fresh command: 0 V
            self.arm.step(self.v, self.period)
            self.k += 1
        if self.k >= self.n_steps and all(self.received.values()):
            self.done = True  # the duration is over and every joint has answered
            return
        self.sample(self.t0 + self.k * self.period_ns)


def main() -> int:
    """Run the driver until the duration is done; print a JSON summary."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    ap.add_argument('--joints', default='joint1,joint2,joint3')
    ap.add_argument('--period', type=float, default=0.001, help='control period [s]')
    ap.add_argument('--duration', type=float, default=1.0, help='run length [s]')
    ap.add_argument('--startup-timeout', type=float, default=120.0, help='[s]')
    args = ap.parse_args()
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rclpy.init()
    node = Driver(args.mode, args.joints.split(','), args.period, args.duration)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    start = time.monotonic()
    code = 0
    try:
        while not node.done and rclpy.ok():
            if not node.started and time.monotonic() - start > args.startup_timeout:
                print('driver: graph not ready', file=sys.stderr)
                code = 5
                break
            if time.monotonic() - start > 2 * args.startup_timeout + args.duration:
                print(f'driver: no answer from every joint: {node.received}', file=sys.stderr)
                code = 4
                break
            executor.spin_once(timeout_sec=0.1)
        if node.failed:
            print(f'driver: {node.failed}', file=sys.stderr)
            code = 4
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        print(json.dumps({'mode': args.mode, 'published': node.published,
                          'received': node.received,
                          'stamps_answered_by_all': sum(
                              len(v) == len(node.joints) for v in node.answers.values()),
                          'unknown_stamps': sum(
                              1 for s in node.answers
                              if (s - node.t0) % node.period_ns or s < node.t0)}), flush=True)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
