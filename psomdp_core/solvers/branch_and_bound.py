"""
Branch and bound over action prefixes (Section V, Algorithm 1), inside policy iteration.

The paper's Algorithm 1 prunes prefixes with bounds on U* — an extra-check-in relaxation
above, a restricted-suffix process below — whose gap compounds over the infinite horizon.
Here the same level-by-level search is the *improvement step of policy iteration*: for
the current plans π with exactly evaluated values V = V^π, it finds per state
``max_{a ∈ A^κ} R^{κ,γ}(s, a) + γ^κ Σ T^κ(s', a, s) V(s')`` (the right-hand side of
Eq. (4) with V in place of U*), whose terminal values are known exactly, so the bounds
only relax one period:

* upper bound of a prefix p at state s, for every τ (not only divisors of κ): an announced
  extra check-in right after p (Section III-A, Lemma 2, Eq. (12)), then the open-loop
  check-in bounds of :mod:`psomdp_core.solvers.tail_bounds` —
  ``R^τ(s, p) + γ^τ Σ T^τ(s', p, s) W̄_{κ−τ}(s')``, exact for the last ``lookahead``
  levels;
* lower bound: p completed by the rest of s's current plan (Section IV, Eq. (20) with that
  suffix, Theorem 6 [thm:lb:ext]). s's plan itself is the first *witness*; the witness
  row, the one with the best lower bound, is never pruned and its lower bound never
  decreases from one level to the next.

Each level extends every surviving prefix by every action (Algorithm 1, lines 5–6) and
prunes the rows whose upper bound is at most ``ε`` above the best lower bound of their
state, except the witness (lines 13–17): at an absorbing goal all sequences tie and one
is kept. Plans switch where the search finds a sequence better by more than ``ε``;
when none exists, the search itself certifies ``BV ≤ V + ε``, so
``‖V − U*‖∞ ≤ ε/(1 − γ^κ)``, the reported error bound.

A level is built a block of rows at a time, and a block keeps only the rows that can
survive the previous level's best lower bounds (which the witnesses carry forward), so a
level never holds every row times every action at once. Belief rows are kept in the layout
of :func:`~psomdp_core.solvers.operators.belief_operators` (on their support for sparse models).

The last levels are not walked one by one: once at most ``lookahead`` steps remain and the
survivors have at most ``ENUMERATION_LIMIT`` completions in all — and one step before the end
in any case — every completion is scored exactly with the (S, A^m) backup tables the
check-in bounds are made of (:class:`PrefixSearch`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
import time
from typing import Callable, Iterator, List, Optional, Tuple

import numpy as np

from psomdp_core.model import PSOMDP
from psomdp_core.progress import LEVEL, ProgressCallback, ProgressReport, ROUND_END
from psomdp_core.solution import KeptSequences, LevelStatistics, Solution
from psomdp_core.solvers.composition import (
    backup_all_sequences,
    backups_by_length,
    compose_rows,
    expand_rows,
)
from psomdp_core.solvers.memory import check_memory
from psomdp_core.solvers.operators import belief_operators, Beliefs
from psomdp_core.solvers.sequence_mdp import (
    AtomicActions,
    group_best,
    group_starts,
    policy_iteration,
    ROUNDING,
)
from psomdp_core.solvers.sequences import check_codable, decode_sequences, encode_sequences
from psomdp_core.solvers.tail_bounds import tail_upper_bounds
from psomdp_core.validation import validated_count, validated_tolerance

ENUMERATION_LIMIT = 1 << 25
"""Most (row, completion) Q-values a search scores in one product at its last level (256 MiB
of float64), unless a single step remains (then there are as many as the rows the next level
would have had). Scoring completions at once is much cheaper than walking the last levels:
raising the limit from 2^16 to 2^25 took a 50×50 map at κ = 8 from 7.3 s to 1.8 s."""
LEVEL_BLOCK_BYTES = 1 << 26
"""Belief rows a level expands at once, in bytes of the expanded rows."""
SOLVER_NAME = 'branch and bound'
SEED_ROUNDS = 1
"""Rollout-improvement rounds of :func:`seed_plans` (1, 3 and 10 measured: 1 is fastest on
the 20×20 and 50×50 maps and the 6×11 one; more rounds save at most one search)."""
SEED_ROUND_STATES = 1024
"""Models with fewer states skip those rounds: measured at κ = 8, a round costs 18% on the
56-state map and 12% on a 783-state grid (no search saved) and saves 20% on a 2109-state grid
and 55% on an 8469-state one (one search saved)."""
STABLE_SWEEPS = 10
"""Sweeps without a change of the greedy policy that end the value iteration of
:func:`fully_observable_values`."""


@dataclass(frozen=True)
class BranchAndBoundSolver:
    """
    Exact PSO-MDP solver: policy iteration whose improvement step is Algorithm 1.

    ``tolerance``: the pruning and switching slack ε is ``tolerance·(1 − γ^κ)/2``, so the
    certified error bound is about ``tolerance`` — never below the round-off floor of 64
    ulps of the largest value, divided by ``1 − γ^κ`` (it reaches 1e-8 at γ = 0.99, κ = 2).
    ``lookahead``: the longest open-loop chunk of the check-in bounds; they cost
    ``|S|·|A|^lookahead`` per level and are exact for the last ``lookahead`` levels.
    """

    tolerance: float = 1e-9
    lookahead: int = 4
    max_iterations: int = 100

    def __post_init__(self) -> None:
        validated_tolerance(self.tolerance)
        validated_count('lookahead', self.lookahead)
        validated_count('max_iterations', self.max_iterations)

    def solve(self, model: PSOMDP, progress: Optional[ProgressCallback] = None) -> Solution:
        """
        Solve ``model``.

        ``progress`` gets a report after every searched prefix level and at the end of
        every policy-iteration round.

        ValueError, before any work, when the solve would not fit in the available memory.
        """
        check_codable(model.num_actions, model.kappa)
        lookahead = min(self.lookahead, model.kappa)
        check_memory(
            estimated_search_bytes(model, lookahead),
            f'branch and bound on {model.num_states} states with kappa {model.kappa}',
        )
        started = time.perf_counter()
        period_discount = model.discount**model.kappa
        operators = belief_operators(model)
        plans, beliefs, rewards = seed_plans(model, lookahead, self._slack)
        for iteration in range(1, self.max_iterations + 1):
            values = operators.policy_values(beliefs, rewards, period_discount)
            rounding, slack = _rounding(values), self._slack(model, values)
            search = PrefixSearch(model, plans, values, lookahead, slack)
            result = search.run(_level_reporter(progress, iteration, started))
            improving = result.best_values > values + slack
            if progress is not None:
                seconds = time.perf_counter() - started
                improved = int(improving.sum())
                progress(
                    ProgressReport(SOLVER_NAME, ROUND_END, iteration, seconds, improving=improved)
                )
            if not improving.any():
                break
            beliefs = _switched(model, plans, beliefs, rewards, improving, result.best_plans)
        else:
            iterations = self.max_iterations
            raise RuntimeError(f'branch and bound did not converge in {iterations} iterations')
        # No sequence beats its state's best survivor by more than the slack (pruning rule),
        # so ‖BV − V‖∞ ≤ bellman_gap, up to the round-off of computing it.
        bellman_gap = max(float(np.max(result.best_values - values)), 0.0) + slack
        return Solution(
            values=values,
            plans=plans,
            kept=result.kept,
            iterations=iteration,
            error_bound=(bellman_gap + rounding) / (1.0 - period_discount),
            solver=SOLVER_NAME,
            levels=result.levels,
        )

    def _slack(self, model: PSOMDP, values: np.ndarray) -> float:
        """Return the pruning and switching slack ε for values ``values``."""
        return max(self.tolerance * (1.0 - model.discount**model.kappa) / 2.0, _rounding(values))


def _rounding(values: np.ndarray) -> float:
    """Return the round-off of computing ``values``: 64 ulps of the largest (plus one)."""
    return ROUNDING * (float(np.max(np.abs(values))) + 1.0)


def _level_reporter(
    progress: Optional[ProgressCallback], iteration: int, started: float
) -> Optional[Callable[[LevelStatistics], None]]:
    """Return the per-level callback of search round ``iteration``, reporting to ``progress``."""
    if progress is None:
        return None

    def report(level: LevelStatistics) -> None:
        seconds = time.perf_counter() - started
        progress(
            ProgressReport(
                SOLVER_NAME, LEVEL, iteration, seconds, level.prefix_length, level.survivors
            )
        )

    return report


def estimated_search_bytes(model: PSOMDP, lookahead: int) -> float:
    """
    Memory a search needs at least.

    The (S, A^m) completion tables for m ≤ ``lookahead`` (twice, while they are built), the κ −
    1 suffix-value tables on the belief supports, and one level of one row per state and
    action, three copies (expanded, scored, kept), and the Q-values of the completions scored
    at once.
    """
    row_bytes = belief_operators(model).row_bytes(model.kappa)
    return search_bytes(model.num_states, model.num_actions, model.kappa, lookahead, row_bytes)


def search_bytes(
    num_states: int, num_actions: int, kappa: int, lookahead: int, row_bytes: float
) -> float:
    """
    :func:`estimated_search_bytes` of a model of these sizes whose belief rows take ``row_bytes``.

    With ``row_bytes`` 0, the least any model of these sizes needs.
    """
    tables = 2 * 8.0 * num_states * sum(num_actions**length for length in range(lookahead + 1))
    suffix_tables = (kappa - 1) * num_states * row_bytes * 4.0 / 3.0
    level = 3 * num_states * num_actions * row_bytes
    enumeration = 8.0 * min(ENUMERATION_LIMIT, num_states * num_actions**kappa)
    return tables + suffix_tables + level + enumeration


def seed_plans(
    model: PSOMDP, lookahead: int, slack: Callable[[PSOMDP, np.ndarray], float]
) -> Tuple[np.ndarray, Beliefs, np.ndarray]:
    """
    Return the first plans and their compositions ``T^κ`` and ``R^{κ,γ}``.

    :func:`rollout_plans` from the fully observable values, then policy iteration whose
    improvement step is a rollout from the current values — a state switches to its rollout
    plan where that plan's Q-value beats its value by more than ``slack(model, values)`` — for
    ``SEED_ROUNDS`` rounds on models of at least ``SEED_ROUND_STATES`` states.

    A rollout costs about one level of a search, so the searches start from plans that
    are much closer to optimal and fewer of them are needed (4 instead of 6 on a 50×50 map
    at κ = 6).
    """
    operators = belief_operators(model)
    states, period_discount = np.arange(model.num_states), model.discount**model.kappa
    plans = rollout_plans(model, fully_observable_values(model), lookahead)
    beliefs, rewards = compose_rows(model, states, plans)
    for _ in range(SEED_ROUNDS if model.num_states >= SEED_ROUND_STATES else 0):
        values = operators.policy_values(beliefs, rewards, period_discount)
        candidates = rollout_plans(model, values, lookahead)
        candidate_beliefs, candidate_rewards = compose_rows(model, states, candidates)
        expected = operators.expected(candidate_beliefs, values)
        better = candidate_rewards + period_discount * expected > values + slack(model, values)
        if not better.any():
            break
        plans[better] = candidates[better]
        rewards[better] = candidate_rewards[better]
        switched = operators.select(candidate_beliefs, better)
        beliefs = operators.replaced(beliefs, np.flatnonzero(better), switched)
    return plans, beliefs, rewards


def _switched(
    model: PSOMDP,
    plans: np.ndarray,
    beliefs: Beliefs,
    rewards: np.ndarray,
    switching: np.ndarray,
    new_plans: np.ndarray,
) -> Beliefs:
    """
    Switch ``plans`` to ``new_plans`` where ``switching``, and return the updated beliefs.

    ``rewards`` become the switched plans' ``R^{κ,γ}`` (``plans`` and ``rewards`` change in place).
    In the returned rows, the beliefs ``T^κ`` of the switched plans replace theirs, and the others
    are kept.
    """
    states = np.flatnonzero(switching)
    plans[states] = new_plans[states]
    new_beliefs, rewards[states] = compose_rows(model, states, plans[states])
    return belief_operators(model).replaced(beliefs, states, new_beliefs)


def fully_observable_values(model: PSOMDP) -> np.ndarray:
    """
    Return U* of the fully observable MDP (a check-in after every step, Section III-C).

    It is solved exactly by policy iteration from the greedy policy of value-iteration sweeps: at
    least ⌈1/(1 − γ)⌉, then until the greedy policy has not changed for ``STABLE_SWEEPS`` sweeps
    (at most ten times as many). The sweeps save most of the rounds: 12 → 1 on a 20×20 map, 53 → 1
    on a 50×50 one (10 ms → 1.7 ms and 130 ms → 16 ms).

    Only a heuristic: it seeds the first plans (:func:`rollout_plans`); the solve is exact
    whatever it returns.
    """
    fully_observable = AtomicActions(model)
    horizon = int(np.ceil(1.0 / (1.0 - model.discount)))
    values, greedy, unchanged = np.zeros(model.num_states), None, 0
    for sweep in range(1, 10 * horizon + 1):
        values, choices = fully_observable.improve(values)
        same = greedy is not None and np.array_equal(choices, greedy)
        unchanged = unchanged + 1 if same else 0
        greedy = choices
        if sweep >= horizon and unchanged >= STABLE_SWEEPS:
            break
    return policy_iteration(fully_observable, greedy, tolerance=1e-6).values


def rollout_plans(model: PSOMDP, terminal_values: np.ndarray, lookahead: int) -> np.ndarray:
    """
    Return a κ-plan per state (S, κ), built ``lookahead`` actions at a time.

    Each chunk is the best open-loop chunk for the current belief under the check-in bounds of
    ``terminal_values`` (:func:`~psomdp_core.solvers.tail_bounds.tail_upper_bounds`).
    """
    kappa = model.kappa
    operators = belief_operators(model)
    checkin_bounds = tail_upper_bounds(model, terminal_values, kappa - lookahead, lookahead)
    beliefs = operators.point_masses(np.arange(model.num_states))
    plans = np.empty((model.num_states, kappa), dtype=np.int64)
    for start in range(0, kappa, lookahead):
        length = min(lookahead, kappa - start)
        backups = backup_all_sequences(model, length, checkin_bounds[kappa - start - length])
        # The first chunk starts from certainty.
        scores = backups if start == 0 else operators.expected(beliefs, backups)
        actions = decode_sequences(np.argmax(scores, axis=1), length, model.num_actions)
        plans[:, start: start + length] = actions
        if start + length < kappa:
            for offset in range(length):
                beliefs = operators.step(beliefs, actions[:, offset])
    return plans


@dataclass(frozen=True)
class PrefixRows:
    """
    Rows of one search level, sorted by (state, prefix code).

    The start state, the code of the prefix, its belief ``T^τ(·, prefix, state)`` and its
    reward ``R^{τ,γ}``.
    """

    states: np.ndarray
    codes: np.ndarray
    beliefs: Beliefs
    rewards: np.ndarray


@dataclass(frozen=True)
class PrefixSearchResult:
    """
    What one improvement step found.

    ``best_values[s]`` / ``best_plans[s]``: the best backup of V over all κ-sequences (to
    within the pruning slack) and a sequence attaining it; ``kept``: each state's best
    sequence and its current plan with their backups; ``levels``: one LevelStatistics per
    searched prefix length, ending with κ.
    """

    best_values: np.ndarray
    best_plans: np.ndarray
    kept: KeptSequences
    levels: Tuple[LevelStatistics, ...]


class PrefixSearch:
    """
    One improvement step: the level-by-level search of Algorithm 1 for terminal values V.

    Construction builds ``completions[m]``, the (S, A^m) backups ``G_m`` of V over every
    m-sequence for m ≤ ``lookahead`` (:func:`backups_by_length`). The bound tables are
    built when a level is first pruned: ``checkin_bounds[m]``, the upper bound on the value
    of m remaining steps after an extra check-in, and ``suffix_tables[m]``, the value of the
    last m actions of each state's plan. :meth:`run` searches levels until the surviving
    prefixes have at most ``ENUMERATION_LIMIT`` completions in all and the rest of the
    period is no longer than the lookahead, or until one step remains; those completions
    are then scored exactly at once, ``R^τ + γ^τ T^τ G_{κ−τ}`` (the last level, κ, is
    always scored that way; with κ ≤ ``lookahead`` that can be from the check-in itself).
    """

    def __init__(
        self, model: PSOMDP, plans: np.ndarray, values: np.ndarray, lookahead: int, slack: float
    ) -> None:
        self.model = model
        self.slack = slack
        self.operators = belief_operators(model)
        self.plans, self.values, self.lookahead = plans, values, lookahead
        self.plan_codes = encode_sequences(plans, model.num_actions)
        tabulated = backups_by_length(model, min(lookahead, model.kappa), values)
        self.completions = [values.reshape(-1, 1), *tabulated]

    @cached_property
    def checkin_bounds(self) -> np.ndarray:
        """(κ, S): row m bounds the value of m remaining steps after an extra check-in."""
        horizon = self.model.kappa - 1
        tabulated = self.completions[1: min(self.lookahead, horizon) + 1]
        exact = [table.max(axis=1) for table in tabulated]
        return tail_upper_bounds(self.model, self.values, horizon, self.lookahead, exact)

    @cached_property
    def suffix_tables(self) -> dict:
        """Per m = 1 … κ − 1: the value of the last m actions of each state's plan."""
        return self.operators.suffix_value_tables(self.plans, self.completions)

    def run(
        self, on_level: Optional[Callable[[LevelStatistics], None]] = None
    ) -> PrefixSearchResult:
        """Search; ``on_level`` is called with the statistics of every searched level."""
        num_states = self.model.num_states
        levels: List[LevelStatistics] = []
        states = np.arange(num_states)
        start = PrefixRows(
            states,
            np.zeros(num_states, dtype=np.int64),
            self.operators.point_masses(states),
            np.zeros(num_states),
        )
        blocks = [start]  # a level is held as blocks of rows, released one by one when extended
        # The previous level's best lower bounds, less the slack, and each state's witness.
        threshold = np.full(num_states, -np.inf)
        witness_codes = np.zeros(num_states, dtype=np.int64)
        depth, survivors, started = 0, num_states, time.perf_counter()
        while not self._enumerable(depth, survivors):
            depth += 1
            carried = witness_codes * self.model.num_actions + self.plans[:, depth - 1]
            level = self._next_level(blocks, depth, threshold, carried)
            candidates, blocks, best_lower, witness_codes, gap = level
            threshold = best_lower - self.slack
            states = np.concatenate([block.states for block in blocks])
            levels.append(self._statistics(depth, candidates, states, started, gap))
            if on_level is not None:
                on_level(levels[-1])
            survivors, started = states.shape[0], time.perf_counter()
        return self._complete(depth, self._joined(blocks), levels, started)

    def _enumerable(self, depth: int, survivors: int) -> bool:
        """
        Return whether the completions of ``survivors`` rows are scored at once.

        The rows have prefix length ``depth``; when their completions are not scored at once, they
        are searched further.
        """
        remaining = self.model.kappa - depth
        return remaining < len(self.completions) and (
            remaining == 1 or survivors * self.model.num_actions**remaining <= ENUMERATION_LIMIT
        )

    def _expand(self, rows: PrefixRows, depth: int) -> PrefixRows:
        """Every row of prefix length ``depth − 1`` extended by every action."""
        num_actions = self.model.num_actions
        beliefs, rewards = expand_rows(self.model, rows.beliefs, rows.rewards, depth - 1)
        codes = (rows.codes[:, None] * num_actions + np.arange(num_actions)).ravel()
        return PrefixRows(np.repeat(rows.states, num_actions), codes, beliefs, rewards)

    def _next_level(
        self, blocks: List[PrefixRows], depth: int, threshold: np.ndarray, carried: np.ndarray
    ) -> Tuple[int, List[PrefixRows], np.ndarray, np.ndarray, float]:
        """
        Return the rows of prefix length ``depth`` that survive pruning, and the largest bound gap.

        The rows come as blocks, with the number of candidates, each state's best lower bound and
        the code of its witness; the gap is the largest one between a state's best upper and best
        lower bound. ``blocks`` (the rows of length ``depth − 1``) is emptied on the way.

        Blocks of rows are expanded one at a time and keep only the rows whose upper bound
        beats ``threshold`` by more than the slack, or whose lower bound reaches it, and the
        rows ``carried[s]`` (the previous witness followed by the next action of s's plan,
        whose lower bound is that witness's) and s's plan prefix, which are never pruned.
        ``threshold`` is the previous level's best lower bound less the slack, so this
        level's best lower bound is at least it: a row the blocks drop has an upper bound
        within the slack of it and would be pruned anyway.
        """
        model = self.model
        remaining = model.kappa - depth
        prefix_discount = model.discount**depth
        prefix_codes = self.plan_codes // model.num_actions**remaining
        expanded_row_bytes = model.num_actions * self.operators.row_bytes(depth)
        block_rows = max(1, int(LEVEL_BLOCK_BYTES // expanded_row_bytes))
        most_upper = np.full(model.num_states, -np.inf)
        parts, uppers, lowers = [], [], []
        candidates = 0
        for parent in self._blocks_of(blocks, block_rows):
            child = self._expand(parent, depth)
            candidates += child.states.shape[0]
            checkin = self.operators.expected(child.beliefs, self.checkin_bounds[remaining])
            upper = child.rewards + prefix_discount * checkin
            lower = child.rewards + prefix_discount * self.operators.row_dots(
                child.beliefs, child.states, self.suffix_tables[remaining]
            )
            firsts = np.flatnonzero(np.r_[True, child.states[1:] != child.states[:-1]])
            block_states = child.states[firsts]
            block_most = np.maximum.reduceat(upper, firsts)
            most_upper[block_states] = np.maximum(most_upper[block_states], block_most)
            limit = threshold[child.states]
            keep = upper - limit > self.slack
            keep |= lower >= limit
            keep |= child.codes == prefix_codes[child.states]
            keep |= child.codes == carried[child.states]
            parts.append(self._selected(child, keep))
            uppers.append(upper[keep])
            lowers.append(lower[keep])
        upper, lower = np.concatenate(uppers), np.concatenate(lowers)
        states = np.concatenate([part.states for part in parts])
        codes = np.concatenate([part.codes for part in parts])
        best_lower, witnesses = group_best(lower, group_starts(states, model.num_states), states)
        keep = upper - best_lower[states] > self.slack
        keep[witnesses] = True
        keep |= codes == prefix_codes[states]
        keep |= codes == carried[states]
        gap = max(float(np.max(most_upper - best_lower)), 0.0)
        # Select part by part, releasing each part as it is done: a level never holds its
        # candidates twice.
        survivors, offset = [], 0
        while parts:
            part = parts.pop(0)
            count = part.states.shape[0]
            survivors.append(self._selected(part, keep[offset: offset + count]))
            offset += count
        return candidates, survivors, best_lower, codes[witnesses], gap

    def _blocks_of(self, blocks: List[PrefixRows], block_rows: int) -> Iterator[PrefixRows]:
        """
        Yield the rows of ``blocks`` in order, at most ``block_rows`` at a time.

        Each block is removed from the list before its rows are handed out.
        """
        while blocks:
            block = blocks.pop(0)
            count = block.states.shape[0]
            for start in range(0, count, block_rows):
                rows = slice(start, start + block_rows)
                if count <= block_rows:
                    yield block
                else:
                    yield PrefixRows(
                        block.states[rows],
                        block.codes[rows],
                        self.operators.select(block.beliefs, rows),
                        block.rewards[rows],
                    )
            del block

    def _selected(self, rows: PrefixRows, keep: np.ndarray) -> PrefixRows:
        beliefs = self.operators.select(rows.beliefs, keep)
        return PrefixRows(rows.states[keep], rows.codes[keep], beliefs, rows.rewards[keep])

    def _joined(self, parts: List[PrefixRows]) -> PrefixRows:
        if len(parts) == 1:
            return parts[0]
        return PrefixRows(
            np.concatenate([part.states for part in parts]),
            np.concatenate([part.codes for part in parts]),
            self.operators.concatenate([part.beliefs for part in parts]),
            np.concatenate([part.rewards for part in parts]),
        )

    def _complete(
        self, depth: int, rows: PrefixRows, levels: List[LevelStatistics], started: float
    ) -> PrefixSearchResult:
        """
        Score every completion of the rows at prefix length ``depth`` exactly.

        Keep each state's best sequence and its current plan.
        """
        model = self.model
        remaining = model.kappa - depth
        width = model.num_actions**remaining
        plan_codes = self.plan_codes
        # A row's reward and discount are the same for all its completions: rank by the
        # expected completion values.
        completion_values = self.operators.expected(rows.beliefs, self.completions[remaining])
        columns = np.argmax(completion_values, axis=1)
        every_row = np.arange(rows.states.shape[0])
        row_values = rows.rewards + model.discount**depth * completion_values[every_row, columns]
        first_rows = group_starts(rows.states, model.num_states)
        best_values, best_rows = group_best(row_values, first_rows, rows.states)
        best_codes = rows.codes[best_rows] * width + columns[best_rows]
        plan_rows = np.flatnonzero(rows.codes == plan_codes[rows.states] // width)
        plan_completions = completion_values[plan_rows, plan_codes % width]
        plan_q_values = rows.rewards[plan_rows] + model.discount**depth * plan_completions
        other_plans = np.flatnonzero(plan_codes != best_codes)
        kept_states = np.concatenate([np.arange(model.num_states), other_plans])
        order = np.argsort(kept_states, kind='stable')
        kept = KeptSequences(
            kept_states[order],
            np.concatenate([best_codes, plan_codes[other_plans]])[order],
            np.concatenate([best_values, plan_q_values[other_plans]])[order],
            model.kappa,
        )
        scored = completion_values.size
        levels.append(self._statistics(model.kappa, scored, kept.states, started, 0.0))
        return PrefixSearchResult(
            best_values=best_values,
            best_plans=decode_sequences(best_codes, model.kappa, model.num_actions),
            kept=kept,
            levels=tuple(levels),
        )

    def _statistics(
        self, prefix_length: int, candidates: int, states: np.ndarray, started: float, gap: float
    ) -> LevelStatistics:
        return LevelStatistics(
            prefix_length=prefix_length,
            candidates=int(candidates),
            survivors=int(states.shape[0]),
            survivors_per_state=np.bincount(states, minlength=self.model.num_states),
            seconds=time.perf_counter() - started,
            gap=gap,
        )
