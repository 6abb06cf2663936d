"""
The memory of a process and its worker processes together, sampled from outside.

A forked worker shares the parent's tables copy-on-write, so the resident sets of parent and
workers (``ru_maxrss``) count those pages once per process. The proportional set size (PSS)
divides each shared page among the processes sharing it: summed over a process tree it is the
memory the tree really holds. It is read from ``/proc/PID/smaps_rollup`` (Linux ≥ 4.14) by the
benchmark's driver while a child runs — not inside the child, where a sampling thread would
keep the solver from forking its workers.
"""

from __future__ import annotations

from pathlib import Path
import subprocess
import time
from typing import List, Optional, Sequence, Tuple

SAMPLE_SECONDS = 0.25
"""How often the tree's PSS is read while a child runs."""


def process_tree(pid: int) -> List[int]:
    """Return ``pid`` and its descendants still alive (from ``/proc/*/task/*/children``)."""
    tree, pending = [], [pid]
    while pending:
        current = pending.pop()
        tree.append(current)
        for children in Path(f'/proc/{current}/task').glob('*/children'):
            try:
                pending.extend(int(child) for child in children.read_text().split())
            except OSError:  # the process ended meanwhile
                continue
    return tree


def tree_pss_mib(pid: int) -> float:
    """Return the summed proportional set size of ``pid``'s process tree, in MiB (0 if gone)."""
    total_kib = 0
    for member in process_tree(pid):
        try:
            lines = Path(f'/proc/{member}/smaps_rollup').read_text().splitlines()
        except OSError:
            continue
        total_kib += sum(int(line.split()[1]) for line in lines if line.startswith('Pss:'))
    return total_kib / 1024.0


def run_sampled(
    command: Sequence[str], timeout: float, **popen_arguments
) -> Tuple[subprocess.CompletedProcess, Optional[float]]:
    """
    Run ``command`` like ``subprocess.run(capture_output=True, text=True, timeout=timeout)``.

    Return its completed process and the peak of :func:`tree_pss_mib` sampled every
    ``SAMPLE_SECONDS`` while it ran (None if it ended before the first sample; a sampled peak
    is a lower bound of the true one). On timeout the child is killed (its own worker
    processes end when they find it gone) and TimeoutExpired raised.
    """
    peak, deadline = None, time.perf_counter() + timeout
    with subprocess.Popen(
        command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **popen_arguments
    ) as process:
        while True:
            try:
                stdout, stderr = process.communicate(timeout=SAMPLE_SECONDS)
                break
            except subprocess.TimeoutExpired:
                peak = max(peak or 0.0, tree_pss_mib(process.pid))
                if time.perf_counter() >= deadline:
                    process.kill()
                    process.communicate()
                    raise
    done = subprocess.CompletedProcess(command, process.returncode, stdout, stderr)
    return done, peak
