"""
ROS 2's ament_flake8 over the whole package, as `colcon test` runs it (ros2/demos' test_flake8).

ament_flake8 checks every Python file under the working directory, the package root, with its
own configuration (ament_flake8.ini: 99 columns, single quotes, google import order, docstrings);
directories whose names start with '.' or '_' (.venv, caches) are skipped, and so are the
build, install and log directories of a `colcon build` run inside the source tree.

It runs in a process of its own (linting.run_linter).
"""

from linting import CHECKED, run_linter
import pytest


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8():
    result = run_linter('ament_flake8.main', ['--exclude', 'build', 'install', 'log'])
    for expected in CHECKED:
        assert f'* {expected}' in result.stdout, f'ament_flake8 did not check {expected}'
    assert result.returncode == 0, f'code style errors / warnings:\n{result.stdout[-20000:]}'
