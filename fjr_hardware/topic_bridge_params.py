"""The parameters of ``fjr/TopicBridge`` (ROS-free data; :mod:`fjr_hardware.topic_bridge`)."""

from __future__ import annotations

from fjr_msgs_py.contract import EXECUTORS
from fjr_params.spec import ParamSpec

TOPIC_BRIDGE_SPECS: list[ParamSpec] = [
    ParamSpec(
        'node_name',
        'string',
        "the bridge's rclpy node: the publisher of every "
        '/<joint>/voltage_command, or of joint_commands_topic (a driver that checks its '
        'commander expects it)',
        default='topic_bridge',
    ),
    ParamSpec(
        'driver_node',
        'string',
        'node that publishes /joint_states (and /clock in '
        'lockstep): named in errors; an ERROR status of that name on /diagnostics is '
        'a hardware fault',
        default='plant',
    ),
    ParamSpec(
        'timeout_s',
        'double',
        "lockstep: wall time [s] read(t_k) waits for the driver's sample stamped t_k",
        default=10.0,
        min=0.001,
        max=1e6,
    ),
    ParamSpec(
        'startup_timeout_s',
        'double',
        'wall time [s] the first read waits for the '
        "driver's first sample (its start-up and discovery), both modes",
        default=120.0,
        min=0.001,
        max=1e6,
    ),
    ParamSpec(
        'realtime.sample_timeout_s',
        'double',
        'real time: no new sample for this long '
        '[s, steady clock] means the driver is silent or dead (HardwareError)',
        default=0.1,
        min=1e-6,
        max=1e6,
    ),
    ParamSpec(
        'zero_wait_s',
        'double',
        'on deactivate or error: wall time [s] to wait for a '
        'sample the 0 V commands can answer (a driver accepts only answers to its '
        'samples)',
        default=0.05,
        min=0.0,
        max=1e3,
    ),
    ParamSpec(
        'executor',
        'string',
        "executor of the bridge's node, spun inside read and "
        "write: events (rclpy's EventsExecutor) or single (SingleThreadedExecutor)",
        default='events',
        choices=EXECUTORS,
    ),
    ParamSpec(
        'joint_commands_topic',
        'string',
        "'': one /<joint>/voltage_command per joint per answer (the contract's default); a "
        'topic name (absolute, e.g. /joint_commands): one sensor_msgs/JointState per answer '
        'on it, name = every joint, effort = the voltages [V], stamped with the sample it '
        "answers (topic_based_ros2_control's convention); the manager's hosted controllers "
        'then publish the per-joint commands for the recorder and tools',
        default='',
    ),
]
