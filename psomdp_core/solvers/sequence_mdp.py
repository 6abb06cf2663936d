"""
MDPs whose actions are action sequences, and exact solvers for them.

Every full solve in psomdp is Eq. (4) over some family of sequences: the composite-action
process (Section II, Definition 4), the extra-check-in relaxation (Section III, Eq. (19),
the same process with period ℓ) and the restricted-suffix process (Section IV, Eq. (20)).
:class:`SequenceFamily` holds *all* sequences ``p u`` with a free prefix ``p ∈ A^L`` and a
fixed suffix ``u``; backups are maximised in chunks
(:func:`~psomdp_core.solvers.composition.best_sequence_backups`), so memory is a small
multiple of ``|S|·|A|^(L-1)`` floats and ``T^κ`` is never built. :class:`AtomicActions` is
the one-step special case in a form that needs a handful of array operations per iteration.

A pass schedule has one family per phase (:class:`PhaseFamilies`, the (phase, state) MDP of
:mod:`psomdp_core.solvers.iteration`); :func:`solve_sequence_families` solves it by policy or
value iteration for :class:`SequenceMDPSettings`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional, Sequence, Tuple, Union

import numpy as np

from psomdp_core.model import PSOMDP
from psomdp_core.progress import ProgressCallback
from psomdp_core.solution import KeptSequences, Solution
from psomdp_core.solvers.composition import (
    backup_all_sequences,
    best_sequence_backups,
    compose_rows,
)
from psomdp_core.solvers.iteration import (
    Converged,
    Improvement,
    policy_iteration,
    value_iteration,
)
from psomdp_core.solvers.memory import check_memory
from psomdp_core.solvers.operators import belief_operators, Beliefs
from psomdp_core.solvers.sequences import check_codable, decode_sequences
from psomdp_core.validation import validated_count, validated_tolerance

ALGORITHMS = ('policy_iteration', 'value_iteration')
POLICY_ITERATION_ROUNDS = 1000
"""Rounds after which policy iteration over every sequence gives up (it never needed 100)."""


@dataclass(frozen=True)
class SequenceMDPSettings:
    """
    How :func:`solve_sequence_families` solves: the algorithm and its settings.

    ``algorithm`` is ``'policy_iteration'`` (Howard's, exact; the default) or
    ``'value_iteration'``, and ``tolerance`` is the certified error it aims at. With
    ``keep_q_values`` the solution keeps the final Q-value of every (state, sequence) pair in
    ``Solution.phase_kept`` (|S|·|A|^L rows per phase); otherwise it keeps only each state's
    chosen sequence. Policy iteration starts from the greedy policy of ``warm_start_sweeps``
    value-iteration sweeps from 0 (worth it where a sweep is cheap, e.g. over |A| actions).
    Construction raises ValueError naming a bad setting.
    """

    tolerance: float = 1e-9
    algorithm: str = 'policy_iteration'
    keep_q_values: bool = False
    warm_start_sweeps: int = 0

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f'algorithm must be one of {ALGORITHMS}, got {self.algorithm!r}')
        validated_tolerance(self.tolerance)
        validated_count('warm_start_sweeps', self.warm_start_sweeps, minimum=0)
        if not isinstance(self.keep_q_values, (bool, np.bool_)):
            raise ValueError(f'keep_q_values must be True or False, got {self.keep_q_values!r}')


class SequenceFamily:
    """
    All sequences ``p u``: a free prefix ``p ∈ A^prefix_length`` then a fixed ``suffix``.

    A candidate is identified by its prefix code. With an empty suffix this is the
    composite-action MDP of the model's own κ = ``prefix_length`` (Definition 4).
    ``suffix_beliefs`` holds ``T^{|u|}(·, u, s)`` per state s in the layout of
    :func:`~psomdp_core.solvers.operators.belief_operators`, and ``suffix_rewards`` holds
    ``R^{|u|,γ}(s, u)``.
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
        """Return ``R^{|u|,γ}(s, u) + γ^{|u|} Σ T^{|u|}(s', u, s) V(s')`` for every state s."""
        expected = belief_operators(self.model).expected(self.suffix_beliefs, values)
        return self.suffix_rewards + self.model.discount ** len(self.suffix) * expected

    def compose(self, choices: np.ndarray) -> Tuple[Beliefs, np.ndarray]:
        """Return ``T^L`` and ``R^{L,γ}`` of prefix ``choices[s]`` (then the suffix) from s."""
        return compose_rows(self.model, np.arange(self.model.num_states), self.sequences(choices))

    def improve(self, values: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Return each state's best backup of ``values`` over the family and its prefix code."""
        return best_sequence_backups(self.model, self.prefix_length, self.suffix_values(values))

    def all_backups(self, values: np.ndarray) -> np.ndarray:
        """Return the (S, A^prefix_length) backups of ``values``, one column per candidate."""
        return backup_all_sequences(self.model, self.prefix_length, self.suffix_values(values))


class AtomicActions:
    """
    The one-step MDP ⟨S, A, T, R⟩ with γ.

    Its sequences are single actions, so evaluation and improvement take a few array
    operations.
    """

    def __init__(self, model: PSOMDP) -> None:
        self.model = model
        self.step_discount = model.discount

    def sequences(self, choices: np.ndarray) -> np.ndarray:
        """Return the chosen actions as sequences of length 1."""
        return np.asarray(choices, dtype=np.int64)[:, None]

    def compose(self, choices: np.ndarray) -> Tuple[Beliefs, np.ndarray]:
        """Return ``T`` and ``R`` of the stationary policy ``choices``, one row per state."""
        rewards = self.model.rewards[np.arange(self.model.num_states), choices]
        return belief_operators(self.model).policy_transitions(choices), rewards

    prefix_length = 1

    def all_backups(self, values: np.ndarray) -> np.ndarray:
        """Return the (S, A) one-step backups ``R(s, a) + γ Σ T(s2 | s, a) V(s2)``."""
        successors = belief_operators(self.model).successor_values(values)
        return self.model.rewards + self.step_discount * successors

    def improve(self, values: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """Return each state's best one-step backup of ``values`` and its action."""
        backups = self.all_backups(values)
        best = np.argmax(backups, axis=1)
        return backups[np.arange(self.model.num_states), best], best


Family = Union[SequenceFamily, AtomicActions]
"""A family of sequences a sequence MDP chooses from, in either form."""


def sequence_family(model: PSOMDP, prefix_length: int, suffix: Tuple[int, ...] = ()) -> Family:
    """
    Return all sequences of ``prefix_length`` free actions then ``suffix``, in the fastest form.

    That is :class:`AtomicActions` for single actions, else a :class:`SequenceFamily`.
    """
    if prefix_length == 1 and not suffix:
        return AtomicActions(model)
    return SequenceFamily(model, prefix_length, suffix)


def group_starts(groups: np.ndarray, num_groups: int) -> np.ndarray:
    """Return the index of the first row of each group, for rows sorted by group."""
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


class PhaseFamilies:
    """
    The (phase, state) MDP of a schedule: phase i's actions are the sequences of ``families[i]``.

    Its values are (m, S); a policy is one candidate code per state and phase, evaluated
    exactly on the cyclic chain over (phase, state) and improved phase by phase against the
    values of the next phase (:mod:`psomdp_core.solvers.iteration`). One family is the
    periodic process of that family.
    """

    def __init__(self, families: Sequence[Family]) -> None:
        self.families = tuple(families)
        self.model = self.families[0].model
        self.contraction = max(family.step_discount for family in self.families)

    def evaluate(
        self, choices: Sequence[np.ndarray], initial: Optional[np.ndarray] = None
    ) -> np.ndarray:
        """
        Return the exact values (m, S) of playing candidate ``choices[i][s]`` in phase i.

        ``initial`` (m, S), values of choices close to these, is where an iterative solve
        starts (:meth:`~psomdp_core.solvers.operators.BeliefOperators.cyclic_policy_values`).
        """
        compositions = [family.compose(chosen) for family, chosen in zip(self.families, choices)]
        return belief_operators(self.model).cyclic_policy_values(
            [beliefs for beliefs, _ in compositions],
            [rewards for _, rewards in compositions],
            [family.step_discount for family in self.families],
            initial,
        )

    def improve(self, values: np.ndarray) -> Improvement:
        """Return, per phase and state, the best backup of the next phase's ``values``."""
        improved = [
            family.improve(values[(phase + 1) % len(self.families)])
            for phase, family in enumerate(self.families)
        ]
        return Improvement(
            np.stack([backups for backups, _ in improved]), tuple(best for _, best in improved)
        )

    def all_backups(self, values: np.ndarray, phase: int) -> np.ndarray:
        """Return phase ``phase``'s (S, candidates) backups of the next phase's ``values``."""
        return self.families[phase].all_backups(values[(phase + 1) % len(self.families)])


class ChosenCandidates:
    """
    The current candidate of every (phase, state), for :func:`policy_iteration`.

    ``values`` (m, S), values of choices close to ``choices`` (None if unknown), is where the
    first evaluation's iterative solve starts; each later one starts from the values of the
    evaluation before it.
    """

    def __init__(
        self,
        phases: PhaseFamilies,
        choices: Sequence[np.ndarray],
        values: Optional[np.ndarray] = None,
    ) -> None:
        self.phases = phases
        self.choices = [np.asarray(chosen, dtype=np.int64).copy() for chosen in choices]
        self.values = values

    def evaluate(self) -> np.ndarray:
        """Return the exact values (m, S) of the current choices."""
        self.values = self.phases.evaluate(self.choices, self.values)
        return self.values

    def switch(self, improving: np.ndarray, improvement: Improvement) -> None:
        """Switch to the improvement's best candidates where ``improving`` (m, S) is true."""
        for chosen, switching, best in zip(self.choices, improving, improvement.best_choices):
            chosen[switching] = best[switching]

    def policy_iteration(
        self,
        tolerance: float,
        progress: Optional[ProgressCallback] = None,
        name: str = 'policy iteration',
    ) -> Converged:
        """
        Run policy iteration from these choices, improving over every candidate.

        A plan switches where a backup beats its value by more than ``tolerance·(1 − c)``, c
        the contraction modulus of the phases, so the error bound is about ``tolerance``
        (:func:`~psomdp_core.solvers.iteration.policy_iteration`).
        """
        phases = self.phases
        return policy_iteration(
            self,
            lambda values, slack, iteration: phases.improve(values),
            phases.contraction,
            tolerance * (1.0 - phases.contraction),
            POLICY_ITERATION_ROUNDS,
            progress,
            name,
        )


def required_memory_bytes(model: PSOMDP, lengths: Sequence[int], keep_q_values: bool) -> float:
    """
    Return the peak bytes of solving every sequence of each of ``lengths`` actions (one per phase).

    The estimate counts three (S, A^(L−1)) float64 blocks of backups for the longest L, the
    (state, code, Q) rows of every sequence when they are kept, and three copies of the
    compositions ``T^L`` of the plans being evaluated.
    """
    operators = belief_operators(model)
    row_bytes = [operators.row_bytes(length) for length in lengths]
    return family_bytes(model.num_states, model.num_actions, lengths, keep_q_values, row_bytes)


def family_bytes(
    num_states: int,
    num_actions: int,
    lengths: Sequence[int],
    keep_q_values: bool,
    row_bytes: Sequence[float],
) -> float:
    """
    Return :func:`required_memory_bytes` for a model of these sizes and belief row sizes.

    ``row_bytes[i]`` is the size in bytes of a belief row after ``lengths[i]`` steps; with
    zeros it is the least any model of these sizes needs.
    """
    blocks = 3 * 8 * num_states * num_actions ** max(max(lengths) - 1, 0)
    kept = sum(3 * 8 * num_states * num_actions**length for length in lengths)
    compositions = sum(3 * num_states * row for row in row_bytes)
    return blocks + (kept if keep_q_values else 0) + compositions


def solve_sequence_families(
    settings: SequenceMDPSettings,
    families: Sequence[Family],
    name: str,
    progress: Optional[ProgressCallback] = None,
) -> Solution:
    """
    Solve every sequence of ``families`` (one per phase, from :func:`sequence_family`).

    ``settings`` give the algorithm and its settings; ``progress`` gets a report per
    policy-iteration round, named ``name`` like the returned solution's ``solver``.

    Before any work it raises ValueError if the sequences do not fit in 64-bit codes and
    MemoryRefusalError (a ValueError) if the solve would not fit in the available memory.
    """
    phases = PhaseFamilies(families)
    model = phases.model
    lengths = [family.prefix_length for family in phases.families]
    check_codable(model.num_actions, max(lengths))
    counts = ' + '.join(f'{model.num_actions}^{length}' for length in lengths)
    check_memory(
        required_memory_bytes(model, lengths, settings.keep_q_values),
        f'solving all {counts} sequences on {model.num_states} states',
    )
    start = np.zeros((len(lengths), model.num_states))
    if settings.algorithm == 'policy_iteration':
        for _ in range(settings.warm_start_sweeps):
            start = phases.improve(start).best_values
        greedy = phases.improve(start)
        current = ChosenCandidates(phases, greedy.best_choices, greedy.best_values)
        solved = current.policy_iteration(settings.tolerance, progress, name)
        choices = current.choices
    else:
        solved = value_iteration(phases.improve, start, phases.contraction, settings.tolerance)
        choices = solved.improvement.best_choices
    states = np.arange(model.num_states)
    kept = []
    for phase, family in enumerate(phases.families):
        if settings.keep_q_values:
            table = phases.all_backups(solved.values, phase)
            kept.append(
                KeptSequences(
                    states=np.repeat(states, table.shape[1]),
                    codes=np.tile(np.arange(table.shape[1], dtype=np.int64), model.num_states),
                    q_values=table.ravel(),
                    length=family.prefix_length,
                )
            )
        else:
            backups = solved.improvement.best_values[phase]
            kept.append(KeptSequences(states, choices[phase], backups, family.prefix_length))
    return Solution(
        phase_values=solved.values,
        phase_plans=tuple(
            family.sequences(chosen) for family, chosen in zip(phases.families, choices)
        ),
        phase_kept=tuple(kept),
        iterations=solved.iterations,
        error_bound=solved.error_bound,
        solver=name,
    )
