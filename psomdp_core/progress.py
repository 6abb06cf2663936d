"""
Progress reports of long solves: policy-iteration rounds and prefix-search levels.

A solver called with ``solve(solver, model, progress=callback)`` calls ``callback`` with a
:class:`ProgressReport` at the end of every policy-iteration round and, for branch and bound,
for the prefix levels it searches: as each level is done when the search runs in this
process, after the search for searches run by forked workers or a cluster (see
:meth:`~psomdp_core.solvers.branch_and_bound.BranchAndBoundSolver.solve`). :func:`per_round`
keeps only the round ends (one log line per round, as the rover node logs them);
:class:`DelayedLog` prints the reports once a solve has run for a second, levels at most one a
second (the command line's stderr).
"""

from __future__ import annotations

from dataclasses import dataclass
import math
import sys
import time
from typing import Callable, Optional, TextIO

ROUND_END = 'round'
LEVEL = 'level'
DELAY_SECONDS = 1.0
LEVEL_INTERVAL_SECONDS = 1.0
"""The shortest time between two lines of :class:`DelayedLog` of which the second is a level."""


@dataclass(frozen=True)
class ProgressReport:
    """
    A report of where a solve is, ``seconds`` after it started.

    ``stage`` is ``'level'`` after prefix length ``prefix_length`` of the round's search left
    ``survivors`` rows, or ``'round'`` at the end of policy-iteration round ``round``, when
    ``improving`` states switched their plan (0 means it converged). ``phase`` is the phase of
    a pass schedule a level was searched for, or None for a periodic model.

    A level's search is cut into ``blocks`` blocks of start states and took ``level_seconds``.
    ``block`` (1 … ``blocks``) names the block of a level reported as soon as this process
    searched it; None means the level of every block added up, reported once forked workers
    or a cluster searched them all (its ``level_seconds`` are the longest block's).

    At a round's end, ``searched`` of the ``searchable`` states (the (phase, state) pairs of a
    pass schedule) were searched by its improvement step, which took ``step_seconds``; a
    solver that looks at every sequence of every state leaves ``searched`` None.
    """

    solver: str
    stage: str
    round: int  # noqa: A003 (a public field: renaming it would break callers)
    seconds: float
    prefix_length: Optional[int] = None
    survivors: Optional[int] = None
    improving: Optional[int] = None
    phase: Optional[int] = None
    block: Optional[int] = None
    blocks: Optional[int] = None
    level_seconds: Optional[float] = None
    searched: Optional[int] = None
    searchable: Optional[int] = None
    step_seconds: Optional[float] = None

    def describe(self) -> str:
        """Return the report as one line for a log."""
        if self.stage == LEVEL:
            return self._describe_level()
        searched = ''
        if self.searched is not None:
            searched = f', searched {self.searched} of {self.searchable} states'
        step = '' if self.step_seconds is None else f', step {self.step_seconds:.1f} s'
        return (
            f'{self.solver}: round {self.round} done, improving states: {self.improving}'
            f'{searched}{step} ({self.seconds:.1f} s)'
        )

    def _describe_level(self) -> str:
        """Return a level report as one line: where it was searched and how long it took."""
        phase = '' if self.phase is None else f', phase {self.phase}'
        block, took = '', ''
        if self.block is not None and self.blocks is not None and self.blocks > 1:
            block = f', block {self.block} of {self.blocks}'
        if self.level_seconds is not None:
            took = f', {self.level_seconds:.1f} s'
            if self.block is None and self.blocks is not None:
                blocks = f'{self.blocks} blocks on workers'
                if self.blocks == 1:
                    blocks = '1 block on a worker'
                took = f' in {blocks}, the longest{took[1:]}'
        return (
            f'{self.solver}: round {self.round}{phase}{block}, prefix length '
            f'{self.prefix_length}: {self.survivors} surviving prefixes{took} '
            f'({self.seconds:.1f} s)'
        )


ProgressCallback = Callable[[ProgressReport], None]


def per_round(log: Callable[[str], None]) -> ProgressCallback:
    """Return a callback that logs one line per policy-iteration round through ``log``."""

    def report(progress: ProgressReport) -> None:
        if progress.stage == ROUND_END:
            log(progress.describe())

    return report


class DelayedLog:
    """
    A callback that writes reports to ``stream`` once ``delay`` seconds have passed.

    The delay counts from when the callback was made, so quick solves print nothing. Every
    round's end is written; a level report only ``interval`` seconds or more after the last
    line written (a search on one worker reports every level of each of its blocks: dozens of
    lines a second on a 100×100 map).
    """

    def __init__(
        self,
        stream: TextIO = sys.stderr,
        delay: float = DELAY_SECONDS,
        interval: float = LEVEL_INTERVAL_SECONDS,
    ) -> None:
        self.stream = stream
        self.started = time.perf_counter()
        self.delay = delay
        self.interval = interval
        self.written = -math.inf

    def __call__(self, progress: ProgressReport) -> None:
        now = time.perf_counter()
        if now - self.started < self.delay:
            return
        if progress.stage == LEVEL and now - self.written < self.interval:
            return
        self.written = now
        print(progress.describe(), file=self.stream, flush=True)
