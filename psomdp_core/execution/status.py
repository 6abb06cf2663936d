"""
What a node says about itself: a level and a one-line summary (what /diagnostics shows).

A node is at ERROR while a problem it has reported lasts (a peer on another model), else at
WARN while the first of its warnings holds (no peer yet, a silent peer), else OK. Each
problem is reported once: :meth:`ProblemLog.add` says whether it is new (log it now), and
:meth:`ProblemLog.clear` whether the error is over (say so now).
"""

from __future__ import annotations

from dataclasses import dataclass
import enum
from typing import Hashable, Iterator, Sequence, Set, Tuple


class Level(enum.IntEnum):
    """How bad a node's status is, in the order of diagnostic_msgs/DiagnosticStatus."""

    OK = 0
    WARN = 1
    ERROR = 2


@dataclass(frozen=True)
class Status:
    """A node's level and its one-line summary."""

    level: Level
    summary: str


class ProblemLog:
    """The problems a node has reported and that still last; ``str`` of each is its text."""

    def __init__(self) -> None:
        self._problems: Set[Hashable] = set()

    def add(self, problem: Hashable) -> bool:
        """Record ``problem``; return whether it is new (then report it)."""
        if problem in self._problems:
            return False
        self._problems.add(problem)
        return True

    def clear(self) -> bool:
        """Forget every problem; return whether there was one (then the error is over)."""
        had = bool(self._problems)
        self._problems.clear()
        return had

    def __bool__(self) -> bool:
        return bool(self._problems)

    def __len__(self) -> int:
        return len(self._problems)

    def __iter__(self) -> Iterator[Hashable]:
        return iter(self._problems)

    def summary(self) -> str:
        """Return the problems' texts in sorted order, joined by '; '."""
        return '; '.join(sorted(str(problem) for problem in self._problems))


def ranked_status(problems: ProblemLog, warnings: Sequence[Tuple[bool, str]], ok: str) -> Status:
    """
    Return ERROR with the problems while any lasts, else the first warning that holds, else OK.

    ``warnings`` are (holds, summary) pairs in order of precedence.
    """
    if problems:
        return Status(Level.ERROR, problems.summary())
    for holds, summary in warnings:
        if holds:
            return Status(Level.WARN, summary)
    return Status(Level.OK, ok)


def lifecycle_status(status: Status, active: bool, state: str, idle: str) -> Status:
    """
    Return a node's ``status``, or WARN '``state``: ``idle``' while the node is not active.

    An ERROR stays an ERROR in every lifecycle state: a problem lasts while the node pauses.
    ``idle`` says what an inactive node does not do (e.g. 'not ticking').
    """
    if active or status.level == Level.ERROR:
        return status
    return Status(Level.WARN, f'{state}: {idle}')
