"""Every test runs with loopback-only ROS discovery, so nothing reaches a robot on the LAN.

Each pytest process (each worker of `-n`) holds a ROS domain of its own for what runs on the
default one, and every graph of a test takes another (`own_domain`), so that tests running at
once, or two suites on one machine, never meet.
"""
import contextlib
import os

import pytest

from nmpcb_bringup.launcher import own_domain

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
_held = contextlib.ExitStack()
os.environ['ROS_DOMAIN_ID'] = str(_held.enter_context(own_domain()))


@pytest.fixture
def ros_domain():
    """Hold, for this test, a ROS domain id that no other test, graph or bench of this machine holds."""
    with own_domain() as domain:
        yield domain
