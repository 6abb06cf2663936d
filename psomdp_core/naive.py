"""The naive solver: the composite-action MDP of Definition 4, solved directly."""

from __future__ import annotations

import os
from dataclasses import dataclass

import numpy as np

from .model import PSOMDP
from .sequence_mdp import policy_iteration, sequence_family, value_iteration
from .sequences import check_codable
from .solution import KeptSequences, Solution
from .validation import validated_count, validated_tolerance

ALGORITHMS = ("policy_iteration", "value_iteration")


@dataclass(frozen=True)
class NaiveSolver:
    """Solve Eqs. mdp:qvalue and mdp:policy over all |A|^κ sequences.

    ``algorithm`` is Howard's policy iteration (exact; the default) or value iteration.
    Backups stream over the first action, so ``T^κ`` is never stored and peak memory is
    about ``3·|S|·|A|^(κ−1)`` floats (0.6·|S|·|A|^κ, measured on the 6×11 map at κ = 8, 9).
    ``keep_q_values`` returns the final Q-value of every
    (state, sequence) pair in ``Solution.kept`` (|S|·|A|^κ rows); otherwise only each
    state's chosen sequence is kept. ``warm_start_sweeps`` value-iteration sweeps from 0
    choose the first policy of policy iteration (cheap where a sweep is, e.g. |A| actions).
    """

    tolerance: float = 1e-9
    algorithm: str = "policy_iteration"
    keep_q_values: bool = False
    warm_start_sweeps: int = 0

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {self.algorithm!r}")
        validated_tolerance(self.tolerance)
        validated_count("warm_start_sweeps", self.warm_start_sweeps, minimum=0)

    def solve(self, model: PSOMDP) -> Solution:
        return solve_sequence_family(self, sequence_family(model, model.kappa), f"naive {self.algorithm}")


def required_memory_bytes(model: PSOMDP, length: int, keep_q_values: bool) -> int:
    """Peak memory of backups over all sequences of ``length`` actions: three (S, A^(L−1))
    float64 blocks, and the (state, code, Q) rows of every sequence when they are kept."""
    blocks = 3 * 8 * model.num_states * model.num_actions ** max(length - 1, 0)
    kept = 3 * 8 * model.num_states * model.num_actions**length if keep_q_values else 0
    return blocks + kept


def physical_memory_bytes() -> int:
    """The machine's physical memory."""
    return os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")


def solve_sequence_family(solver: NaiveSolver, family, name: str) -> Solution:
    """Solve every sequence of ``family`` (from :func:`sequence_family`) with ``solver``'s algorithm."""
    model = family.model
    check_codable(model.num_actions, family.prefix_length)
    needed = required_memory_bytes(model, family.prefix_length, solver.keep_q_values)
    if needed > physical_memory_bytes():
        raise ValueError(
            f"solving all {model.num_actions}^{family.prefix_length} sequences needs about {needed / 2**30:.1f} GiB, "
            f"more than this machine's {physical_memory_bytes() / 2**30:.1f} GiB; use BranchAndBoundSolver"
        )
    start = np.zeros(model.num_states)
    if solver.algorithm == "policy_iteration":
        for _ in range(solver.warm_start_sweeps):
            start, _ = family.improve(start)
        _, initial_choices = family.improve(start)
        solved = policy_iteration(family, initial_choices, solver.tolerance)
    else:
        solved = value_iteration(family, start, solver.tolerance)
    states = np.arange(model.num_states)
    if solver.keep_q_values:
        table = family.all_backups(solved.values)
        kept = KeptSequences(
            states=np.repeat(states, table.shape[1]),
            codes=np.tile(np.arange(table.shape[1], dtype=np.int64), model.num_states),
            q_values=table.ravel(),
            length=family.prefix_length,
        )
    else:
        kept = KeptSequences(states, solved.choices, solved.backups, family.prefix_length)
    return Solution(
        values=solved.values,
        plans=family.sequences(solved.choices),
        kept=kept,
        iterations=solved.iterations,
        error_bound=solved.error_bound,
        solver=name,
    )
