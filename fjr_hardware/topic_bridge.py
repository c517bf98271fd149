"""``fjr/TopicBridge``: the robot is an external driver process that speaks the topic contract.

What topic_based_ros2_control does for C++ robots: the hardware behind the controller manager
is a separate process -- a robot's ROS driver, or fjr's own ``plant`` node -- that publishes
``/joint_states`` (one message per sample) and subscribes ``/<joint>/voltage_command``
(docs/contract.md). The bridge subscribes the samples, hands them to the manager from
:meth:`TopicBridge.read` and publishes the manager's voltages from :meth:`TopicBridge.write`,
each command stamped with the stamp of the sample it answers. With the parameter
``joint_commands_topic`` set (e.g. ``/joint_commands``), an answer is ONE
``sensor_msgs/JointState`` on that topic instead -- ``name`` every joint in the hardware's
order, ``effort`` the voltages, stamped with the sample -- the convention of
topic_based_ros2_control's ``joint_commands_topic``; the manager then publishes the per-joint
commands itself (:attr:`publishes_commands` is False), after the write, for the recorder.

**Lockstep** (``HardwareInfo.mode == 'lockstep'``): ``read(t_k)`` waits until the driver's
sample stamped exactly t_k = k · period_ns has arrived (up to ``timeout_s`` wall time;
``startup_timeout_s`` for the first one) and returns it; a sample the driver re-sends after
it was answered (the answer was lost, e.g. in a start-up race) is answered again, the same.
The driver publishes sample k + 1 only once it holds every joint's command for sample k, so
manager and driver step together.
**Real time**: ``read`` returns the newest sample newer than the previous one, waiting for it
if none is there yet: the driver's sampling clock paces the loop (:attr:`paces_loop`), so a
manager that calls ``read`` again right after ``write`` answers each sample as soon as it
arrives. A driver that sends no new sample within ``realtime.sample_timeout_s`` is silent or
dead: :class:`~fjr_hardware.interface.HardwareError`.

Every failure is a ``HardwareError`` naming its cause: no publisher of ``/joint_states`` (the
driver not running, or on another ROS_DOMAIN_ID), a second publisher besides the driver
(checked at the first sample), a publisher whose QoS cannot match, a
lockstep stamp that is not the expected one (not starting at 0, off the grid, ahead), a
malformed or non-finite sample, an ERROR the driver reported on ``/diagnostics`` (status
``name`` = ``driver_node``).

**The manager's side** (what a controller manager must do with this class):

- before ``on_configure``, optionally :meth:`TopicBridge.attach` the rclpy context the
  manager runs on (default: rclpy's default context, which must be initialised);
- never add the bridge's node to its own executor: the bridge spins a private executor
  (``executor``: rclpy's EventsExecutor by default) inside ``read`` and ``write`` only, so a
  sample is taken the moment it arrives and nothing else runs in between;
- not publish (nor create publishers of) ``/joint_states``, ``/clock`` or the command
  topics itself (:attr:`publishes_states`, :attr:`publishes_commands`): the driver and the
  bridge already put them on the graph, and the nodes of the graph treat a second publisher
  as foreign (with ``joint_commands_topic``, :attr:`publishes_commands` is False: the
  manager publishes the per-joint commands, the bridge only the combined one);
- in real time, not sleep between ticks (:attr:`paces_loop`): ``read`` waits for the driver.

Parameters (``<hardware><param name=...>`` strings): :data:`TOPIC_BRIDGE_SPECS`.
"""

from __future__ import annotations

import os
import threading
import time
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
import numpy as np
import rclpy
from rclpy.context import Context
from rclpy.exceptions import InvalidTopicNameException
from rclpy.node import Node
from rclpy.qos import ReliabilityPolicy
from rclpy.validate_full_topic_name import validate_full_topic_name
from sensor_msgs.msg import JointState

from fjr_hardware.interface import (
    AppliedVoltage,
    HardwareError,
    HardwareInfo,
    HardwareInterface,
    JointSample,
)
from fjr_hardware.params import hardware_params
from fjr_hardware.topic_bridge_gen import TopicBridgeParams
from fjr_hardware.topic_bridge_params import TOPIC_BRIDGE_SPECS
from fjr_msgs_py.cdr import ContractEncoder, JointStateReader, joint_state_layout
from fjr_msgs_py.contract import (
    CLOCK,
    CONTROLLER_STATE_FIELDS,
    DIAGNOSTICS,
    DIAGNOSTICS_QOS,
    JOINT_STATES,
    REFERENCE,
    STREAM_QOS,
    applied_names,
    command_topic,
    reader_qos,
    state_names,
)
from fjr_msgs_py.convert import lockstep_stamp_problem, period_ns
from fjr_msgs_py.errors import ContractError
from fjr_msgs_py.guard import UNKNOWN_NODE_NAME
from fjr_params.spec import ParamError
from fjr_ros.ros import qos_profile
from fjr_ros.spin import make_executor

#: The plugin name the manager finds this class by.
PLUGIN = 'fjr/TopicBridge'
#: Upper bound [s] on one executor wait inside ``read`` (the deadlines are checked between).
WAIT_SLICE_S = 0.1
#: At most this many ready events are taken per drain of the executor.
MAX_DRAIN = 64


def combined_topic_problem(topic: str, joint_names: list[str]) -> str:
    """Why ``topic`` cannot be the combined command topic ('' if it can).

    It must be a valid absolute ROS topic name and none of the contract's own topics.
    """
    try:
        validate_full_topic_name(topic)
    except InvalidTopicNameException as exc:
        return f'not a valid absolute topic name ({str(exc).splitlines()[0].rstrip(":")})'
    taken = {JOINT_STATES, CLOCK, DIAGNOSTICS, REFERENCE, *map(command_topic, joint_names)}
    if topic in taken:
        return "a topic of the contract's own (docs/contract.md § 2)"
    return ''


class _Sample:
    """A received sample: stamp [ns], arrays, arrival [s, steady clock], applied record.

    The applied-voltage record is None when the driver sends none.
    """

    __slots__ = ('stamp', 'pos', 'vel', 'eff', 'arrival', 'applied')

    def __init__(
        self,
        stamp: int,
        pos: np.ndarray,
        vel: np.ndarray,
        eff: np.ndarray,
        arrival: float,
        applied: AppliedVoltage | None = None,
    ) -> None:
        self.stamp, self.pos, self.vel, self.eff, self.arrival = stamp, pos, vel, eff, arrival
        self.applied = applied


class TopicBridge(HardwareInterface):
    """The hardware is a driver process on the topic contract (see the module docstring)."""

    #: Real time: ``read`` waits for the driver's next sample, so the driver paces the loop.
    paces_loop = True
    #: The driver publishes ``/joint_states`` and ``/clock``: the manager must not.
    publishes_states = True
    #: ``write`` publishes the per-joint commands (from this class's node): the manager must
    #: not. False on an instance with ``joint_commands_topic`` (set by :meth:`on_init`): the
    #: bridge publishes the combined message only, the manager the per-joint commands.
    publishes_commands = True

    def __init__(self) -> None:
        self._context: Context | None = None
        self._node: Node | None = None
        self._executor: Any = None
        # Held by the thread that spins the private executor (read/write, or on_error and
        # on_deactivate on the loop's thread); on_error from another thread -- the manager's
        # I/O watchdog while read blocks -- must not spin it: it latches 0 V instead.
        self._spin_lock = threading.Lock()
        # Around a publication of the commands: the watchdog's 0 V and the loop's answer.
        self._pub_lock = threading.Lock()
        self._zero_latched = False
        self.p = TopicBridgeParams.from_values({})  # the defaults until on_init

    # -- lifecycle ---------------------------------------------------------------------------
    def attach(self, context: Context) -> None:
        """Create the bridge's node on this rclpy context (the manager's); before configure."""
        if self._node is not None:
            raise HardwareError('TopicBridge.attach: call it before on_configure')
        self._context = context

    def on_init(self, info: HardwareInfo) -> None:
        """Check the parameters (``ValueError`` naming a bad one)."""
        super().on_init(info)
        try:
            self.p = TopicBridgeParams.from_values(
                hardware_params(TOPIC_BRIDGE_SPECS, info.parameters, PLUGIN)
            )
        except ParamError as exc:
            raise ValueError(f'{PLUGIN}: hardware parameter {exc}') from exc
        if not info.joint_names:
            raise ValueError(f'{PLUGIN}: no joints')
        self.period_ns = period_ns(info.control_period_s)
        joints = list(info.joint_names)
        topic = self.p.joint_commands_topic
        if topic:
            problem = combined_topic_problem(topic, joints)
            if problem:
                raise ValueError(
                    f"{PLUGIN}: hardware parameter 'joint_commands_topic' = {topic!r}: "
                    f"{problem} ('' for the per-joint /<joint>/voltage_command topics)"
                )
        self.publishes_commands = not topic
        # the combined command: name = every joint, effort = the voltages
        self._combined = joint_state_layout(tuple(joints), 0, 0, len(joints)) if topic else None
        self._reader = JointStateReader(
            state_names(joints), JOINT_STATES, optional=applied_names(joints)
        )
        self._enc = ContractEncoder(info.joint_names, [f for f, _ in CONTROLLER_STATE_FIELDS])
        self._reset()

    def _reset(self) -> None:
        self._latest: _Sample | None = None  # the newest sample received
        self._returned: int | None = None  # stamp of the sample read last returned
        self._answered: int | None = None  # stamp the last commands carried
        self._fault = ''  # a contract violation seen by a callback, raised by read
        self._driver_error = ''
        self._first_stamp: int | None = None
        self._activated_at = time.monotonic()
        self._sent: list[bytes] = []  # the last commands' bytes (re-sent in lockstep)
        self._zero_latched = False  # on_error/on_deactivate: 0 V until on_activate
        self.counters = {
            'samples_received': 0,
            'samples_returned': 0,
            'samples_skipped': 0,
            'samples_ignored': 0,
            'commands_sent': 0,
            'commands_resent': 0,
        }

    def on_configure(self) -> None:
        """Create the node: the sample reader, the command writers, the diagnostics reader."""
        context = self._context or rclpy.get_default_context()
        if not context.ok():
            raise HardwareError(
                f'{PLUGIN}: rclpy is not initialised: call rclpy.init() '
                'first, or hand the bridge a context (TopicBridge.attach)'
            )
        info = self.info
        node = Node(self.p.node_name, context=context, start_parameter_services=False)
        self._node = node
        self._sub = node.create_subscription(
            JointState, JOINT_STATES, self._on_sample, qos_profile(reader_qos(info.mode)), raw=True
        )
        topics = (
            [self.p.joint_commands_topic]
            if self._combined is not None
            else [command_topic(j) for j in info.joint_names]
        )
        self._pubs = [
            node.create_publisher(JointState, t, qos_profile(STREAM_QOS)) for t in topics
        ]
        node.create_subscription(
            DiagnosticArray, DIAGNOSTICS, self._on_diagnostics, qos_profile(DIAGNOSTICS_QOS)
        )
        self._executor = make_executor(self.p.executor, context)
        self._executor.add_node(node)

    def on_activate(self) -> None:
        """Start the clock of the first ``read`` (``startup_timeout_s``).

        What arrived since ``on_configure`` is kept: a lockstep driver may have sent sample 0
        already (and a fault seen meanwhile is still raised by ``read``).
        """
        self._require_node()
        self._activated_at = time.monotonic()
        self._zero_latched = False

    def on_deactivate(self) -> None:
        """0 V on every motor: 0 V commands answering the newest unanswered sample.

        From then on until :meth:`on_activate`, 0 V is latched: ``write`` sends 0 V whatever
        it is given, and in real time every new sample is answered with 0 V as it arrives.
        """
        self._zero()

    def on_error(self) -> None:
        """After a fault: 0 V commands, latched, as :meth:`on_deactivate`.

        Callable from any thread, also while ``read`` or ``write`` blocks in another (the
        manager's I/O watchdog): then it does not spin the executor that thread spins; it
        answers the newest unanswered sample with 0 V if there is one, and the latch answers
        the next samples with 0 V the moment the blocked thread's executor takes them.
        """
        self._zero()

    def on_cleanup(self) -> None:
        """Destroy the node and the executor."""
        if self._executor is not None:
            self._executor.shutdown()
            self._executor = None
        if self._node is not None:
            self._node.destroy_node()
            self._node = None

    # -- read / write ------------------------------------------------------------------------
    def read(self, time_ns: int, period_ns: int) -> JointSample:
        """Lockstep: the sample stamped ``time_ns``; real time: the newest new sample.

        Raises
        ------
        HardwareError
            Timeout (naming why no sample came), a bad stamp, a malformed sample, a fault the
            driver reported.
        """
        self._require_node()
        if self.info.mode == 'lockstep':
            sample = self._wait(
                lambda s: s is not None and s.stamp >= time_ns,
                self._lockstep_deadline(),
                f'sample stamped {time_ns} ns',
            )
            if sample.stamp != time_ns:
                raise HardwareError(
                    f"{PLUGIN}: lockstep: driver '{self.p.driver_node}' published sample "
                    f'{sample.stamp} ns while the manager waits for {time_ns} ns: it ran '
                    'ahead without the commands (is it running in real time?)'
                )
        else:
            last = self._returned
            sample = self._wait(
                lambda s: s is not None and (last is None or s.stamp > last),
                self._realtime_deadline(),
                'new sample',
            )
            if last is not None and sample.stamp > last + self.period_ns:
                self.counters['samples_skipped'] += (
                    round((sample.stamp - last) / self.period_ns) - 1
                )
        if self._returned is None:
            self._check_publishers()
        self._returned = sample.stamp
        self.counters['samples_returned'] += 1
        n = self.info.n
        return JointSample(
            stamp_ns=sample.stamp,
            theta=sample.pos[:n],
            theta_dot=sample.vel[:n],
            theta_m=sample.pos[n : 2 * n],
            theta_m_dot=sample.vel[n : 2 * n],
            current=sample.eff[n : 2 * n],
            joint_torque=sample.eff[:n],
            applied=sample.applied,
        )

    def write(self, time_ns: int, period_ns: int, voltages: np.ndarray) -> None:
        """Publish one command per joint, stamped with the sample ``read`` returned last."""
        self._require_node()
        v = np.asarray(voltages, dtype=float)
        if v.shape != (self.info.n,):
            raise HardwareError(
                f'{PLUGIN}: write: need {self.info.n} voltages, got shape {v.shape}'
            )
        if not np.all(np.isfinite(v)):
            raise HardwareError(f'{PLUGIN}: write: non-finite voltage {v.tolist()}')
        if self._returned is None:
            raise HardwareError(f'{PLUGIN}: write before any read: a command answers a sample')
        self._publish(self._returned, np.zeros(self.info.n) if self._zero_latched else v)

    @property
    def node(self) -> Node | None:
        """The bridge's rclpy node (None before ``on_configure``)."""
        return self._node

    def stats(self) -> dict[str, Any]:
        """Counters for the manager's ``/diagnostics``.

        Samples received, returned, skipped (real time: grid periods between two returned
        samples), ignored (not newer than the newest: re-sent or reordered), commands sent,
        commands re-sent (lockstep: a re-sent sample we had answered is answered again).
        """
        return dict(self.counters)

    # -- internals ---------------------------------------------------------------------------
    def _require_node(self) -> None:
        if self._node is None:
            raise HardwareError(f'{PLUGIN}: not configured (on_configure creates the node)')

    def _publish(self, stamp: int, v: np.ndarray, only_unanswered: bool = False) -> bool:
        """Publish the commands ``v`` answering ``stamp``; True if sent.

        ``only_unanswered``: only if ``stamp`` is newer than the last answered one (the
        0 V of :meth:`_zero`, which may race the loop's own answer).
        """
        with self._pub_lock:
            if only_unanswered and self._answered is not None and stamp <= self._answered:
                return False
            if self._combined is not None:
                self._sent = [self._combined.encode(stamp, (), (), v.tolist())]
            else:
                self._sent = [
                    self._enc.command(joint, stamp, x)
                    for joint, x in zip(self.info.joint_names, v.tolist())
                ]
            for pub, data in zip(self._pubs, self._sent):
                pub.publish(data)
            self._answered = stamp
            self.counters['commands_sent'] += len(self._pubs)
        return True

    def _resend(self) -> None:
        """Lockstep: the driver re-sent the sample we answered; answer it again, the same."""
        for pub, data in zip(self._pubs, self._sent):
            pub.publish(data)
        self.counters['commands_resent'] += len(self._pubs)

    def _first_deadline(self) -> float | None:
        if self._latest is None and self._returned is None:
            return self._activated_at + self.p.startup_timeout_s
        return None

    def _lockstep_deadline(self) -> tuple[float, str]:
        first = self._first_deadline()
        if first is not None:
            return first, f'startup_timeout_s = {self.p.startup_timeout_s} s'
        return time.monotonic() + self.p.timeout_s, f'timeout_s = {self.p.timeout_s} s'

    def _realtime_deadline(self) -> tuple[float, str]:
        first = self._first_deadline()
        if first is not None:
            return first, f'startup_timeout_s = {self.p.startup_timeout_s} s'
        assert self._latest is not None
        limit = self.p.realtime.sample_timeout_s
        return self._latest.arrival + limit, f'realtime.sample_timeout_s = {limit} s'

    def _raise_faults(self) -> None:
        if self._fault:
            raise HardwareError(self._fault)
        if self._driver_error:
            raise HardwareError(self._driver_error)

    def _wait(self, ready: Any, deadline: tuple[float, str], what: str) -> _Sample:
        """Spin the private executor until ``ready(latest)``, a fault, or the deadline."""
        with self._spin_lock:
            return self._wait_locked(ready, deadline, what)

    def _wait_locked(self, ready: Any, deadline: tuple[float, str], what: str) -> _Sample:
        until, limit = deadline
        # No drain first: an idle spin_once(0) costs ~0.1 ms, and the real-time reader keeps
        # only the newest sample (KEEP_LAST 1), which the next event's take returns.
        while True:
            self._raise_faults()
            if ready(self._latest):
                assert self._latest is not None
                return self._latest
            remaining = until - time.monotonic()
            if remaining <= 0:
                # The deadline is on the driver's samples, not on when this loop came to
                # take them: what has arrived meanwhile (e.g. while the manager started its
                # loop after its controllers) is taken before the driver is called silent.
                for _ in range(MAX_DRAIN):  # every ready event, not only sample events
                    if ready(self._latest) or self._fault or self._driver_error:
                        break
                    self._executor.spin_once(timeout_sec=0)
                self._raise_faults()
                if ready(self._latest):
                    assert self._latest is not None
                    return self._latest
                raise HardwareError(f'{PLUGIN}: no {what} within {limit}: ' + self._why_silent())
            self._executor.spin_once(timeout_sec=min(remaining, WAIT_SLICE_S))

    def _drain(self) -> None:
        """Take what has arrived since the last spin, without waiting."""
        for _ in range(MAX_DRAIN):
            before = self.counters['samples_received'] + self.counters['samples_ignored']
            self._executor.spin_once(timeout_sec=0)
            if before == self.counters['samples_received'] + self.counters['samples_ignored']:
                return

    def _check_publishers(self) -> None:
        """At the first sample: no node but the driver may publish ``/joint_states``."""
        assert self._node is not None
        driver = self.p.driver_node
        others = sorted(
            {
                i.node_name
                for i in self._node.get_publishers_info_by_topic(JOINT_STATES)
                if i.node_name not in (driver, UNKNOWN_NODE_NAME)
            }
        )
        if others:
            raise HardwareError(
                f'{PLUGIN}: {JOINT_STATES} has publisher(s) {others} besides the driver '
                f"'{driver}': their samples would mix with the driver's (with a TopicBridge "
                f'the controller manager must not publish {JOINT_STATES}; a driver of another '
                "name: set the hardware parameter 'driver_node')"
            )

    def _why_silent(self) -> str:
        """Why no sample came, from what the graph shows."""
        node, driver = self._node, self.p.driver_node
        assert node is not None
        pubs = node.get_publishers_info_by_topic(JOINT_STATES)
        domain = os.environ.get('ROS_DOMAIN_ID', '0 (unset)')
        if not pubs:
            return (
                f"no node publishes {JOINT_STATES}: the driver '{driver}' is not running, "
                f'not started yet, or on another ROS_DOMAIN_ID (this process: {domain})'
            )
        names = ', '.join(sorted({f'{i.node_namespace.rstrip("/")}/{i.node_name}' for i in pubs}))
        lockstep = self.info.mode == 'lockstep'
        best_effort = [
            i.node_name for i in pubs if i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT
        ]
        if lockstep and best_effort:
            return (
                f'{JOINT_STATES} publisher(s) of {best_effort} offer BEST_EFFORT: the '
                'contract requires RELIABLE (this lockstep reader asks RELIABLE, so they '
                'never match)'
            )
        if self._sub.get_publisher_count() == 0:
            return (
                f'{names} publish(es) {JOINT_STATES} but none is matched to this reader '
                '(incompatible QoS, or discovery not complete)'
            )
        seen = (
            'no sample received'
            if self._latest is None
            else f'last sample received: stamp {self._latest.stamp} ns, '
            f'{self.counters["samples_received"]} in all'
        )
        hint = (
            ' In lockstep the driver publishes sample k + 1 only after every joint '
            'answered sample k, and sample 0 only once its start-up wait is over: check '
            'its log.'
            if lockstep
            else ' The driver stopped or stalls.'
        )
        return f'{names} publish(es) {JOINT_STATES}; {seen}.{hint}'

    def _on_sample(self, data: bytes) -> None:
        try:
            stamp, pos, vel, eff = self._reader.read(data)
            applied = None
            if self._reader.has_optional:  # the driver's <joint>_applied entries
                m = 2 * self.info.n
                applied = AppliedVoltage.from_entries(stamp, pos[m:], vel[m:], eff[m:])
        except ContractError as exc:
            self._fault = (
                f"{PLUGIN}: malformed sample from driver '{self.p.driver_node}' "
                f'on {JOINT_STATES}: {exc}'
            )
            return
        if self._latest is not None and stamp <= self._latest.stamp:
            self.counters['samples_ignored'] += 1  # a re-sent or reordered sample
            if stamp == self._answered and self.info.mode == 'lockstep':
                self._resend()  # re-sent because unanswered: our answer was lost, send again
            return
        if self.info.mode == 'lockstep' and not self._fault:
            self._fault = self._lockstep_stamp_fault(stamp)
        self.counters['samples_received'] += 1
        self._latest = _Sample(stamp, pos, vel, eff, time.monotonic(), applied)
        if self._zero_latched and self.info.mode == 'realtime':
            self._publish(stamp, np.zeros(self.info.n), only_unanswered=True)

    def _lockstep_stamp_fault(self, stamp: int) -> str:
        """Why a new lockstep sample stamp breaks the contract ('' if it does not)."""
        driver = self.p.driver_node
        if self._first_stamp is None:
            self._first_stamp = stamp
            if stamp != 0:
                return (
                    f"{PLUGIN}: lockstep: driver '{driver}''s first sample is stamped "
                    f'{stamp} ns; lockstep stamps are simulated time and start at 0 '
                    '(sample k at k * period_ns): is the driver in real-time mode, or '
                    'stamping with the system clock?'
                )
        problem = lockstep_stamp_problem(
            stamp, self._latest.stamp if self._latest else None, self.period_ns
        )
        if problem:
            return (
                f"{PLUGIN}: lockstep: driver '{driver}': {problem} (the manager's control "
                f'period is {self.period_ns} ns: do the periods agree?)'
            )
        return ''

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        driver = self.p.driver_node
        for st in msg.status:
            if st.name == driver and st.level == DiagnosticStatus.ERROR and not self._driver_error:
                self._driver_error = (
                    f"{PLUGIN}: driver '{driver}' reports ERROR on {DIAGNOSTICS}: {st.message}"
                )

    def _zero(self) -> bool:
        """0 V commands answering the newest sample not answered yet, latched; True if sent.

        A driver accepts only commands that answer a sample it published and are newer than
        the last one, so the 0 V must answer a sample: the newest unanswered one, waited for
        up to ``zero_wait_s`` in real time. In lockstep, only the current sample can be
        answered. When none can, the driver's own command timeout applies 0 V; in real time
        the latch answers the next samples with 0 V as they arrive. Called while another
        thread spins the executor (a blocked ``read``), it answers only what has arrived.
        """
        self._zero_latched = True
        if self._node is None or self._executor is None or not self._node.context.ok():
            return False
        if not self._spin_lock.acquire(blocking=False):
            return self._zero_newest()  # the spinning thread's callbacks answer what comes
        try:
            before = self._answered  # in real time the latch answers new samples itself

            def pending() -> bool:
                return self._answered == before and self._unanswered() is None

            self._drain()
            if pending() and self.info.mode == 'realtime':
                deadline = time.monotonic() + self.p.zero_wait_s
                while pending() and time.monotonic() < deadline:
                    self._executor.spin_once(timeout_sec=max(0.0, deadline - time.monotonic()))
            return self._zero_newest() or self._answered != before
        finally:
            self._spin_lock.release()

    def _unanswered(self) -> _Sample | None:
        """The newest sample if no command answered it yet."""
        s = self._latest
        return (
            s if s is not None and (self._answered is None or s.stamp > self._answered) else None
        )

    def _zero_newest(self) -> bool:
        s = self._unanswered()
        return s is not None and self._publish(
            s.stamp, np.zeros(self.info.n), only_unanswered=True
        )
