"""Fast DDS's clean-up of stale shared memory, run by the demo and the test session."""

from __future__ import annotations

import os
from pathlib import Path
import shutil
import subprocess
import sys


def remove_stale_shared_memory() -> None:
    """
    Run Fast DDS's own clean-up of stale shared-memory segments (``fastdds shm clean``).

    It removes the segments left by processes that died without closing them; segments still in use
    are kept.

    Stale segments from killed processes can stall a later participant on the same
    domain; the demo and the test session run this before they start nodes. Without the
    ``fastdds`` tool (a ROS installation puts it on PATH, the venv next to python) it does
    nothing.
    """
    search_path = os.pathsep.join([str(Path(sys.executable).parent), os.environ.get('PATH', '')])
    tool = shutil.which('fastdds', path=search_path)
    if tool is not None:
        subprocess.run(
            [tool, 'shm', 'clean'],
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            check=False,
        )
