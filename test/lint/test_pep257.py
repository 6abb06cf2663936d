"""
ROS 2's ament_pep257 over the whole package, as `colcon test` runs it (ros2/demos' test_pep257).

The 'ament' convention: every pydocstyle check except D100-D107 (missing docstrings), D203,
D212 and D404, so multi-line docstrings put their summary on the second line (D213). It runs
in a process of its own, like test_flake8.
"""

import subprocess
import sys

from common import REPO_ROOT
import pytest

CHECK = (
    'import sys; from ament_pep257.main import main; '
    "sys.exit(main(argv=['.', '--exclude', 'build', 'install', 'log']))"
)


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257():
    result = subprocess.run(
        [sys.executable, '-c', CHECK], cwd=REPO_ROOT, capture_output=True, text=True, timeout=300
    )
    for expected in ('./setup.py', './psomdp_core/', './psomdp_ros/', './test/', './bench/'):
        assert f'checking {expected}' in result.stdout, f'ament_pep257 did not check {expected}'
    assert result.returncode == 0, f'code style errors / warnings:\n{result.stderr[-20000:]}'
