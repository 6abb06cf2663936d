"""
The least memory a solve needs, known from a problem's sizes before its model is built.

A map can make a model far too large to solve (a 2000 × 2000 image of free pixels is four
million states). Building such a model takes minutes and gigabytes before the solvers' own
memory checks (which need the model) refuse it; :func:`check_problem_size` refuses it at
once. Its bound is each default solver's own estimate
(:func:`~psomdp_core.solvers.search_memory.search_bytes`,
:func:`~psomdp_core.solvers.sequence_mdp.family_bytes`) with belief rows of no size — what a
model of these sizes needs whatever its transitions — and the smaller of the two: a problem
refused here fits neither solver.
"""

from __future__ import annotations

from typing import Sequence

from psomdp_core.solvers.branch_and_bound import BranchAndBoundSolver
from psomdp_core.solvers.memory import check_memory
from psomdp_core.solvers.naive import NaiveSolver
from psomdp_core.solvers.search_memory import search_bytes
from psomdp_core.solvers.sequence_mdp import family_bytes
from psomdp_core.solvers.sequences import check_codable


def least_solve_bytes(num_states: int, num_actions: int, schedule: Sequence[int]) -> float:
    """
    Return the least memory the default branch and bound or naive solver needs.

    ``schedule`` holds the gaps between check-ins ((κ,) for a period κ). It raises the
    solvers' ValueError when the longest gap's sequences do not fit in 64-bit codes.
    """
    check_codable(num_actions, max(schedule))
    lookahead = BranchAndBoundSolver().lookahead
    search = max(
        search_bytes(num_states, num_actions, min(lookahead, gap), gap, row_bytes=0.0)
        for gap in set(schedule)
    )
    naive = family_bytes(
        num_states, num_actions, schedule, NaiveSolver().keep_q_values, [0.0] * len(schedule)
    )
    return min(search, naive)


def check_problem_size(
    num_states: int,
    num_actions: int,
    schedule: Sequence[int],
    what: str,
    extra_bytes: float = 0.0,
) -> None:
    """
    Raise MemoryRefusalError unless a solve of these sizes, plus ``extra_bytes``, fits in memory.

    The error is one line naming ``what``, the estimate and the available memory. It raises
    ValueError instead if the longest gap's sequences do not fit in 64-bit codes.
    """
    check_memory(least_solve_bytes(num_states, num_actions, schedule) + extra_bytes, what)
