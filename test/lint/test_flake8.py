"""
ROS 2's ament_flake8 over the whole package, as `colcon test` runs it (ros2/demos' test_flake8).

ament_flake8 checks every Python file under the working directory, the package root, with its
own configuration (ament_flake8.ini: 99 columns, single quotes, google import order, docstrings);
directories whose names start with '.' or '_' (.venv, caches) are skipped, and so are the
build, install and log directories of a `colcon build` run inside the source tree.

It runs in a process of its own: its worker pool forks, and a fork of a test process whose
rclpy and DDS threads are running (the ROS tests) crashes.
"""

import subprocess
import sys

from common import REPO_ROOT
import pytest

CHECK = (
    'import sys; from ament_flake8.main import main; '
    "sys.exit(main(argv=['--exclude', 'build', 'install', 'log']))"
)


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    result = subprocess.run(
        [sys.executable, '-c', CHECK], cwd=REPO_ROOT, capture_output=True, text=True, timeout=300
    )
    for expected in ('./setup.py', './psomdp_core/', './psomdp_ros/', './test/', './bench/'):
        assert f'* {expected}' in result.stdout, f'ament_flake8 did not check {expected}'
    assert result.returncode == 0, f'code style errors / warnings:\n{result.stdout[-20000:]}'
