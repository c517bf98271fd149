"""The parameters every node that consumes contract topics declares (ROS-free data).

What they do: :mod:`fjr_msgs_py.guard`.
"""

from __future__ import annotations

from fjr_params.spec import ParamSpec

#: Default node names of the graph's publishers.
DEFAULT_STATES_PUBLISHER = 'plant'
DEFAULT_REFERENCE_PUBLISHER = 'trajectory'
DEFAULT_COMMAND_PUBLISHER = '{joint}_controller'

#: The parameters every node that consumes contract topics declares.
GUARD_SPECS: list[ParamSpec] = [
    ParamSpec(
        'foreign_publishers',
        'string',
        'what a publisher of a node other than the '
        'expected one on a consumed topic does: stop (report and end the run) or warn '
        '(report and go on)',
        default='stop',
    ),
    ParamSpec(
        'foreign_publishers_check_period_s',
        'double',
        'period of the check of the ROS graph for foreign publishers [s, steady clock]',
        default=0.5,
        min=0.01,
        max=60.0,
    ),
    ParamSpec(
        'expected_publishers.states',
        'string',
        'node that publishes /joint_states and /clock (the plant, or a hardware driver)',
        default=DEFAULT_STATES_PUBLISHER,
    ),
    ParamSpec(
        'expected_publishers.reference',
        'string',
        'node that publishes /reference',
        default=DEFAULT_REFERENCE_PUBLISHER,
    ),
    ParamSpec(
        'expected_publishers.commands',
        'string',
        'node that publishes '
        "/<joint>/voltage_command and /<joint>/controller_state; '{joint}' is replaced "
        'by the joint name; several names separated by commas (the controller '
        'manager with fjr/TopicBridge: topic_bridge,{joint}_controller)',
        default=DEFAULT_COMMAND_PUBLISHER,
    ),
]
