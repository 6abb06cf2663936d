"""Run one of ROS 2's ament linters over the package, in a process of its own."""

import subprocess
import sys

from common import REPO_ROOT

CHECKED = ('./setup.py', './psomdp_core/', './psomdp_ros/', './test/', './bench/')
"""Paths every linter run must report as checked: everything Python in the package."""


def run_linter(module: str, argv: list) -> subprocess.CompletedProcess:
    """
    Return the finished run of ``module``'s ``main(argv=...)`` from the package root.

    A process of its own: the linters fork a worker pool, and a fork of a test process whose
    rclpy and DDS threads are running (the ROS tests) crashes.
    """
    check = f'import sys; from {module} import main; sys.exit(main(argv={argv!r}))'
    return subprocess.run(
        [sys.executable, '-c', check], cwd=REPO_ROOT, capture_output=True, text=True, timeout=300
    )
