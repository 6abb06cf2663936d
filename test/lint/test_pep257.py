"""
ROS 2's ament_pep257 over the whole package, as `colcon test` runs it (ros2/demos' test_pep257).

The 'ament' convention: every pydocstyle check except D100-D107 (missing docstrings), D203,
D212 and D404, so multi-line docstrings put their summary on the second line (D213). It runs
in a process of its own, like test_flake8.
"""

from linting import CHECKED, run_linter
import pytest


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    result = run_linter('ament_pep257.main', ['.', '--exclude', 'build', 'install', 'log'])
    for expected in CHECKED:
        assert f'checking {expected}' in result.stdout, f'ament_pep257 did not check {expected}'
    assert result.returncode == 0, f'code style errors / warnings:\n{result.stderr[-20000:]}'
