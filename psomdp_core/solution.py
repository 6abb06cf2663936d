"""What every solver and bound returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Tuple

import numpy as np
from psomdp_core.validation import single_period


LOWER_BOUND_NAME, UPPER_BOUND_NAME = 'lower bound', 'upper bound'
BOUND_NAMES = (LOWER_BOUND_NAME, UPPER_BOUND_NAME)
"""How the ``solver`` of a :class:`Solution` whose values bound U* begins (the bounds')."""


@dataclass(frozen=True, eq=False)
class KeptSequences:
    """
    The Q-values of the (state, sequence) pairs a solver kept, one row each.

    Row k is the pair (``states[k]``, ``codes[k]``) with Q-value ``q_values[k]``; the codes
    are sequence codes (:mod:`psomdp_core.solvers.sequences`) of ``length`` actions.
    """

    states: np.ndarray
    codes: np.ndarray
    q_values: np.ndarray
    length: int


@dataclass(frozen=True, eq=False)
class LevelStatistics:
    """
    What branch and bound did at one prefix length τ (Algorithm 1, one pass of lines 5–17).

    ``candidates`` prefixes of length τ were scored and ``survivors`` kept,
    ``survivors_per_state[s]`` of them in state s, in ``seconds``; ``gap`` is the largest
    difference between a state's best upper and best lower bound after the level.

    The last level of a search is always τ = κ and may follow a shorter one: there every
    completion of the previous level's survivors is scored at once, so ``candidates`` is
    those survivors times ``|A|^(κ − previous τ)`` and ``gap`` is 0 (the bounds are exact).
    """

    prefix_length: int
    candidates: int
    survivors: int
    survivors_per_state: np.ndarray
    seconds: float
    gap: float

    def __reduce__(self) -> tuple:
        """
        Pickle ``survivors_per_state`` as the states with survivors and their counts.

        A search of a block of states has survivors in those states only, and its levels
        go back from a forked worker or a cluster task pickled: whole, the counts of every
        state were 2.2 MB of the 2.4 MB a block of a 200 × 200 map sent back at κ = 8. Where
        at least half the states have survivors, the counts are pickled whole (smaller).
        """
        counts = np.asarray(self.survivors_per_state)
        counted = np.flatnonzero(counts)
        if 2 * counted.shape[0] < counts.size:
            counts = (counts.shape, counts.dtype, counted, counts.ravel()[counted])
        return _unpickled_level, (
            self.prefix_length,
            self.candidates,
            self.survivors,
            counts,
            self.seconds,
            self.gap,
        )


def _unpickled_level(
    prefix_length: int,
    candidates: int,
    survivors: int,
    counts: tuple,
    seconds: float,
    gap: float,
) -> LevelStatistics:
    """
    Return the :class:`LevelStatistics` that ``LevelStatistics.__reduce__`` pickled.

    ``counts`` is ``survivors_per_state`` itself, or (shape, dtype, the flat indices of its
    nonzero counts, those counts).
    """
    if isinstance(counts, tuple):
        shape, dtype, counted, values = counts
        counts = np.zeros(shape, dtype=dtype)
        counts.ravel()[counted] = values
    return LevelStatistics(prefix_length, candidates, survivors, counts, seconds, gap)


class PhasePlans:
    """
    Values and plans per phase of a pass schedule, for the results that hold them.

    ``phase_values`` has shape (m, S) and ``phase_plans`` holds m arrays, one (S, g_i) array
    per phase. The properties read the schedule back from the plans' lengths and give
    phase 0's values and plans, which are all there is for a periodic model.
    """

    phase_values: np.ndarray
    phase_plans: Tuple[np.ndarray, ...]

    @property
    def schedule(self) -> Tuple[int, ...]:
        """Return the gaps the plans are for: the length of each phase's plans."""
        return tuple(plans.shape[1] for plans in self.phase_plans)

    @property
    def kappa(self) -> int:
        """Return the check-in period κ; raise ValueError if the schedule has several gaps."""
        return single_period(self.schedule, type(self).__name__.lower())

    @property
    def values(self) -> np.ndarray:
        """Return phase 0's value of every state, shape (S,): all the values when periodic."""
        return self.phase_values[0]

    @property
    def plans(self) -> np.ndarray:
        """Return phase 0's plan of every state, shape (S, g_0)."""
        return self.phase_plans[0]


@dataclass(frozen=True, eq=False)
class Solution(PhasePlans):
    """
    Values, plans and certificates of one solve, per phase of the pass schedule.

    ``phase_values[i, s]`` is the computed value of a check-in of phase i in state s and
    ``phase_plans[i][s]`` the best sequence (or prefix) found there, of the phase's gap
    g_i; a periodic model has the one phase 0. ``phase_kept[i]`` are the sequences kept
    for phase i; ``levels``, for branch and bound, the prefix levels of the last
    improvement step, phase after phase. ``error_bound`` certifies the numerical error: the
    exact value of the equations this solver solves lies within ``values ± error_bound``
    in every phase and state. It holds arrays, so it compares and hashes by identity (as do
    its kept sequences and levels).
    """

    phase_values: np.ndarray
    phase_plans: Tuple[np.ndarray, ...]
    phase_kept: Tuple[KeptSequences, ...]
    iterations: int
    error_bound: float
    solver: str
    levels: Tuple[LevelStatistics, ...] = field(default=())

    @classmethod
    def periodic(
        cls, values: np.ndarray, plans: np.ndarray, kept: KeptSequences, **fields
    ) -> 'Solution':
        """Return the solution of one phase: ``values`` (S,), ``plans`` (S, L), ``kept``."""
        return cls(np.asarray(values)[None, :], (plans,), (kept,), **fields)

    @property
    def kept(self) -> KeptSequences:
        """Return phase 0's kept sequences."""
        return self.phase_kept[0]

    @property
    def certified_upper(self) -> np.ndarray:
        """Return phase 0's values plus ``error_bound``: an upper bound on the exact values."""
        return self.values + self.error_bound

    @property
    def certified_lower(self) -> np.ndarray:
        """Return phase 0's values minus ``error_bound``: a lower bound on the exact values."""
        return self.values - self.error_bound


def padded_plans(phase_plans: Tuple[np.ndarray, ...]) -> np.ndarray:
    """Return per-phase plans (S, g_i) as one (m, S, max gap) array, padded with −1."""
    num_states = phase_plans[0].shape[0]
    padded = np.full((len(phase_plans), num_states, max(p.shape[1] for p in phase_plans)), -1)
    for phase, plans in enumerate(phase_plans):
        padded[phase, :, : plans.shape[1]] = plans
    return padded
