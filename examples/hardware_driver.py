#!/usr/bin/env python3
"""A minimal hardware driver for fjr's controllers, written from docs/contract.md alone.

It imports nothing from fjr: only rclpy and the standard messages. Its "hardware" is a toy
(per joint, a geared DC motor driving a rigid inertia, no gravity, no spring), integrated
with explicit Euler; a real driver would read encoders and a current sensor instead and
write the voltages to its amplifiers.

    python examples/hardware_driver.py --mode lockstep --period 0.001 --duration 1.0
    python examples/hardware_driver.py --mode realtime --wait-for topic_bridge,trajectory
    python examples/hardware_driver.py --mode realtime --wait-for topic_bridge,trajectory \
        --joint-commands-topic /joint_commands

Start-up (both modes): wait until every node of ``--wait-for`` (default: the controllers
``<joint>_controller``, and ``trajectory`` in real time) subscribes ``/joint_states`` and is
matched to this publisher, and every command topic has a publisher; then sample 0. Lockstep:
publish sample k (stamped k * period_ns, and ``/clock``), wait until every joint answered
stamp k, advance one period with those voltages, repeat; re-send a sample left unanswered.
Real time: a steady timer every period; sample k is stamped t0 + k * period_ns on the system
clock; a command takes effect when it arrives; 0 V after a command timeout. One executor:
rclpy's EventsExecutor (the default SingleThreadedExecutor loses commands at 1 kHz). The
commands are taken raw and decoded with ``struct`` (:func:`decode_command`): rclpy's
deserialisation into a message costs several times more, and in real time the third command
of an answer waits for the first two's callbacks.
With every sample it also says what each motor received (the optional ``<joint>_applied``
entries of docs/contract.md § 2: position ∫ v dt [V s] since sample 0, velocity the voltage in
force [V], effort how long it has been in force [s]): the toy integrates whole periods with
the voltage in force at each period's start, so a command takes effect at the first period
boundary after it arrived. A law with ``hw.received_voltage: held`` uses it.
Commands: one ``/<joint>/voltage_command`` per joint (the default), or with
``--joint-commands-topic TOPIC`` one ``sensor_msgs/JointState`` per answer on TOPIC, the
convention of topic_based_ros2_control (fjr/TopicBridge's hardware parameter
``joint_commands_topic``): entries matched by name, in any order; a joint missing from it is
not answered by it. Only the commanders of ``--commanders`` may publish the command topics
(default with TOPIC: ``topic_bridge``; without: not checked): another publisher is a foreign
commander, checked at start-up and every 0.1 s, and ends the run at 0 V with exit 6.
It reports on ``/diagnostics`` (status name = its node name) at the start, at the end and on a
fault, and at the end prints one JSON line: samples published, commands received per joint,
how many answered which stamp, t_0 and the reference's t_0, sample->command latency (of
every command, and of the last joint's command of each complete answer).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import struct
import sys
import time
from typing import Iterable

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
import rclpy
from rclpy.duration import Duration
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from trajectory_msgs.msg import JointTrajectory

NS = 1_000_000_000
R, L, KB, KM, J, GEAR = 1.26, 2.5e-4, 0.26, 0.26, 1.0e-5, 0.01  # toy motor and gear
LINK_INERTIA = 0.05  # kg m^2 seen by each joint (toy)
COMMAND_TIMEOUT_S = 20.0  # lockstep: give up (exit 4) when a sample stays unanswered
RETRANSMIT_S = 0.25  # lockstep: re-send an unanswered sample after this
REALTIME_COMMAND_TIMEOUT_NS = 50_000_000  # real time: 0 V on a motor without a fresh command
COMMANDER_CHECK_S = 0.1  # how often the command topics' publishers are checked
UNKNOWN_NODE_NAME = '_NODE_NAME_UNKNOWN_'  # rmw's name of a node not discovered yet
EXIT_FOREIGN_COMMANDER = 6
NOT_STARTED_NS = (2**31 - 1) * NS + NS - 1  # /reference t_0 before the trajectory started


def qos(reliable: bool, depth: int, latched: bool = False) -> QoSProfile:
    """KEEP_LAST ``depth``; RELIABLE or BEST_EFFORT; VOLATILE or TRANSIENT_LOCAL."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        durability=(DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE),
        reliability=(ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT),
    )


def percentiles_ms(seconds: list[float]) -> dict[str, float]:
    """p50, p99 and max [ms] of a list of durations [s] (empty: {})."""
    if not seconds:
        return {}
    s = sorted(seconds)
    return {
        'p50_ms': round(1e3 * s[len(s) // 2], 4),
        'p99_ms': round(1e3 * s[int(0.99 * (len(s) - 1))], 4),
        'max_ms': round(1e3 * s[-1], 4),
    }


def decode_command(data: bytes) -> tuple[int, list[str], list[float]]:
    """(stamp [ns], name, effort) of a ``sensor_msgs/JointState`` in little-endian CDR.

    The layout (XCDR1, offsets aligned from byte 4): int32 sec, uint32 nanosec, string
    frame_id, sequence<string> name, then position, velocity, effort as sequence<double>;
    a string is uint32 length (with the NUL) and bytes, a sequence uint32 count and items.
    Raises ValueError (not little-endian CDR) or struct.error (too short).
    """
    if len(data) < 4 or data[1] != 1:
        raise ValueError('not little-endian CDR')
    sec, nanosec = struct.unpack_from('<iI', data, 4)
    off = 12

    def count(align: int = 4) -> int:
        nonlocal off
        off += -(off - 4) % 4
        (n,) = struct.unpack_from('<I', data, off)
        off += 4
        off += -(off - 4) % align if n else 0
        return n

    n = count()  # frame_id: its bytes skipped
    off += n
    names = []
    for _ in range(count()):
        n = count()
        names.append(bytes(data[off : off + n - 1]).decode())
        off += n
    for _ in range(2):  # position, velocity: skipped
        n = count(8)
        off += 8 * n
    n = count(8)
    return sec * NS + nanosec, names, list(struct.unpack_from(f'<{n}d', data, off))


def joint_commands(data: bytes, joints: Iterable[str]) -> tuple[int, dict[str, float]] | None:
    """(stamp [ns], {joint: v [V]}) of a combined command, its entries matched by name.

    Entries of other names are ignored, a joint left out is absent; None if the bytes are
    not a little-endian JointState, or ``name`` and ``effort`` differ in length, or a name
    repeats.
    """
    try:
        stamp, names, effort = decode_command(data)
    except (ValueError, struct.error, UnicodeDecodeError):
        return None
    if len(names) != len(effort) or len(set(names)) != len(names):
        return None
    wanted = set(joints)
    return stamp, {j: v for j, v in zip(names, effort) if j in wanted}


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

    def __init__(
        self,
        mode: str,
        joints: list[str],
        period: float,
        duration: float,
        wait_for: list[str],
        name: str = 'plant',
        commands_topic: str = '',
        commanders: tuple[str, ...] = (),
    ) -> None:
        super().__init__(name)  # the name the controllers' graph expects of the driver
        self.mode, self.joints, self.period = mode, joints, period
        self.wait_for = wait_for
        self.commands_topic, self.commanders = commands_topic, commanders
        # the topics that carry the commands: one per joint, or the combined one
        self.command_topics = (
            [commands_topic] if commands_topic else [f'/{j}/voltage_command' for j in joints]
        )
        self.index = {j: i for i, j in enumerate(joints)}
        self.exit_code = 0
        self.period_ns = round(period * NS)
        self.n_steps = round(duration / period)
        self.arm = ToyArm(len(joints))
        self.v = [0.0] * len(joints)
        # what each motor received: integral [V s], voltage in force [V], since [ns]
        self.volt_seconds = [0.0] * len(joints)
        self.volts = [0.0] * len(joints)
        self.since_ns = [0] * len(joints)
        self.k = 0
        self.t0 = 0
        self.reference_t0: int | None = None
        self.done = False
        self.answers: dict[int, set[str]] = {}
        self.received = {j: 0 for j in joints}
        self.last_cmd_ns = {j: -1 for j in joints}
        self.published = 0
        self.latency: list[float] = []  # real time: command arrival - its sample's publish
        self.answer_latency: list[float] = []  # real time: the same, of an answer's last joint
        self.round_trip: list[float] = []  # lockstep: sample k's publish -> its last answer
        self.published_at: dict[int, float] = {}
        self.pub = self.create_publisher(JointState, '/joint_states', qos(True, 1000))
        self.clock_pub = self.create_publisher(Clock, '/clock', qos(True, 10))
        self.diag_pub = self.create_publisher(DiagnosticArray, '/diagnostics', qos(True, 100))
        command_qos = qos(mode == 'lockstep', 10 if mode == 'lockstep' else 1)
        if commands_topic:  # one message per answer, every joint in it
            self.create_subscription(
                JointState, commands_topic, self.on_joint_commands, command_qos, raw=True
            )
        for j in [] if commands_topic else joints:
            # Raw bytes, decoded by decode_command: rclpy's deserialisation into a Python
            # message costs the answer's third command more than the bytes it reads.
            self.create_subscription(
                JointState,
                f'/{j}/voltage_command',
                lambda m, j=j: self.on_command(j, m),
                command_qos,
                raw=True,
            )
        if commanders:
            self.create_timer(COMMANDER_CHECK_S, self.check_commanders)
        # Optional check of the start-up handshake: the reference's t_0 is our sample 0. Raw
        # bytes: deserialising a window of 500 points in Python takes milliseconds.
        self.ref_sub = self.create_subscription(
            JointTrajectory, '/reference', self.on_reference, qos(True, 4, latched=True), raw=True
        )
        self.started = False
        self.failed = ''
        self.sent_at = 0.0
        self.step_at = 0.0
        self.wall0 = 0.0
        self.timer = self.create_timer(0.01 if mode == 'lockstep' else period, self.on_timer)

    def report(self, level: bytes, message: str, values: dict | None = None) -> None:
        """One status on /diagnostics: name = this node, hardware_id = the toy."""
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [
            DiagnosticStatus(
                level=level,
                name=self.get_name(),
                message=message,
                hardware_id='toy_arm',
                values=[KeyValue(key=k, value=str(v)) for k, v in (values or {}).items()],
            )
        ]
        self.diag_pub.publish(arr)

    def ready(self) -> bool:
        """Whether the graph is connected (the contract's start-up handshake).

        Every node of ``wait_for`` has a subscription on /joint_states, this publisher is
        matched to at least that many readers, and every joint has a commander.
        """
        readers = {i.node_name for i in self.get_subscriptions_info_by_topic('/joint_states')}
        return (
            all(n in readers for n in self.wait_for)
            and self.pub.get_subscription_count() >= len(self.wait_for)
            and all(self.count_publishers(t) > 0 for t in self.command_topics)
            and not self.check_commanders()
        )

    def check_commanders(self) -> str:
        """A foreign commander on a command topic ends the run (0 V, exit 6); '' if none.

        Only the nodes of ``--commanders`` may publish the commands (checked when given).
        """
        if not self.commanders or self.failed:
            return self.failed
        for topic in self.command_topics:
            foreign = sorted(
                {
                    i.node_name
                    for i in self.get_publishers_info_by_topic(topic)
                    if i.node_name not in (*self.commanders, UNKNOWN_NODE_NAME)
                }
            )
            if foreign:
                self.failed = (
                    f'foreign commander(s) {foreign} on {topic} (expected only '
                    f'{list(self.commanders)}): 0 V on every motor'
                )
                self.exit_code = EXIT_FOREIGN_COMMANDER
                self.v = [0.0] * len(self.joints)
                self.done = True
        return self.failed

    def sample(self, stamp: int) -> None:
        """Publish the current state as the sample stamped ``stamp`` [ns]."""
        n = len(self.joints)
        msg = JointState()
        msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp, NS)
        # the joints, their motors, then what the motors received (<joint>_applied)
        msg.name = self.joints + [f'{j}_{e}' for e in ('motor', 'applied') for j in self.joints]
        theta = [GEAR * tm for tm in self.arm.tm]
        msg.position = theta + list(self.arm.tm) + self.volt_seconds
        msg.velocity = [GEAR * w for w in self.arm.wm] + list(self.arm.wm) + self.volts
        msg.effort = (
            [0.0] * n  # joint torque: unknown here
            + list(self.arm.ia)
            + [(stamp - s) / NS for s in self.since_ns]  # how long each voltage is in force
        )
        if self.mode == 'lockstep':
            clock = Clock()
            clock.clock = msg.header.stamp
            self.clock_pub.publish(clock)
        self.pub.publish(msg)
        self.published += 1
        self.sent_at = time.monotonic()
        self.published_at.setdefault(stamp, self.sent_at)

    def advance(self) -> None:
        """One period of the toy with the voltages in force now; the applied record follows."""
        start = self.t0 + self.k * self.period_ns
        for i, v in enumerate(self.v):
            if v != self.volts[i]:
                self.volts[i], self.since_ns[i] = v, start
            self.volt_seconds[i] += v * self.period
        self.arm.step(self.v, self.period)
        self.k += 1

    def on_reference(self, data: bytes) -> None:
        """Keep the t_0 of the first started reference window (its header stamp).

        The stamp is the first field after the 4-byte CDR encapsulation (little endian).
        Real time: the windows published before the first sample are stamped
        NOT_STARTED_NS (they hold the first point); they are skipped.
        """
        if self.reference_t0 is None and len(data) >= 12 and data[1] == 1:
            sec, nanosec = struct.unpack_from('<iI', data, 4)
            if sec * NS + nanosec != NOT_STARTED_NS:
                self.reference_t0 = sec * NS + nanosec

    def on_command(self, joint: str, data: bytes) -> None:
        """One joint's command (``/<joint>/voltage_command``): its name must be the joint."""
        now = time.monotonic()
        try:
            stamp, names, effort = decode_command(data)
        except (ValueError, struct.error, UnicodeDecodeError):
            return  # not a little-endian JointState
        if names == [joint] and len(effort) == 1:
            self.take(joint, stamp, effort[0], now)

    def on_joint_commands(self, data: bytes) -> None:
        """The combined command: every entry whose name is one of our joints, matched by name.

        A message whose ``name`` and ``effort`` differ in length or repeat a name is
        rejected whole; a joint it leaves out is not answered by it.
        """
        now = time.monotonic()
        got = joint_commands(data, self.index)
        if got is not None:
            for joint, v in got[1].items():
                self.take(joint, stamp=got[0], v=v, now=now)

    def take(self, joint: str, stamp: int, v: float, now: float) -> None:
        """Check stamp and value; lockstep: advance once every joint answered k."""
        if (
            not math.isfinite(v)
            or stamp <= self.last_cmd_ns[joint]
            or self.done
            or stamp not in self.published_at
        ):
            return  # only answers to our own samples, newer than the joint's last one
        self.last_cmd_ns[joint] = stamp
        self.received[joint] += 1
        i = self.index[joint]
        self.answers.setdefault(stamp, set()).add(joint)
        if self.mode == 'realtime':
            self.v[i] = v  # applied the moment it arrives
            self.latency.append(now - self.published_at[stamp])
            if len(self.answers[stamp]) == len(self.joints):
                self.answer_latency.append(self.latency[-1])
            return
        if stamp != self.k * self.period_ns:
            return
        self.v[i] = v
        if len(self.answers[stamp]) == len(self.joints):
            self.round_trip.append(now - self.published_at[stamp])
            if self.k >= self.n_steps:
                self.done = True
                return
            self.advance()
            self.step_at = now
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
                self.since_ns = [self.t0] * len(self.joints)  # 0 V from sample 0 on
                self.step_at = self.wall0
                self.report(DiagnosticStatus.OK, f'{self.mode} driver started')
                self.sample(self.t0)
            return
        if self.mode == 'lockstep':
            if time.monotonic() - self.step_at > COMMAND_TIMEOUT_S:
                missing = [
                    j
                    for j in self.joints
                    if j not in self.answers.get(self.k * self.period_ns, set())
                ]
                self.failed = (
                    f'no command from {", ".join(missing)} for sample {self.k} '
                    f'within {COMMAND_TIMEOUT_S} s'
                )
                self.v = [0.0] * len(self.joints)  # lockstep's 0 V: the run ends here
                self.done = True
            elif time.monotonic() - self.sent_at > RETRANSMIT_S:
                self.sample(self.k * self.period_ns)  # unanswered: send it again
            return
        # The grid is anchored on the first tick (the timer keeps its phase), so a sample is
        # published right after its instant; round() absorbs the timer's jitter.
        k_due = round((time.monotonic() - self.wall0) / self.period)
        while self.k < k_due:
            for i, j in enumerate(self.joints):
                if (
                    self.t0 + self.k * self.period_ns - max(self.last_cmd_ns[j], self.t0)
                    > REALTIME_COMMAND_TIMEOUT_NS
                ):
                    self.v[i] = 0.0  # no fresh command: 0 V
            self.advance()
        if self.k >= self.n_steps and all(self.received.values()):
            self.done = True  # the duration is over and every joint has answered
            return
        self.sample(self.t0 + self.k * self.period_ns)

    def summary(self) -> dict:
        """The JSON summary of the run."""
        return {
            'mode': self.mode,
            'commands': self.commands_topic or 'per joint',
            'published': self.published,
            'received': self.received,
            'stamps_answered_by_all': sum(
                len(v) == len(self.joints) for v in self.answers.values()
            ),
            'unknown_stamps': sum(
                1 for s in self.answers if (s - self.t0) % self.period_ns or s < self.t0
            ),
            't0_ns': self.t0,
            'reference_t0_ns': self.reference_t0,
            'latency': percentiles_ms(self.latency),
            'answer_latency': percentiles_ms(self.answer_latency),
            'round_trip': percentiles_ms(self.round_trip),
            'slowest_steps_ms': sorted(
                ((round(1e3 * x, 3), k) for k, x in enumerate(self.round_trip)), reverse=True
            )[:5],
        }


def main() -> int:
    """Run the driver until the duration is done; print a JSON summary."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument('--mode', choices=('lockstep', 'realtime'), default='lockstep')
    ap.add_argument('--joints', default='joint1,joint2,joint3')
    ap.add_argument('--period', type=float, default=0.001, help='control period [s]')
    ap.add_argument('--duration', type=float, default=1.0, help='run length [s]')
    ap.add_argument('--startup-timeout', type=float, default=120.0, help='[s]')
    ap.add_argument('--name', default='plant', help='node name (default: plant)')
    ap.add_argument(
        '--joint-commands-topic',
        default='',
        help="take every joint's command from one sensor_msgs/JointState per answer on this "
        "topic (e.g. /joint_commands; fjr/TopicBridge's joint_commands_topic) instead of "
        'the per-joint /<joint>/voltage_command topics',
    )
    ap.add_argument(
        '--commanders',
        default=None,
        help='comma-separated nodes that may publish the command topics; another publisher '
        'is a foreign commander: 0 V, exit 6 (default: topic_bridge with '
        '--joint-commands-topic, else not checked)',
    )
    ap.add_argument(
        '--wait-for',
        default='',
        help='comma-separated nodes that must subscribe /joint_states before '
        'sample 0 (default: <joint>_controller per joint, and trajectory in real '
        'time)',
    )
    args = ap.parse_args()
    joints = args.joints.split(',')
    wait_for = [n for n in args.wait_for.split(',') if n] or (
        [f'{j}_controller' for j in joints] + (['trajectory'] if args.mode == 'realtime' else [])
    )
    topic = args.joint_commands_topic
    if topic and not topic.startswith('/'):
        ap.error(f'--joint-commands-topic {topic!r}: an absolute topic name, e.g. /joint_commands')
    if args.commanders is None:  # the bridge publishes the combined command
        args.commanders = 'topic_bridge' if topic else ''
    commanders = tuple(n for n in args.commanders.split(',') if n)
    os.environ.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    rclpy.init()
    node = Driver(
        args.mode, joints, args.period, args.duration, wait_for, args.name, topic, commanders
    )
    executor = EventsExecutor()
    executor.add_node(node)
    start = time.monotonic()
    code = 0
    try:
        while not node.done and rclpy.ok():
            if not node.started and time.monotonic() - start > args.startup_timeout:
                node.failed = (
                    f'graph not ready after {args.startup_timeout} s: waiting for '
                    f'/joint_states readers {wait_for} and a commander on each of '
                    f'{node.command_topics}'
                )
                code = 5
                break
            if time.monotonic() - start > 2 * args.startup_timeout + args.duration:
                node.failed = f'no answer from every joint: {node.received}'
                code = 4
                break
            executor.spin_once(timeout_sec=0.1)
        if node.failed:
            code = code or node.exit_code or 4
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:  # re-raised unless the run was stopped (below)
        # SIGINT shuts rclpy's context down at once, and a timer callback that was running
        # then fails to publish ("publisher's context is invalid"): that is the stop, not a
        # fault. Anything raised while the context is still valid is a fault.
        if rclpy.ok():
            raise
    finally:
        if rclpy.ok():
            if node.failed:
                print(f'driver: {node.failed}', file=sys.stderr)
                node.report(DiagnosticStatus.ERROR, node.failed)
            else:
                node.report(
                    DiagnosticStatus.OK, 'run complete', {'published_samples': node.published}
                )
            node.diag_pub.wait_for_all_acked(Duration(seconds=1.0))
        print(json.dumps(node.summary()), flush=True)
        executor.shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
