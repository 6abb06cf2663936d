"""The machine a benchmark ran on: cores, CPU, memory, load, library versions, and the source."""

from __future__ import annotations

import os
from pathlib import Path
import platform
import subprocess


def meminfo_mib(field: str) -> float:
    """One /proc/meminfo field in MiB (NaN where the field is missing)."""
    for line in Path('/proc/meminfo').read_text().splitlines():
        if line.startswith(field + ':'):
            return int(line.split()[1]) / 1024.0
    return float('nan')


def cpu_model() -> str:
    for line in Path('/proc/cpuinfo').read_text().splitlines():
        if line.startswith('model name'):
            return line.split(':', 1)[1].strip()
    return platform.processor() or 'unknown'


def machine_info() -> dict:
    import numpy
    import scipy

    return {
        'nproc': os.cpu_count(),
        'usable_cpus': len(os.sched_getaffinity(0)),
        'cpu': cpu_model(),
        'memory_total_mib': meminfo_mib('MemTotal'),
        'memory_available_mib_at_start': meminfo_mib('MemAvailable'),
        'load_average_at_start': list(os.getloadavg()),
        'platform': platform.platform(),
        'python': platform.python_version(),
        'numpy': numpy.__version__,
        'scipy': scipy.__version__,
    }


def source_revision(checkout: Path = Path(__file__).resolve().parent.parent) -> dict:
    """
    Return the commit of ``checkout`` and whether its tracked files differ from it.

    Outside a git checkout (or without git) the commit is 'unknown'.
    """
    def git(*arguments: str) -> str:
        return subprocess.run(
            ['git', '-C', str(checkout), *arguments],
            capture_output=True,
            text=True,
            check=True,
        ).stdout.strip()

    try:
        commit = git('rev-parse', 'HEAD')
        modified = bool(git('status', '--porcelain', '--untracked-files=no'))
    except (OSError, subprocess.CalledProcessError):
        return {'commit': 'unknown', 'modified': False}
    return {'commit': commit, 'modified': modified}


def source_line(source: dict) -> str:
    """Return the commit a run measured, for the page: ``abc1234`` (+ local changes)."""
    changed = ' with local changes' if source['modified'] else ''
    return f'commit {source["commit"][:10]}{changed}'


def machine_line(machine: dict) -> str:
    return (
        f'{machine["nproc"]} cores ({machine["cpu"]}), '
        f'{machine["memory_total_mib"] / 1024:.1f} GiB memory, {machine["platform"]}, '
        f'Python {machine["python"]}, NumPy {machine["numpy"]}, SciPy {machine["scipy"]}'
    )
