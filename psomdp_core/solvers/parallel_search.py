"""
One improvement step's prefix search split into blocks of start states, run on several cores.

A state's search does not depend on which other states are searched with it
(:mod:`psomdp_core.solvers.prefix_search`), so the states are cut into blocks, each block is
searched on its own, and the results are merged: bit for bit what one search over every state
finds, whatever the number of workers or the engine.

* On this machine the blocks are searched by forked worker processes that share the step's
  tables copy-on-write (:func:`~psomdp_core.solvers.forked_workers.forked_map`); one worker
  searches them one after the other in this process (a search's levels hold rows of the
  states it searches, so blocks also bound the memory). Each process holds the level blocks
  of the states it searches, so memory grows with the number of workers by at most one level
  block each.
* A Dask cluster (``pip install '/path/to/psomdp[cluster]'``): the blocks are its tasks
  (:func:`cluster_search`). Nothing is shared there: the step's whole
  :class:`~psomdp_core.solvers.prefix_search.SearchTables` (the model, the completion tables
  of about 8·|S|·(1 + |A| + … + |A|^lookahead) bytes, the check-in bounds) are sent to every
  worker process for every phase of every round, so each worker process holds one copy of
  them beside its level blocks, and a round moves that many bytes per worker process over the
  network.

A search's levels are reported as they are done when its blocks are searched in this process
(one worker, one block, or a process that does not fork), each as the level of its block;
blocks searched by forked workers or a cluster finish on their own, and their levels are
reported added up once every block is back (:data:`LevelCallback`).
"""

from __future__ import annotations

from concurrent.futures import CancelledError
import os
from typing import Callable, List, Optional, Sequence

import numpy as np

from psomdp_core.solution import KeptSequences, LevelStatistics
from psomdp_core.solvers.forked_workers import consecutive_blocks, forked_map, will_fork
from psomdp_core.solvers.prefix_search import PrefixSearch, PrefixSearchResult, SearchTables

BLOCKS_PER_WORKER = 8
"""The number of blocks of states per worker, two half blocks counting as one: more than one
evens out blocks of unequal cost (200×200 at κ = 8 on two workers: 8 blocks each search 7%
faster than 4)."""
HALF_BLOCKS_PER_WORKER = 4
"""The blocks per worker at the end of the order that are half as big as the others: the
workers then finish nearly together. On a 200×200 map at κ = 8, two workers' busy times in a
round differed by 0.1 s or less, instead of 0.2–0.6 s with whole blocks only."""
MIN_BLOCK_STATES = 512
"""The fewest start states a block gets (half blocks too): with fewer, a process costs more
than it saves."""

LevelCallback = Callable[[LevelStatistics, Optional[int], int], None]
"""``on_level(level, block, blocks)``: a searched prefix level (not the last, L, which is
scored at once) of block ``block`` (0 … ``blocks`` − 1) as this process searched it, or, with
``block`` None, the level of every block added up after workers searched them."""


def state_blocks(states: np.ndarray, workers: int) -> List[np.ndarray]:
    """
    Cut ``states`` into blocks of consecutive states; with several workers, the last ones halves.

    One worker: at most ``BLOCKS_PER_WORKER`` blocks of nearly equal size, none under
    ``MIN_BLOCK_STATES``. Several: at most ``2·BLOCKS_PER_WORKER·workers`` runs of nearly
    equal size, none under ``MIN_BLOCK_STATES``, of which the last
    ``HALF_BLOCKS_PER_WORKER·workers`` are blocks of their own and the ones before them are
    joined in pairs (the first alone if they are odd in number). The runs are
    :func:`~psomdp_core.solvers.forked_workers.consecutive_blocks`. No states are one empty
    block (a search of none).
    """
    count = states.shape[0]
    most = count // MIN_BLOCK_STATES
    if workers == 1:
        runs = consecutive_blocks(count, max(1, min(BLOCKS_PER_WORKER, most)))
        alone = len(runs)
    else:
        runs = consecutive_blocks(count, max(1, min(2 * BLOCKS_PER_WORKER * workers, most)))
        alone = min(len(runs), HALF_BLOCKS_PER_WORKER * workers)
    if len(runs) <= 1:
        return [states]
    joined = len(runs) - alone
    pairs = [slice(runs[run].start, runs[run + 1].stop) for run in range(joined % 2, joined, 2)]
    return [states[block] for block in runs[: joined % 2] + pairs + runs[joined:]]


def search_states(
    tables: SearchTables,
    slack: float,
    states: np.ndarray,
    workers: int,
    cluster: Optional[str] = None,
    on_level: Optional[LevelCallback] = None,
) -> PrefixSearchResult:
    """
    Search from each of ``states`` (sorted) with ``workers`` processes or on ``cluster``.

    ``cluster`` is the address of a Dask scheduler (``tcp://host:8786``); with None the
    states are searched on this machine. ``on_level`` gets the searched levels: live, block
    by block, from the blocks searched in this process, else once the search is done. Where
    the blocks go to other processes, every table they can read is built here first
    (:meth:`SearchTables.shared_with_forked_workers`, :meth:`SearchTables.built` for a
    cluster), once for all of them; searched in this process, the tables
    are built as the search reads them (a small model's search never reads the shorter
    check-in bounds).
    """
    if states.shape[0] == 0:
        return PrefixSearch(tables, slack).run(states)
    if cluster is not None:
        return cluster_search(tables.built(), slack, states, cluster, on_level)
    blocks = state_blocks(states, workers)
    if will_fork(workers, len(blocks)):
        tables.shared_with_forked_workers()
    search = _BlockSearch(tables, slack, blocks, on_level)
    found = merged_results(forked_map(search, range(len(search.blocks)), workers))
    return found if search.reported else _reported_after(found, on_level, len(search.blocks))


class _BlockSearch:
    """
    The search of block i of ``blocks``, reporting its levels live in the process that made it.

    ``reported`` tells whether it did: forked workers' reports stay in the workers.
    """

    def __init__(
        self,
        tables: SearchTables,
        slack: float,
        blocks: List[np.ndarray],
        on_level: Optional[LevelCallback],
    ) -> None:
        self.search = PrefixSearch(tables, slack)
        self.blocks = blocks
        self.on_level = on_level
        self.owner = os.getpid()
        self.reported = False

    def __call__(self, block: int) -> PrefixSearchResult:
        """Search block ``block``."""
        live = self.on_level is not None and os.getpid() == self.owner
        return self.search.run(self.blocks[block], self._reporter(block) if live else None)

    def _reporter(self, block: int) -> Callable[[LevelStatistics], None]:
        def report(level: LevelStatistics) -> None:
            self.reported = True
            self.on_level(level, block, len(self.blocks))

        return report


def _reported_after(
    found: PrefixSearchResult, on_level: Optional[LevelCallback], blocks: int
) -> PrefixSearchResult:
    """Report the searched levels of ``found`` (all but the last) to ``on_level``; return it."""
    for level in found.levels[:-1] if on_level is not None else ():
        on_level(level, None, blocks)
    return found


class MissingClusterExtraError(ImportError):
    """Raised when a cluster is asked for without Dask, the ``cluster`` extra, installed."""


def validated_scheduler_address(address: object, name: str = 'cluster') -> str:
    """
    Return ``address`` if it is the address of a Dask scheduler, ``[SCHEME://]HOST:PORT``.

    Raise ValueError naming ``name`` and the value otherwise, and MissingClusterExtraError
    (an ImportError) if Dask (the cluster extra) is not installed.
    """
    message = f'{name} must be a Dask scheduler address such as tcp://HOST:8786, got {address!r}'
    if not isinstance(address, str):
        raise ValueError(message)
    try:
        from distributed.comm.addressing import get_address_host_port
    except ImportError:
        raise MissingClusterExtraError(
            f'{name} {address!r} needs Dask: install psomdp with its cluster extra, '
            "pip install '/path/to/psomdp[cluster]'"
        ) from None
    try:
        host, port = get_address_host_port(address, strict=False)
    except ValueError as error:
        raise ValueError(f'{message}: {error}') from None
    if not host or not 0 < port < 65536:  # else a 30 s connect timeout said so
        raise ValueError(f'{message}: the host must be named and the port lie in 1..65535')
    return address


def search_block(tables: SearchTables, slack: float, states: np.ndarray) -> PrefixSearchResult:
    """Search one block of states (a cluster task)."""
    return PrefixSearch(tables, slack).run(states)


def cluster_search(
    tables: SearchTables,
    slack: float,
    states: np.ndarray,
    address: str,
    on_level: Optional[LevelCallback] = None,
) -> PrefixSearchResult:
    """
    Search the blocks of ``states`` as tasks of the Dask cluster whose scheduler is ``address``.

    The tables are scattered to one worker process, from which each worker that runs a block
    copies them once, and there is at least one block per worker thread. ``on_level`` gets
    the levels of every block added up once they are all back. The client lives for this
    search only: the solving process forks its own workers for the next tables
    (:mod:`~psomdp_core.solvers.forked_workers`), which it does not do while a client's
    thread runs; connecting costs milliseconds beside sending the tables.

    A cluster that fails on the way (the scheduler gone, the worker holding the tables lost)
    raises ClusterError naming it. The tables are not broadcast: a worker killed while they
    were copied to every worker left the scheduler's copying, and the solve, waiting for good.
    """
    from distributed import Client, KilledWorker

    try:
        with Client(address) as client:
            threads = sum(client.nthreads().values())
            shared = client.scatter(tables)
            blocks = state_blocks(states, threads)
            futures = [
                client.submit(search_block, shared, slack, block, pure=False) for block in blocks
            ]
            found = merged_results(client.gather(futures))
    except (OSError, CancelledError, KilledWorker) as error:  # OSError: Dask's CommClosedError
        raise ClusterError(
            f'the Dask cluster at {address} failed: '
            f'{type(error).__name__}: {error}'
        ) from error
    return _reported_after(found, on_level, len(blocks))


class ClusterError(RuntimeError):
    """Raised when the Dask cluster of a search fails under it (its scheduler or a worker)."""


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
