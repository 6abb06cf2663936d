"""psomdp_demo (`make demo`): both nodes as processes, one episode, one summary line."""

from __future__ import annotations

import os
import re
import subprocess
import sys

from psomdp_core.files.policy_cache import load_or_solve
from psomdp_core.maps.gridworld import load_map
from psomdp_ros.map_loading import default_map_path

SUMMARY = re.compile(
    r'^ticks=(\d+) check-ins=(\d+) goal_reached=(yes|no) discounted_return=(-?[\d.]+) '
    r'predicted_U\*\(start\)=(-?[\d.]+) dilatory_ticks=(\d+)$'
)


def test_demo_runs_the_closed_loop_to_the_goal_and_prints_one_summary_line(
    ros_domain_id, tmp_path
):
    environment = {**os.environ, 'ROS_DOMAIN_ID': str(ros_domain_id)}
    result = subprocess.run(
        [
            sys.executable,
            '-m',
            'psomdp_ros.demo',
            '--tick-period',
            '0.02',
            '--policy-file',
            str(tmp_path / 'p.npz'),
            '--timeout',
            '60',
        ],
        env=environment,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 0, result.stdout + result.stderr
    lines = result.stdout.splitlines()
    assert len(lines) == 1, result.stdout
    ticks, checkins, reached, _, predicted, _ = SUMMARY.match(lines[0]).groups()
    assert reached == 'yes' and int(checkins) == -(-int(ticks) // 6)
    grid = load_map(default_map_path())
    assert float(predicted) == round(
        load_or_solve(grid.model, None).policy.values[grid.start_state], 3
    )
