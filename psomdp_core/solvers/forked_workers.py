"""
Independent pieces of one solve's work, run on forked worker processes of this machine.

A forked worker starts with the parent's memory, shared copy-on-write: the work function and
every table it reads are inherited, and only the items and the results are pickled. numpy's
BLAS is held to one thread inside each worker, so the workers share the cores. A process
with other threads running (the ROS nodes' background solves) is not forked — fork is unsafe
there — and runs the items itself, one after another, as one worker does and as a worker
does with work of its own.

Branch and bound runs on them the blocks of start states of its prefix searches
(:mod:`psomdp_core.solvers.parallel_search`), the rollouts of its first plans and the
open-loop passes of its check-in bounds (:mod:`psomdp_core.solvers.seeding`,
:mod:`psomdp_core.solvers.tail_bounds`).
"""

from __future__ import annotations

import math
import os
from pathlib import Path
import threading
from typing import Callable, List, Optional, Sequence, TypeVar

Item = TypeVar('Item')
Result = TypeVar('Result')

MIN_FORKED_STATES = 10_000
"""Models with fewer states run their per-state work without forking (:func:`worth_forking`):
a fork costs 10–40 ms, an open-loop pass of a 100×100 grid about 30 ms."""

_WORK: Optional[Callable] = None
"""The work function of the map being run, for forked workers to inherit."""


CPU_QUOTA_FILES = (
    ('/sys/fs/cgroup/cpu.max',),
    ('/sys/fs/cgroup/cpu/cpu.cfs_quota_us', '/sys/fs/cgroup/cpu/cpu.cfs_period_us'),
)
"""Where a container's CPU quota is read: cgroup v2's ``cpu.max`` ("quota period" or "max
period"), then cgroup v1's quota and period files (a quota of -1 is none)."""


def available_cores(quota_files: Sequence[Sequence[str]] = CPU_QUOTA_FILES) -> int:
    """
    Return the cores this process may run on: its CPU affinity, capped by a cgroup CPU quota.

    A container started with ``--cpus=4`` on a 64-core host may use 4 cores' worth of time
    although all 64 are in its affinity; forking 64 workers there would only slow it down.
    """
    try:
        cores = len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        cores = os.cpu_count() or 1
    quota = cpu_quota(quota_files)
    return cores if quota is None else max(1, min(cores, math.ceil(quota)))


def cpu_quota(quota_files: Sequence[Sequence[str]] = CPU_QUOTA_FILES) -> Optional[float]:
    """Return the cgroup CPU quota in cores from the first of ``quota_files`` present, or None."""
    for paths in quota_files:
        try:
            fields = ' '.join(Path(path).read_text() for path in paths).split()
        except OSError:
            continue
        if len(fields) != 2 or fields[0] in ('max', '-1'):
            return None
        try:
            quota, period = float(fields[0]), float(fields[1])
        except ValueError:
            return None
        return quota / period if quota > 0 and period > 0 else None
    return None


def worth_forking(num_states: int, workers: int) -> int:
    """Return ``workers`` for a model of ``num_states`` states; 1 below ``MIN_FORKED_STATES``."""
    return workers if num_states >= MIN_FORKED_STATES else 1


def can_fork() -> bool:
    """
    Return whether this process may fork workers: not inside a worker, and no other thread.

    Forking a process whose other threads may hold a lock (a ROS node's executor, a Jupyter
    kernel's heartbeat) can deadlock the child, so such a process runs its items itself.
    """
    import multiprocessing  # only where used: `psomdp --help` need not import it

    return threading.active_count() == 1 and not multiprocessing.current_process().daemon


def forked_map(
    work: Callable[[Item], Result], items: Sequence[Item], workers: int
) -> List[Result]:
    """
    Return ``[work(item) for item in items]``, computed by up to ``workers`` forked processes.

    The results are those of calling ``work`` in this process, in the order of ``items``.
    """
    if workers <= 1 or len(items) <= 1 or not can_fork():
        return [work(item) for item in items]
    import multiprocessing
    from threadpoolctl import threadpool_limits

    global _WORK
    _WORK = work
    try:
        context = multiprocessing.get_context('fork')
        with context.Pool(min(workers, len(items)), _start_worker, (threadpool_limits,)) as pool:
            return pool.map(_run_item, items, chunksize=1)
    finally:
        _WORK = None


def _start_worker(threadpool_limits: Callable) -> None:
    """
    Start a worker: numpy's BLAS on one thread, and the signals of a worker.

    The parent's handlers (a node turns SIGINT and SIGTERM into KeyboardInterrupt) are not
    inherited: a worker ignores SIGINT, which the parent handles, and ends quietly on the
    SIGTERM the parent's pool sends it when it is done or interrupted.
    """
    import signal

    threadpool_limits(1)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    signal.signal(signal.SIGTERM, signal.SIG_DFL)


def _run_item(item):
    """Run the inherited work function on one item (in a worker)."""
    return _WORK(item)
