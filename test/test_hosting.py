"""fjr_manager.hosting's graph hint for a missing reference (a stand-in node, no ROS)."""

from __future__ import annotations

import pytest

from fjr_manager.hosting import reference_hint


class Graph:
    """What ``reference_hint`` asks of a node: publisher counts per topic."""

    def __init__(self, **publishers: int) -> None:
        self.publishers = publishers

    def count_publishers(self, topic: str) -> int:
        return self.publishers.get(topic.strip('/'), 0)


@pytest.mark.parametrize(
    'publishers, mode, says',
    [
        ({}, 'lockstep', 'no node publishes /reference: is the trajectory node running?'),
        ({}, 'realtime', 'no node publishes /reference: is the trajectory node running?'),
        ({'reference': 1}, 'lockstep', 'no node publishes /clock, which the trajectory node'),
        ({'reference': 1}, 'realtime', 'no window has come'),
        ({'reference': 1, 'clock': 1}, 'lockstep', 'no window has come'),
    ],
)
def test_the_hint_names_the_missing_publisher(publishers, mode, says):
    assert says in reference_hint(Graph(**publishers), mode)
