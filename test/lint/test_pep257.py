"""
ROS 2's ament_pep257 over the whole package, as `colcon test` runs it (ros2/demos' test_pep257).

The 'ament' convention: every pydocstyle check except D100-D107 (missing docstrings), D203,
D212 and D404, so multi-line docstrings put their summary on the second line (D213).
"""

from ament_pep257.main import main
from common import REPO_ROOT
import pytest


@pytest.mark.linter
@pytest.mark.pep257
def test_pep257(monkeypatch, capsys):
    monkeypatch.chdir(REPO_ROOT)
    rc = main(argv=['.', '--exclude', 'build', 'install', 'log'])
    output = capsys.readouterr()
    for expected in ('./setup.py', './psomdp_core/', './psomdp_ros/', './test/', './bench/'):
        assert f'checking {expected}' in output.out, f'ament_pep257 did not check {expected}'
    assert rc == 0, 'Found code style errors / warnings:\n' + output.err
