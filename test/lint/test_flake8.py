"""
ROS 2's ament_flake8 over the whole package, as `colcon test` runs it (ros2/demos' test_flake8).

ament_flake8 checks every Python file under the working directory, the package root, with its
own configuration (ament_flake8.ini: 99 columns, single quotes, google import order, docstrings);
directories whose names start with '.' or '_' (.venv, caches) are skipped, and so are the
build, install and log directories of a `colcon build` run inside the source tree.
"""

from ament_flake8.main import main_with_errors
from common import REPO_ROOT
import pytest


@pytest.mark.flake8
@pytest.mark.linter
def test_flake8(monkeypatch, capsys):
    monkeypatch.chdir(REPO_ROOT)
    rc, errors = main_with_errors(argv=['--exclude', 'build', 'install', 'log'])
    checked = capsys.readouterr().out
    for expected in ('./setup.py', './psomdp_core/', './psomdp_ros/', './test/', './bench/'):
        assert f'* {expected}' in checked, f'ament_flake8 did not check {expected}:\n{checked}'
    assert rc == 0, f'Found {len(errors)} code style errors / warnings:\n' + '\n'.join(errors)
