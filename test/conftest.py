"""
Test set-up shared by both trees: ROS 2 traffic stays on loopback, CI draws fixed examples.

``test/core`` needs the library's requirements, not ROS (``pytest test/core`` runs without it);
``test/ros`` holds the launch-free node tests and their harness (``test/ros/conftest.py``).
"""

from __future__ import annotations

import os

from hypothesis import settings
import pytest

os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
os.environ.pop('ROS_STATIC_PEERS', None)
# Fast DDS over UDP loopback only, without its shared-memory transport: the tests kill node
# processes on purpose, and a killed participant's shared-memory port stays full, so a later
# participant's first write (its rosout line) waits on it without end. UDP keeps no such
# state between processes. The nodes themselves keep Fast DDS's default transports.
os.environ['FASTDDS_BUILTIN_TRANSPORTS'] = 'UDPv4'

# CI runs the same hypothesis examples every time (a red CI is then reproducible); a local
# run draws new ones, to keep finding cases.
settings.register_profile('ci', derandomize=True, print_blob=True)
if os.environ.get('CI'):
    settings.load_profile('ci')


@pytest.fixture(scope='session', autouse=True)
def _ros_home(tmp_path_factory):
    """Keep ROS log files and default policy caches out of the user's home directory."""
    home = tmp_path_factory.mktemp('ros_home')
    os.environ['ROS_HOME'] = str(home)
    os.environ['ROS_LOG_DIR'] = str(home / 'log')
