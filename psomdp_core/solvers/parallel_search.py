"""
One improvement step's prefix search split into blocks of start states, run on several cores.

A state's search does not depend on which other states are searched with it
(:mod:`psomdp_core.solvers.prefix_search`), so the states are cut into blocks, each block is
searched on its own, and the results are merged: bit for bit what one search over every state
finds, whatever the number of workers or the engine.

* One worker: the blocks are searched one after the other in this process (a search's
  levels hold rows of the states it searches, so blocks also bound the memory).
* Several workers on this machine: forked processes share the step's tables by copy-on-write
  (nothing is copied or pickled but each block's result), with numpy's BLAS held to one thread
  inside each. A process with other threads running (the ROS nodes' background solves) is not
  forked — fork is unsafe there — and searches in-process.
* A Dask cluster (``pip install psomdp_ros[cluster]``): the tables are scattered to its
  workers once per step and the blocks are its tasks (:func:`cluster_search`).

Each process holds the level blocks of the states it searches, so memory grows with the
number of workers by at most one level block each.
"""

from __future__ import annotations

import os
import threading
from typing import List, Optional, Sequence

import numpy as np

from psomdp_core.solution import KeptSequences, LevelStatistics
from psomdp_core.solvers.prefix_search import PrefixSearch, PrefixSearchResult, SearchTables

BLOCKS_PER_WORKER = 4
"""The number of blocks of states per worker: more than one evens out blocks of unequal cost."""
MIN_BLOCK_STATES = 512
"""The fewest start states a block gets: with fewer, a process costs more than it saves."""

_SHARED: Optional[tuple] = None
"""The tables and slack of the step being searched, for forked workers to inherit."""


def available_cores() -> int:
    """Return the cores this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def state_blocks(states: np.ndarray, workers: int) -> List[np.ndarray]:
    """Cut ``states`` into at most ``BLOCKS_PER_WORKER·workers`` blocks of nearly equal size."""
    count = max(1, min(BLOCKS_PER_WORKER * workers, states.shape[0] // MIN_BLOCK_STATES))
    return [block for block in np.array_split(states, count) if block.shape[0]]


def search_states(
    tables: SearchTables,
    slack: float,
    states: np.ndarray,
    workers: int,
    cluster: Optional[str] = None,
) -> PrefixSearchResult:
    """
    Search from each of ``states`` (sorted) with ``workers`` processes or on ``cluster``.

    ``cluster`` is the address of a Dask scheduler (``tcp://host:8786``); with None the
    states are searched on this machine.
    """
    if cluster is not None:
        return cluster_search(tables, slack, states, cluster)
    blocks = state_blocks(states, workers) or [states]
    if workers == 1 or len(blocks) <= 1 or threading.active_count() > 1:
        # One block after the other: a search's levels grow with the states it holds.
        return merged_results([PrefixSearch(tables, slack).run(block) for block in blocks])
    # Each worker holds numpy's BLAS to one thread (threadpool_limits(1)): they share the cores.
    import multiprocessing  # only where used: `psomdp --help` need not import it

    from threadpoolctl import threadpool_limits

    global _SHARED
    _SHARED = (tables, slack)
    try:
        context = multiprocessing.get_context('fork')
        processes = min(workers, len(blocks))
        with context.Pool(processes, threadpool_limits, (1,)) as pool:
            return merged_results(pool.map(_search_block, blocks, chunksize=1))
    finally:
        _SHARED = None


def _search_block(states: np.ndarray) -> PrefixSearchResult:
    """Search one block of states with the tables the worker inherited."""
    tables, slack = _SHARED
    return PrefixSearch(tables, slack).run(states)


def search_block(tables: SearchTables, slack: float, states: np.ndarray) -> PrefixSearchResult:
    """Search one block of states (a cluster task)."""
    return PrefixSearch(tables, slack).run(states)


def cluster_search(
    tables: SearchTables, slack: float, states: np.ndarray, address: str
) -> PrefixSearchResult:
    """
    Search the blocks of ``states`` as tasks of the Dask cluster whose scheduler is ``address``.

    The tables go to every worker once, and there is at least one block per worker thread.
    """
    from distributed import Client

    with Client(address) as client:
        threads = sum(client.nthreads().values())
        shared = client.scatter(tables, broadcast=True)
        futures = [
            client.submit(search_block, shared, slack, block, pure=False)
            for block in state_blocks(states, threads)
        ]
        return merged_results(client.gather(futures))


def merged_results(parts: Sequence[PrefixSearchResult]) -> PrefixSearchResult:
    """
    Return the result of searching the states of ``parts`` (in order, disjoint) at once.

    Per-state arrays are concatenated and the statistics of equal prefix lengths added (their
    seconds are the longest part's).
    """
    if len(parts) == 1:
        return parts[0]

    def joined(name: str) -> np.ndarray:
        return np.concatenate([getattr(part, name) for part in parts])

    kept = KeptSequences(
        np.concatenate([part.kept.states for part in parts]),
        np.concatenate([part.kept.codes for part in parts]),
        np.concatenate([part.kept.q_values for part in parts]),
        parts[0].kept.length,
    )
    return PrefixSearchResult(
        states=joined('states'),
        best_values=joined('best_values'),
        best_plans=joined('best_plans'),
        plan_q_values=joined('plan_q_values'),
        best_rivals=joined('best_rivals'),
        plan_rivals=joined('plan_rivals'),
        kept=kept,
        levels=merged_levels([part.levels for part in parts]),
    )


def merged_levels(
    parts: Sequence[Sequence[LevelStatistics]],
) -> tuple:
    """Return the levels of searches over disjoint states, added per prefix length."""
    lengths = sorted({level.prefix_length for levels in parts for level in levels})
    merged = []
    for length in lengths:
        same = [level for levels in parts for level in levels if level.prefix_length == length]
        merged.append(
            LevelStatistics(
                prefix_length=length,
                candidates=sum(level.candidates for level in same),
                survivors=sum(level.survivors for level in same),
                survivors_per_state=sum(level.survivors_per_state for level in same),
                seconds=max(level.seconds for level in same),
                gap=max(level.gap for level in same),
            )
        )
    return tuple(merged)
