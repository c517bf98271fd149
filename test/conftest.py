"""Test-session set-up: DDS stays on loopback and this session gets a ROS_DOMAIN_ID of its own.

Set at import time, before any test starts rclpy, so every in-process node and every child
process inherits it; parallel test sessions lease different domains (fjr_bringup.rosenv).
"""

from __future__ import annotations

import os

import pytest

from fjr_bringup.rosenv import lease_domain

_LEASE = lease_domain()
os.environ['ROS_DOMAIN_ID'] = str(_LEASE.domain_id)
os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_LOCALHOST_ONLY', None)


@pytest.fixture(scope='session')
def ros_domain_id() -> int:
    """The ROS_DOMAIN_ID of this test session."""
    return _LEASE.domain_id
