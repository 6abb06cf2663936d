"""
Progress reports of long solves: policy-iteration rounds and prefix-search levels.

A solver called with ``solve(solver, model, progress=callback)`` calls ``callback`` with a
:class:`ProgressReport` after every prefix level it searches and at the end of every
policy-iteration round. :func:`per_round` keeps only the round ends (one log line per round,
as the rover node logs them); :class:`DelayedLog` prints every report once a solve has run
for a second (the command line's stderr).
"""

from __future__ import annotations

from dataclasses import dataclass
import sys
import time
from typing import Callable, Optional, TextIO

ROUND_END = 'round'
LEVEL = 'level'
DELAY_SECONDS = 1.0


@dataclass(frozen=True)
class ProgressReport:
    """
    A report of where a solve is, ``seconds`` after it started.

    ``stage`` is ``'level'`` after prefix length ``prefix_length`` of the round's search left
    ``survivors`` rows, or ``'round'`` at the end of policy-iteration round ``round``, when
    ``improving`` states switched their plan (0 means it converged). ``phase`` is the phase of
    a pass schedule a level was searched for, or None for a periodic model.
    """

    solver: str
    stage: str
    round: int  # noqa: A003 (a public field: renaming it would break callers)
    seconds: float
    prefix_length: Optional[int] = None
    survivors: Optional[int] = None
    improving: Optional[int] = None
    phase: Optional[int] = None

    def describe(self) -> str:
        """Return the report as one line for a log."""
        if self.stage == LEVEL:
            phase = '' if self.phase is None else f', phase {self.phase}'
            return (
                f'{self.solver}: round {self.round}{phase}, prefix length '
                f'{self.prefix_length}: {self.survivors} surviving prefixes ({self.seconds:.1f} s)'
            )
        return (
            f'{self.solver}: round {self.round} done, improving states: {self.improving} '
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
    A callback that writes every report to ``stream`` once ``delay`` seconds have passed.

    The delay counts from when the callback was made, so quick solves print nothing.
    """

    def __init__(self, stream: TextIO = sys.stderr, delay: float = DELAY_SECONDS) -> None:
        self.stream = stream
        self.started = time.perf_counter()
        self.delay = delay

    def __call__(self, progress: ProgressReport) -> None:
        if time.perf_counter() - self.started >= self.delay:
            print(progress.describe(), file=self.stream, flush=True)
