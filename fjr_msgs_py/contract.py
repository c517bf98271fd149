"""The topic contract shared by the plant (or a hardware driver), controllers and tools.

ROS-free: names, message types, QoS and field meanings. Every message carries a header stamp
in simulated time (or, in real-time mode, wall time). Standard message types only:

=========================  ==========================  ===========================================
topic                      type                        fields (units)
=========================  ==========================  ===========================================
``/joint_states``          sensor_msgs/msg/JointState  name = joint names; position θ [rad];
                                                       velocity θ̇ [rad/s]; effort = transmitted
                                                       joint torque K (r θm − θ) [N m]
``/motor_states``          sensor_msgs/msg/JointState  name = joint names (motor of that joint);
                                                       position θm [rad]; velocity θ̇m [rad/s]
                                                       (rotor side of the gear); effort = motor
                                                       torque km Ia [N m]
``/motor_currents``        sensor_msgs/msg/JointState  name = joint names; effort = armature
                                                       current Ia [A]; position, velocity empty
``/reference``             sensor_msgs/msg/JointState  name = joint names; position θd [rad];
                                                       velocity θ̇d [rad/s]
``/<joint>/voltage_command``  sensor_msgs/msg/JointState  name = [joint]; effort = [v] motor
                                                       voltage [V] to hold until the next command
``/<joint>/controller_state`` sensor_msgs/msg/JointState  name = ['<joint>/<field>' ...] for
                                                       :data:`CONTROLLER_STATE_FIELDS`;
                                                       position = their values
``/clock``                 rosgraph_msgs/msg/Clock     simulated time (lockstep mode only)
``/diagnostics``           diagnostic_msgs/msg/DiagnosticArray  timing and fault reports
``/fjr/run_info``          std_msgs/msg/String         JSON: scenario, parameters (latched)
=========================  ==========================  ===========================================

Stamps: in lockstep mode the state of control step k is stamped t_k = k · period_ns, with
``period_ns = round(ε · 1e9)``; a command or reference answering that state carries the same
stamp.
"""

from __future__ import annotations

from dataclasses import dataclass

JOINT_STATES = '/joint_states'
MOTOR_STATES = '/motor_states'
MOTOR_CURRENTS = '/motor_currents'
REFERENCE = '/reference'
CLOCK = '/clock'
DIAGNOSTICS = '/diagnostics'
RUN_INFO = '/fjr/run_info'

JOINT_STATE_TYPE = 'sensor_msgs/msg/JointState'
CLOCK_TYPE = 'rosgraph_msgs/msg/Clock'
DIAGNOSTICS_TYPE = 'diagnostic_msgs/msg/DiagnosticArray'
STRING_TYPE = 'std_msgs/msg/String'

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


#: State, reference and command topics: reliable, so the lockstep graph loses nothing.
STREAM_QOS = QosSpec(reliable=True, depth=1000)
#: /clock as the plant offers it (reliable; rclpy's time source subscribes best effort).
CLOCK_QOS = QosSpec(reliable=True, depth=1000)
#: Latched run description.
LATCHED_QOS = QosSpec(reliable=True, depth=1, transient_local=True)
#: Diagnostics, as diagnostic_updater publishes them.
DIAGNOSTICS_QOS = QosSpec(reliable=True, depth=100)


@dataclass(frozen=True)
class TopicSpec:
    """One topic of the contract."""

    name: str
    msgtype: str
    qos: QosSpec
    description: str


def contract_topics(joint_names: tuple[str, ...] | list[str]) -> list[TopicSpec]:
    """Every topic of the contract for the given joints, in a stable order."""
    topics = [
        TopicSpec(CLOCK, CLOCK_TYPE, CLOCK_QOS, 'simulated time'),
        TopicSpec(JOINT_STATES, JOINT_STATE_TYPE, STREAM_QOS,
                  'θ [rad], θ̇ [rad/s], transmitted torque [N m]'),
        TopicSpec(MOTOR_STATES, JOINT_STATE_TYPE, STREAM_QOS,
                  'θm [rad], θ̇m [rad/s], motor torque km·Ia [N m]'),
        TopicSpec(MOTOR_CURRENTS, JOINT_STATE_TYPE, STREAM_QOS, 'Ia [A] in effort'),
        TopicSpec(REFERENCE, JOINT_STATE_TYPE, STREAM_QOS, 'θd [rad], θ̇d [rad/s]'),
    ]
    for j in joint_names:
        topics.append(TopicSpec(command_topic(j), JOINT_STATE_TYPE, STREAM_QOS,
                                f'voltage command of {j} [V] in effort'))
        topics.append(TopicSpec(controller_state_topic(j), JOINT_STATE_TYPE, STREAM_QOS,
                                f'voltage-law internals of {j}'))
    topics.append(TopicSpec(DIAGNOSTICS, DIAGNOSTICS_TYPE, DIAGNOSTICS_QOS,
                            'timing and fault reports'))
    topics.append(TopicSpec(RUN_INFO, STRING_TYPE, LATCHED_QOS, 'run description (JSON)'))
    return topics
