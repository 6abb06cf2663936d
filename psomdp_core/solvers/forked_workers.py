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

import os
import threading
from typing import Callable, List, Optional, Sequence, TypeVar

Item = TypeVar('Item')
Result = TypeVar('Result')

MIN_FORKED_STATES = 10_000
"""Models with fewer states run their per-state work without forking (:func:`worth_forking`):
a fork costs 10–40 ms, an open-loop pass of a 100×100 grid about 30 ms."""

_WORK: Optional[Callable] = None
"""The work function of the map being run, for forked workers to inherit."""


def available_cores() -> int:
    """Return the cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def worth_forking(num_states: int, workers: int) -> int:
    """Return ``workers`` for a model of ``num_states`` states; 1 below ``MIN_FORKED_STATES``."""
    return workers if num_states >= MIN_FORKED_STATES else 1


def forked_map(
    work: Callable[[Item], Result], items: Sequence[Item], workers: int
) -> List[Result]:
    """
    Return ``[work(item) for item in items]``, computed by up to ``workers`` forked processes.

    The results are those of calling ``work`` in this process, in the order of ``items``.
    """
    import multiprocessing  # only where used: `psomdp --help` need not import it

    in_worker = multiprocessing.current_process().daemon  # a worker forks no workers
    if workers <= 1 or len(items) <= 1 or threading.active_count() > 1 or in_worker:
        return [work(item) for item in items]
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
