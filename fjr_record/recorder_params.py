"""Parameter specifications of the recorder node (ROS-free data, as */node_params.py)."""

from __future__ import annotations

from fjr_msgs_py.contract import RUN_INFO
from fjr_msgs_py.guard_params import GUARD_SPECS
from fjr_params.spec import ParamSpec

RECORDER_SPECS: list[ParamSpec] = [
    ParamSpec('joint_names', 'string_array', 'joint names whose /<joint>/... topics are recorded'),
    ParamSpec('bag_path', 'string', 'bag directory to create (must not exist)'),
    ParamSpec(
        'run_info_file',
        'string',
        f'JSON file recorded once on {RUN_INFO} (path; empty = none)',
        default='',
    ),
    ParamSpec(
        'stop_after_stamp_ns',
        'int',
        'header stamp [ns]: close the bag and exit once every stream topic has delivered '
        'a message stamped at or after it (0 = until signalled)',
        default=0,
        min=0,
        max=2**62,
    ),
    ParamSpec(
        'controller_state_stop_stamp_ns',
        'int',
        'header stamp [ns]: with stop_after_stamp_ns, also wait until every '
        '/<joint>/controller_state (decimated) delivered this stamp, its last before the '
        'stop (0 = do not wait for controller states)',
        default=0,
        min=0,
        max=2**62,
    ),
    ParamSpec(
        'min_publishers',
        'int',
        'log readiness once every stream topic has at least '
        'this many publishers (count; 0 = no readiness check)',
        default=0,
        min=0,
        max=1000,
    ),
    ParamSpec(
        'executor',
        'string',
        "rclpy executor: 'events' = "
        'rclpy.experimental.EventsExecutor (about 30 us of CPU per message), '
        "'single' = SingleThreadedExecutor (about 80 us per message)",
        default='events',
    ),
    *GUARD_SPECS,
]
