"""The topic contract shared by the plant (or a hardware driver), controllers and tools.

ROS-free: names, message types, QoS and field meanings. Standard message types only:

- ``/joint_states`` (sensor_msgs/msg/JointState), **one message per sample**: ``name`` = the
  joint names, then ``<joint>_motor`` for each; joint entries: position θ [rad], velocity θ̇
  [rad/s], effort = joint torque K (r θm − θ) [N m]; motor entries: position θm [rad],
  velocity θ̇m [rad/s] (rotor side of the gear), effort = armature current Ia [A].
  Optional, after them: ``<joint>_applied`` for each joint, what the motor received
  (:func:`applied_entries`: position ∫ v dt [V s], velocity the voltage in force [V],
  effort its age [s]); readers that do not know it ignore it.
- ``/reference`` (trajectory_msgs/msg/JointTrajectory): windows of θd [rad], θ̇d [rad/s] on
  the control grid; header stamp = the trajectory's start t_0, point k at
  ``time_from_start`` = k · period_ns.
- ``/<joint>/voltage_command`` (sensor_msgs/msg/JointState): name = [joint], effort = [v]
  [V] to hold until the next command; stamp = the sample it answers.
- ``/<joint>/controller_state`` (sensor_msgs/msg/JointState), every n-th answered sample:
  name = ['<joint>/<field>' ...] (:data:`CONTROLLER_STATE_FIELDS`), position = their values.
- ``/clock`` (rosgraph_msgs/msg/Clock): simulated time, lockstep only.
- ``/diagnostics`` (diagnostic_msgs/msg/DiagnosticArray): timing and fault reports.
- ``/fjr/run_info`` (std_msgs/msg/String): JSON run description, bags only.
- ``/robot_description`` (std_msgs/msg/String, latched): the arm's URDF, published by the
  plant (as robot_state_publisher does) and in every bag.
- ``/tf`` (tf2_msgs/msg/TFMessage): the link frames from the recorded θ, every
  :data:`TF_PERIOD_S` of sample stamps; bags only (written by the simulator and the recorder).

Stamps: the sample of control step k is stamped t_k = t_0 + k · period_ns with
``period_ns = round(ε · 1e9)``; t_0 = 0 in lockstep (simulated time), the wall-clock time of
the first sample in real time. A command answering sample k carries the stamp t_k.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Sequence

from fjr_msgs_py.convert import NS_PER_S
from fjr_msgs_py.errors import ContractError

if TYPE_CHECKING:
    import numpy as np

#: Levels of a ``/diagnostics`` status (diagnostic_msgs/DiagnosticStatus OK, WARN, ERROR; the
#: message carries the level as one byte).
OK, WARN, ERROR = 0, 1, 2

JOINT_STATES = '/joint_states'
REFERENCE = '/reference'
CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'
RUN_INFO = '/fjr/run_info'
ROBOT_DESCRIPTION = '/robot_description'
TF = '/tf'
#: /tf in bags: one message per TF_PERIOD_S [s] of sample stamps (what a 3D view needs).
TF_PERIOD_S = 0.02
TF_TYPE = 'tf2_msgs/msg/TFMessage'

JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
TRAJECTORY_TYPE = 'trajectory_msgs/msg/JointTrajectory'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'
STRING_TYPE = 'std_msgs/msg/String'

#: Suffix of the motor entries of ``/joint_states`` (``joint2`` -> ``joint2_motor``).
MOTOR_SUFFIX = '_motor'

#: Suffix of the optional applied-voltage entries of ``/joint_states`` (``joint2_applied``).
APPLIED_SUFFIX = '_applied'

#: Fields of ``/<joint>/controller_state`` in order, with units.
CONTROLLER_STATE_FIELDS: tuple[tuple[str, str], ...] = (
    ('u_unclipped', 'V'),
    ('vd_hat', 'V'),
    ('theta_md', 'rad'),
    ('theta_md_dot', 'rad/s'),
    ('error', 'rad'),
    ('integral', 'rad s'),
    ('saturated', '1 if |U| > u_max else 0'),
)

#: The two modes every node runs in.
MODES: tuple[str, ...] = ('lockstep', 'realtime')
#: The rclpy executors a node can spin with (``executor`` parameters; made by
#: :func:`fjr_ros.spin.make_executor`).
EXECUTORS: tuple[str, ...] = ('events', 'single')


def motor_name(joint: str) -> str:
    """Name of a joint's motor entry in ``/joint_states``, ``<joint>_motor``."""
    return f'{joint}{MOTOR_SUFFIX}'


def state_names(joints: tuple[str, ...] | list[str]) -> list[str]:
    """``name`` of a ``/joint_states`` sample: the joints, then their motors."""
    return [*joints, *(motor_name(j) for j in joints)]


def applied_name(joint: str) -> str:
    """Name of a joint's applied-voltage entry of ``/joint_states``, ``<joint>_applied``."""
    return f'{joint}{APPLIED_SUFFIX}'


def applied_names(joints: tuple[str, ...] | list[str]) -> list[str]:
    """The optional applied-voltage entries of a ``/joint_states`` sample, in joint order."""
    return [applied_name(j) for j in joints]


def applied_entries(
    stamp_ns: int,
    volt_seconds: Sequence[float] | np.ndarray,
    volts: Sequence[float] | np.ndarray,
    since_ns: Sequence[int] | np.ndarray,
) -> tuple[list[float], list[float], list[float]]:
    """The ``<joint>_applied`` entries' (position, velocity, effort) of one sample.

    Parameters
    ----------
    stamp_ns : int
        The sample's stamp [ns].
    volt_seconds : sequence of float, shape (n,)
        ∫ v dt [V s] of the voltage each motor received since the driver's sample 0.
    volts : sequence of float, shape (n,)
        The voltage [V] in force at the sample's instant.
    since_ns : sequence of int, shape (n,)
        When it took effect [ns, the stamps' clock], at or before ``stamp_ns``.

    Returns
    -------
    position, velocity, effort : list of float
        ∫ v dt [V s]; volts [V]; age ``(stamp_ns − since_ns) / 1e9`` [s] (exact to the
        nanosecond for ages below 2^51 ns, 26 days: :func:`applied_from_entries`).
    """
    age = [(stamp_ns - int(s)) / NS_PER_S for s in since_ns]
    return [float(x) for x in volt_seconds], [float(x) for x in volts], age


def applied_from_entries(
    stamp_ns: int,
    position: Sequence[float] | np.ndarray,
    velocity: Sequence[float] | np.ndarray,
    effort: Sequence[float] | np.ndarray,
) -> tuple[list[float], list[float], list[int]]:
    """(∫ v dt [V s], volts [V], since [ns]) from the ``<joint>_applied`` entries.

    The inverse of :func:`applied_entries`: since = ``stamp_ns − round(effort · 1e9)``.

    Raises
    ------
    ContractError
        An age (effort) that is negative: a voltage cannot take effect after the sample
        that reports it.
    """
    if any(not a >= 0.0 for a in effort):
        raise ContractError(
            f'{JOINT_STATES}: <joint>{APPLIED_SUFFIX} effort (the age of the voltage in '
            f'force, s) must be >= 0, got {list(effort)}'
        )
    since = [stamp_ns - round(a * NS_PER_S) for a in effort]
    return [float(x) for x in position], [float(x) for x in velocity], since


def command_topic(joint: str) -> str:
    """Voltage-command topic of one joint, ``/<joint>/voltage_command``."""
    return f'/{joint}/voltage_command'


def controller_state_topic(joint: str) -> str:
    """Controller diagnostics topic of one joint, ``/<joint>/controller_state``."""
    return f'/{joint}/controller_state'


def controller_node_name(joint: str) -> str:
    """Node name of the voltage controller of one joint, ``<joint>_controller``."""
    return f'{joint}_controller'


@dataclass(frozen=True)
class QosSpec:
    """A ROS-free QoS description.

    Attributes
    ----------
    reliable : bool
        RELIABLE when True, BEST_EFFORT otherwise.
    depth : int
        KEEP_LAST depth.
    transient_local : bool
        TRANSIENT_LOCAL (latched) durability when True, VOLATILE otherwise.
    """

    reliable: bool = True
    depth: int = 100
    transient_local: bool = False


#: What publishers of samples and commands offer: reliable with a deep writer history, so
#: that a recorder (and the lockstep graph) loses nothing, while a reader that asks for
#: KEEP_LAST 1 never builds a backlog.
STREAM_QOS = QosSpec(reliable=True, depth=1000)
#: Lockstep readers (controllers, plant): reliable; only one sample is in flight at a time.
LOCKSTEP_READER_QOS = QosSpec(reliable=True, depth=10)
#: Real-time readers (controllers of samples, plant of commands): the newest sample wins.
#: Best effort, KEEP_LAST 1: a late reader takes the newest sample, never a queue.
REALTIME_READER_QOS = QosSpec(reliable=False, depth=1)
#: The trajectory node's first-sample reader (real time): RELIABLE and deep, so that the
#: driver's sample 0, published once this reader is matched on the driver's side, is
#: delivered even while the reader's side of discovery is still under way (a best-effort
#: reader drops it, and t_0 came 1-36 samples late); the first sample taken is sample 0.
FIRST_SAMPLE_QOS = QosSpec(reliable=True, depth=1000)
#: Reference windows: latched, so that a late-joining controller gets the current ones.
REFERENCE_QOS = QosSpec(reliable=True, depth=4, transient_local=True)
#: /clock as the plant offers it (lockstep).
CLOCK_QOS = QosSpec(reliable=True, depth=10)
#: Latched run description.
LATCHED_QOS = QosSpec(reliable=True, depth=1, transient_local=True)
#: Diagnostics, as diagnostic_updater publishes them.
DIAGNOSTICS_QOS = QosSpec(reliable=True, depth=100)


def reader_qos(mode: str) -> QosSpec:
    """QoS of a controller's sample subscription or the plant's command subscriptions."""
    return REALTIME_READER_QOS if mode == 'realtime' else LOCKSTEP_READER_QOS


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the contract."""

    name: str
    msgtype: str
    qos: QosSpec
    description: str
    #: False for topics written into bags only (the recorder does not subscribe them).
    live: bool = True


def contract_topics(joint_names: tuple[str, ...] | list[str]) -> list[TopicSpec]:
    """Every recorded topic of the contract for the given joints, in a stable order.

    ``/clock`` is not among them: it carries nothing the sample stamps do not.
    """
    topics = [
        TopicSpec(
            JOINT_STATES,
            JOINT_STATE_TYPE,
            STREAM_QOS,
            'θ [rad], θ̇ [rad/s], joint torque [N m]; <joint>_motor: θm [rad], θ̇m [rad/s], Ia [A]',
        ),
        TopicSpec(
            REFERENCE,
            TRAJECTORY_TYPE,
            REFERENCE_QOS,
            'windows of θd [rad], θ̇d [rad/s] on the control grid',
        ),
    ]
    for j in joint_names:
        topics.append(
            TopicSpec(
                command_topic(j),
                JOINT_STATE_TYPE,
                STREAM_QOS,
                f'voltage command of {j} [V] in effort',
            )
        )
        topics.append(
            TopicSpec(
                controller_state_topic(j),
                JOINT_STATE_TYPE,
                STREAM_QOS,
                f'voltage-law internals of {j}',
            )
        )
    topics.append(
        TopicSpec(DIAGNOSTICS, DIAGNOSTICS_TYPE, DIAGNOSTICS_QOS, 'timing and fault reports')
    )
    topics.append(TopicSpec(RUN_INFO, STRING_TYPE, LATCHED_QOS, 'run description (JSON)'))
    topics.append(TopicSpec(ROBOT_DESCRIPTION, STRING_TYPE, LATCHED_QOS, 'the arm as URDF'))
    topics.append(TopicSpec(TF, TF_TYPE, STREAM_QOS, 'link frames from θ (bags only)', live=False))
    return topics


def tf_every(period_ns: int) -> int:
    """Samples per /tf message in a bag (>= 1)."""
    return max(1, round(TF_PERIOD_S * 1e9 / period_ns))


#: Every QoS of the contract by topic and role: the table of docs/contract.md.
QOS_ROLES: tuple[tuple[str, str, QosSpec], ...] = (
    (JOINT_STATES, 'driver (writer)', STREAM_QOS),
    (JOINT_STATES, 'controller or TopicBridge reader, lockstep', LOCKSTEP_READER_QOS),
    (JOINT_STATES, 'controller or TopicBridge reader, real time', REALTIME_READER_QOS),
    (JOINT_STATES, 'trajectory reader, real time (until the first sample)', FIRST_SAMPLE_QOS),
    ('/<joint>/voltage_command', 'controller or TopicBridge (writer)', STREAM_QOS),
    ('/<joint>/voltage_command', 'driver reader, lockstep', LOCKSTEP_READER_QOS),
    ('/<joint>/voltage_command', 'driver reader, real time', REALTIME_READER_QOS),
    ('/<joint>/controller_state', 'controller (writer)', STREAM_QOS),
    (CLOCK, 'driver (writer), lockstep only', CLOCK_QOS),
    (CLOCK, 'trajectory reader, lockstep', REALTIME_READER_QOS),
    (REFERENCE, 'trajectory (writer) and every reader', REFERENCE_QOS),
    (DIAGNOSTICS, 'every writer (driver, nodes); readers the same', DIAGNOSTICS_QOS),
    (ROBOT_DESCRIPTION, 'driver or plant (writer), latched', LATCHED_QOS),
)


def describe_qos(q: QosSpec) -> str:
    """``RELIABLE, KEEP_LAST 1000, VOLATILE`` and the like."""
    return (
        f'{"RELIABLE" if q.reliable else "BEST_EFFORT"}, KEEP_LAST {q.depth}, '
        f'{"TRANSIENT_LOCAL" if q.transient_local else "VOLATILE"}'
    )


def qos_table() -> str:
    """A Markdown table of :data:`QOS_ROLES` (docs/contract.md holds it; a test checks)."""
    lines = ['| topic | who | QoS |', '|---|---|---|']
    lines += [f'| `{t}` | {who} | {describe_qos(q)} |' for t, who, q in QOS_ROLES]
    return '\n'.join(lines)
