"""The expected publishers of the foreign-publisher guard, from its parameters."""

from __future__ import annotations

from fjr_msgs_py.guard import expected_from_params
from fjr_msgs_py.guard_gen import GuardParams

TOPICS = {
    '/joint_states': 'states',
    '/reference': 'reference',
    '/joint1/voltage_command': 'command:joint1',
    '/joint2/controller_state': 'command:joint2',
}


def test_one_expected_publisher_per_topic_by_default():
    p = GuardParams.from_values({})
    assert expected_from_params(p, ['joint1', 'joint2'], TOPICS) == {
        '/joint_states': ['plant'],
        '/reference': ['trajectory'],
        '/joint1/voltage_command': ['joint1_controller'],
        '/joint2/controller_state': ['joint2_controller'],
    }


def test_several_expected_publishers_separated_by_commas():
    p = GuardParams.from_values(
        {
            'expected_publishers.states': 'plant, driver',
            'expected_publishers.commands': 'topic_bridge,{joint}_controller,',
        }
    )
    out = expected_from_params(p, ['joint1', 'joint2'], TOPICS)
    assert out['/joint_states'] == ['plant', 'driver']
    assert out['/joint1/voltage_command'] == ['topic_bridge', 'joint1_controller']
    assert out['/joint2/controller_state'] == ['topic_bridge', 'joint2_controller']
