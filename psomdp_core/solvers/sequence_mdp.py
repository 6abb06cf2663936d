"""
MDPs whose actions are action sequences, and exact solvers for them.

Every full solve in psomdp is Eq. (4) over some family of sequences: the composite-action
process (Section II, Definition 4), the extra-check-in relaxation (Section III, Eq. (19),
the same process with period ℓ) and the restricted-suffix process (Section IV, Eq. (20)).
:class:`SequenceFamily` holds *all* sequences ``p u`` with a free prefix ``p ∈ A^L`` and a
fixed suffix ``u``; backups are streamed (:func:`best_sequence_backups`), so memory is a
small multiple of ``|S|·|A|^(L-1)`` floats and ``T^κ`` is never built. :class:`AtomicActions`
is the one-step special case in a form that needs a handful of array operations per
iteration.

Both are solved by the same :func:`policy_iteration` (Howard's), which terminates with the
exact solution and a certified error bound, or by :func:`value_iteration`;
:func:`solve_sequence_family` runs either for a solver's settings.
"""

from __future__ import annotations

from dataclasses import dataclass
import time
from typing import Optional, Tuple, TYPE_CHECKING

import numpy as np

from psomdp_core.model import PSOMDP
from psomdp_core.progress import ProgressCallback, ProgressReport, ROUND_END
from psomdp_core.solution import KeptSequences, Solution
from psomdp_core.solvers.composition import (
    backup_all_sequences,
    best_sequence_backups,
    compose_rows,
)
from psomdp_core.solvers.memory import check_memory
from psomdp_core.solvers.operators import belief_operators
from psomdp_core.solvers.sequences import check_codable, decode_sequences

if TYPE_CHECKING:
    from psomdp_core.solvers.naive import NaiveSolver

ROUNDING = 64 * np.finfo(np.float64).eps


def value_scale(model: PSOMDP) -> float:
    """
    Max |R| / (1 − γ) + 1.

    The largest magnitude any value can have, plus one so that scales derived from it are never
    0.
    """
    return float(np.abs(model.rewards).max()) / (1.0 - model.discount) + 1.0


@dataclass(frozen=True)
class SolvedSequenceMDP:
    """Values, the chosen candidate per state, the best backup per state and certificates."""

    values: np.ndarray
    choices: np.ndarray
    backups: np.ndarray
    iterations: int
    error_bound: float


class SequenceFamily:
    """
    All sequences ``p u``: a free prefix ``p ∈ A^prefix_length`` then a fixed ``suffix``.

    A candidate is identified by its prefix code. With an empty suffix this is the
    composite-action MDP of the model's own κ = ``prefix_length`` (Definition 4).
    ``suffix_beliefs`` holds ``T^{|u|}(·, u, s)`` per state s in the layout of
    :func:`~psomdp_core.solvers.operators.belief_operators`.
    """

    def __init__(self, model: PSOMDP, prefix_length: int, suffix: Tuple[int, ...] = ()) -> None:
        self.model = model
        self.prefix_length = prefix_length
        self.suffix = tuple(int(action) for action in suffix)
        self.step_discount = model.discount ** (prefix_length + len(self.suffix))
        states = np.arange(model.num_states)
        self.suffix_beliefs, self.suffix_rewards = compose_rows(
            model, states, np.tile(np.asarray(self.suffix, dtype=np.int64), (model.num_states, 1))
        )

    def sequences(self, prefix_codes: np.ndarray) -> np.ndarray:
        """Return the (n, prefix_length + len(suffix)) full sequences of the given prefix codes."""
        prefixes = decode_sequences(prefix_codes, self.prefix_length, self.model.num_actions)
        suffixes = np.tile(np.asarray(self.suffix, dtype=np.int64), (prefixes.shape[0], 1))
        return np.concatenate([prefixes, suffixes], axis=1)

    def suffix_values(self, values: np.ndarray) -> np.ndarray:
        """``R^{|u|,γ}(s, u) + γ^{|u|} Σ T^{|u|}(s', u, s) V(s')`` for every state s."""
        expected = belief_operators(self.model).expected(self.suffix_beliefs, values)
        return self.suffix_rewards + self.model.discount ** len(self.suffix) * expected

    def evaluate(self, choices: np.ndarray) -> np.ndarray:
        """Exact value of the policy playing prefix ``choices[s]`` (then the suffix) in state s."""
        return evaluate_plans(self.model, self.sequences(choices))

    def improve(self, values: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Per state, the best backup of ``values`` over the family and its prefix code."""
        return best_sequence_backups(self.model, self.prefix_length, self.suffix_values(values))

    def all_backups(self, values: np.ndarray) -> np.ndarray:
        """(S, A^prefix_length) backups of ``values`` for every candidate."""
        return backup_all_sequences(self.model, self.prefix_length, self.suffix_values(values))


class AtomicActions:
    """
    The one-step MDP ⟨S, A, T, R⟩ with γ.

    Sequences of length 1, so that evaluation and improvement are a few array operations.
    """

    def __init__(self, model: PSOMDP) -> None:
        self.model = model
        self.step_discount = model.discount

    def sequences(self, choices: np.ndarray) -> np.ndarray:
        """Return the chosen actions as sequences of length 1."""
        return np.asarray(choices, dtype=np.int64)[:, None]

    def evaluate(self, choices: np.ndarray) -> np.ndarray:
        """Exact value of the stationary policy ``choices``."""
        operators = belief_operators(self.model)
        rewards = self.model.rewards[np.arange(self.model.num_states), choices]
        transitions = operators.policy_transitions(choices)
        return operators.policy_values(transitions, rewards, self.step_discount)

    prefix_length = 1

    def all_backups(self, values: np.ndarray) -> np.ndarray:
        """(S, A): ``R(s, a) + γ Σ T(s2 | s, a) V(s2)``."""
        successors = belief_operators(self.model).successor_values(values)
        return self.model.rewards + self.step_discount * successors

    def improve(self, values: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Per state, the best one-step backup and its action."""
        backups = self.all_backups(values)
        best = np.argmax(backups, axis=1)
        return backups[np.arange(self.model.num_states), best], best


def sequence_family(model: PSOMDP, prefix_length: int, suffix: Tuple[int, ...] = ()):
    """All sequences of ``prefix_length`` free actions then ``suffix``, in the fastest form."""
    if prefix_length == 1 and not suffix:
        return AtomicActions(model)
    return SequenceFamily(model, prefix_length, suffix)


def group_starts(groups: np.ndarray, num_groups: int) -> np.ndarray:
    """Index of the first row of each group, for rows sorted by group."""
    return np.searchsorted(groups, np.arange(num_groups))


def group_best(
    values: np.ndarray, first_rows: np.ndarray, groups: np.ndarray
) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return each group's maximum and the first row attaining it.

    The rows are sorted into contiguous, non-empty groups starting at ``first_rows``
    (:func:`group_starts`).
    """
    maxima = np.maximum.reduceat(values, first_rows)
    attaining = np.flatnonzero(values >= maxima[groups])
    return maxima, attaining[np.searchsorted(attaining, first_rows)]


def evaluate_plans(model: PSOMDP, plans: np.ndarray) -> np.ndarray:
    """
    Return the exact values of playing ``plans[s]`` (S, L) after every check-in in s.

    Check-ins come every L steps; the values are the linear solve of ``V = R^{L,γ} + γ^L T^L V``
    (Eq. (4) for fixed plans).
    """
    beliefs, rewards = compose_rows(model, np.arange(model.num_states), plans)
    step_discount = model.discount ** plans.shape[1]
    return belief_operators(model).policy_values(beliefs, rewards, step_discount)


def policy_iteration(
    candidates,
    initial_choices: np.ndarray,
    tolerance: float,
    max_iterations: int = 1000,
    progress: Optional[ProgressCallback] = None,
    name: str = 'policy iteration',
) -> SolvedSequenceMDP:
    """
    Howard's policy iteration on ``candidates`` (a SequenceFamily or AtomicActions).

    A state switches only when its best backup beats its current value by more than
    ``tolerance · (1 − γ^L)``, and never by less than the round-off of the values (64 ulps),
    which rules out cycling on ties and round-off whatever the tolerance. On exit
    ``‖V − V*‖∞ ≤ ‖BV − V‖∞ / (1 − γ^L)`` (B the Bellman operator of Eq. (4)),
    and that right-hand side is the reported error bound. ``progress`` gets a report named ``name``
    at the end of every round.
    """
    started = time.perf_counter()
    contraction = candidates.step_discount
    choices = np.asarray(initial_choices, dtype=np.int64).copy()
    for iteration in range(1, max_iterations + 1):
        values = candidates.evaluate(choices)
        backups, best = candidates.improve(values)
        rounding = ROUNDING * float(np.max(np.abs(values)) + 1.0)
        improving = backups > values + max(tolerance * (1.0 - contraction), rounding)
        if progress is not None:
            seconds = time.perf_counter() - started
            improved = int(improving.sum())
            progress(ProgressReport(name, ROUND_END, iteration, seconds, improving=improved))
        if not improving.any():
            break
        choices[improving] = best[improving]
    else:
        raise RuntimeError(f'policy iteration did not converge in {max_iterations} iterations')
    residual = float(np.max(np.abs(backups - values)))
    return SolvedSequenceMDP(
        values, choices, backups, iteration, (residual + rounding) / (1.0 - contraction)
    )


def value_iteration(
    candidates,
    initial_values: np.ndarray,
    tolerance: float,
    max_iterations: int = 100000,
) -> SolvedSequenceMDP:
    """
    Solve by value iteration ``V ← BV`` until the certified error is within ``tolerance``.

    The certified error is ``γ^L/(1−γ^L)·‖ΔV‖∞``; the iteration also stops when ``‖ΔV‖∞`` is down
    to the round-off of the values (64 ulps), whichever comes first.
    """
    contraction = candidates.step_discount
    values = np.asarray(initial_values, dtype=np.float64).copy()
    for iteration in range(1, max_iterations + 1):
        backups, best = candidates.improve(values)
        change = float(np.max(np.abs(backups - values)))
        values = backups
        error = contraction / (1.0 - contraction) * change if contraction > 0 else 0.0
        rounding = ROUNDING * float(np.max(np.abs(values)) + 1.0)
        if error <= tolerance or change <= rounding:
            break
    else:
        raise RuntimeError(f'value iteration did not converge in {max_iterations} iterations')
    return SolvedSequenceMDP(
        values, best, values, iteration, error + rounding / (1.0 - contraction)
    )


def required_memory_bytes(model: PSOMDP, length: int, keep_q_values: bool) -> float:
    """
    Peak memory of solving every sequence of ``length`` actions.

    Three (S, A^(L−1)) float64 blocks of backups, the (state, code, Q) rows of every sequence
    when they are kept, and three copies of the compositions ``T^L`` of the plans being
    evaluated.
    """
    row_bytes = belief_operators(model).row_bytes(length)
    return family_bytes(model.num_states, model.num_actions, length, keep_q_values, row_bytes)


def family_bytes(
    num_states: int, num_actions: int, length: int, keep_q_values: bool, row_bytes: float
) -> float:
    """
    :func:`required_memory_bytes` of a model of these sizes whose belief rows take ``row_bytes``.

    With ``row_bytes`` 0, the least any model of these sizes needs.
    """
    blocks = 3 * 8 * num_states * num_actions ** max(length - 1, 0)
    kept = 3 * 8 * num_states * num_actions**length if keep_q_values else 0
    return blocks + kept + 3 * num_states * row_bytes


def solve_sequence_family(
    solver: 'NaiveSolver', family, name: str, progress: Optional[ProgressCallback] = None
) -> Solution:
    """
    Solve every sequence of ``family`` (from :func:`sequence_family`) with ``solver``.

    ``solver`` (a :class:`~psomdp_core.solvers.naive.NaiveSolver`) gives the algorithm and its
    settings;
    ``progress`` gets a report per policy-iteration round.

    ValueError, before any work, when the solve would not fit in the available memory.
    """
    model = family.model
    check_codable(model.num_actions, family.prefix_length)
    check_memory(
        required_memory_bytes(model, family.prefix_length, solver.keep_q_values),
        f'solving all {model.num_actions}^{family.prefix_length} sequences'
        f' on {model.num_states} states',
    )
    start = np.zeros(model.num_states)
    if solver.algorithm == 'policy_iteration':
        for _ in range(solver.warm_start_sweeps):
            start, _ = family.improve(start)
        _, initial_choices = family.improve(start)
        solved = policy_iteration(
            family, initial_choices, solver.tolerance, progress=progress, name=name
        )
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
