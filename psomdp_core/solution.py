"""What every solver and bound returns."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Tuple

import numpy as np


@dataclass(frozen=True)
class KeptSequences:
    """
    Q-values of the (state, sequence) pairs a solver kept, one row each.

    ``codes`` are sequence codes (``psomdp_core.solvers.sequences``) of ``length`` actions.
    """

    states: np.ndarray
    codes: np.ndarray
    q_values: np.ndarray
    length: int


@dataclass(frozen=True)
class LevelStatistics:
    """
    Branch and bound at one prefix length τ (Algorithm 1, one pass of lines 4–17).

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


@dataclass(frozen=True)
class Solution:
    """
    Values, plans and certificates of one solve.

    ``values[s]`` is the computed value of state s and ``plans[s]`` the best sequence (or
    prefix) found there. ``error_bound`` certifies the numerical error: the exact value of
    the equations this solver solves lies within ``values ± error_bound`` in every state.
    """

    values: np.ndarray
    plans: np.ndarray
    kept: KeptSequences
    iterations: int
    error_bound: float
    solver: str
    levels: Tuple[LevelStatistics, ...] = field(default=())

    @property
    def certified_upper(self) -> np.ndarray:
        """Values + error_bound: an upper bound on the exact solution of these equations."""
        return self.values + self.error_bound

    @property
    def certified_lower(self) -> np.ndarray:
        """Values − error_bound: a lower bound on the exact solution of these equations."""
        return self.values - self.error_bound
