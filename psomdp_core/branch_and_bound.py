"""Branch and bound over action prefixes (Algorithm 1), inside policy iteration.

The paper's Algorithm 1 prunes prefixes with bounds on U* — an extra-check-in relaxation
above, a restricted-suffix process below — whose gap compounds over the infinite horizon.
Here the same level-by-level search is the *improvement step of policy iteration*: for
the current plans π with exactly evaluated values V = V^π, it finds per state
``max_{a ∈ A^κ} R^{κ,γ}(s, a) + γ^κ Σ T^κ(s', a, s) V(s')`` (the right-hand side of Eq.
mdp:qvalue with V in place of U*), whose terminal values are known exactly, so the bounds
only relax one period:

* upper bound of a prefix p at state s, for every τ (not only divisors of κ): an announced
  extra check-in right after p (Lemma 2), then the open-loop tail bounds of
  :mod:`psomdp_core.tail_bounds` — ``R^τ(s, p) + γ^τ Σ T^τ(s', p, s) W̄_{κ−τ}(s')``, exact
  for the last ``lookahead`` levels;
* lower bound: p completed by the rest of s's current plan (Eq. lowerbound:qvalue with
  that suffix, Theorem lb:ext). s's plan itself is the first *witness*; the witness row,
  the one with the best lower bound, is never pruned and its lower bound never decreases.

Each level extends every surviving prefix by every action (Algorithm 1, lines 5–6) and
prunes the rows whose upper bound is at most ``ε`` above the best lower bound of their
state, except the witness (lines 13–17): at an absorbing goal all sequences tie and one
is kept. Plans switch where the search finds a sequence better by more than ``ε``;
when none exists, the search itself certifies ``BV ≤ V + ε``, so
``‖V − U*‖∞ ≤ ε/(1 − γ^κ)``, the reported error bound.

The last levels are not walked one by one: once at most ``lookahead`` steps remain and the
survivors have at most ``ENUMERATION_LIMIT`` completions in all — and one step before the end
in any case — every completion is scored exactly with the (S, A^m) backup tables the tail
bounds are made of (:class:`PrefixSearch`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import List, Tuple

import numpy as np

from .composition import backup_all_sequences, backups_by_length, expand_rows, extend_rows
from .model import PSOMDP
from .sequence_mdp import ROUNDING, AtomicActions, evaluate_policy, group_best, group_starts
from .sequences import check_codable, decode_sequences, encode_sequences
from .solution import KeptSequences, LevelStatistics, Solution
from .tail_bounds import tail_upper_bounds
from .validation import validated_count, validated_tolerance

DOT_BLOCK_ROWS = 1 << 15
ENUMERATION_LIMIT = 1 << 16
"""Most (row, completion) Q-values a search scores in one product at its last level, unless a
single step remains (then there are as many as the rows the next level would have had)."""


@dataclass(frozen=True)
class BranchAndBoundSolver:
    """Exact PSO-MDP solver: policy iteration whose improvement step is Algorithm 1.

    ``tolerance``: the pruning and switching slack ε is ``tolerance·(1 − γ^κ)/2``, so the
    certified error bound is about ``tolerance`` — never below the round-off floor of 64
    ulps of the largest value, divided by ``1 − γ^κ`` (it reaches 1e-8 at γ = 0.99, κ = 2).
    ``lookahead``: the longest open-loop chunk of the tail bounds; they cost
    ``|S|·|A|^lookahead`` per level and are exact for the last ``lookahead`` levels.
    """

    tolerance: float = 1e-9
    lookahead: int = 4
    max_iterations: int = 100

    def __post_init__(self) -> None:
        validated_tolerance(self.tolerance)
        validated_count("lookahead", self.lookahead)
        validated_count("max_iterations", self.max_iterations)

    def solve(self, model: PSOMDP) -> Solution:
        check_codable(model.num_actions, model.kappa)
        period_discount = model.discount**model.kappa
        chunk = min(self.lookahead, model.kappa)
        plans, beliefs, rewards = rollout_plans(model, fully_observable_estimate(model), chunk)
        for iteration in range(1, self.max_iterations + 1):
            values = evaluate_policy(beliefs, rewards, period_discount)
            rounding = ROUNDING * (float(np.max(np.abs(values))) + 1.0)
            slack = max(self.tolerance * (1.0 - period_discount) / 2.0, rounding)
            search = PrefixSearch(model, plans, values, chunk, slack)
            improving = search.best_values > values + slack
            if not improving.any():
                break
            plans[improving] = search.best_plans[improving]
            beliefs[improving], rewards[improving] = search.best_compositions(improving)
        else:
            raise RuntimeError(f"branch and bound did not converge in {self.max_iterations} iterations")
        # No sequence beats its state's best survivor by more than the slack (pruning rule),
        # so ‖BV − V‖∞ ≤ bellman_gap, up to the round-off of computing it.
        bellman_gap = max(float(np.max(search.best_values - values)), 0.0) + slack
        return Solution(
            values=values,
            plans=plans,
            kept=search.kept,
            iterations=iteration,
            error_bound=(bellman_gap + rounding) / (1.0 - period_discount),
            solver="branch and bound",
            levels=tuple(search.levels),
        )


def fully_observable_estimate(model: PSOMDP) -> np.ndarray:
    """Value-iteration sweeps of the fully observable MDP from 0: at least ⌈1/(1 − γ)⌉, then
    until a sweep changes the greedy action of at most 1% of the states (at most ten times
    as many sweeps) — on a large map the values need that long to carry the goal across it.

    Only a heuristic: it seeds the first plans (:func:`rollout_plans`); the solve is exact
    whatever it returns.
    """
    fully_observable = AtomicActions(model)
    horizon = int(np.ceil(1.0 / (1.0 - model.discount)))
    values = np.zeros(model.num_states)
    greedy = None
    for sweep in range(1, 10 * horizon + 1):
        backups = fully_observable.all_backups(values)
        values = backups.max(axis=1)
        if sweep >= horizon - 1:
            previous, greedy = greedy, np.argmax(backups, axis=1)
            if previous is not None and np.count_nonzero(greedy != previous) <= 0.01 * model.num_states:
                break
    return values


def rollout_plans(
    model: PSOMDP, terminal_values: np.ndarray, chunk: int
) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A κ-plan per state, built ``chunk`` actions at a time: each chunk is the best
    open-loop chunk for the current belief under the tail bounds of ``terminal_values``.

    Returns the plans (S, κ) and their compositions ``T^κ`` (S, S) and ``R^{κ,γ}`` (S,).
    """
    kappa = model.kappa
    tails = tail_upper_bounds(model, terminal_values, kappa - chunk, chunk)
    beliefs = np.eye(model.num_states)
    rewards = np.zeros(model.num_states)
    plans = np.empty((model.num_states, kappa), dtype=np.int64)
    for start in range(0, kappa, chunk):
        length = min(chunk, kappa - start)
        backups = backup_all_sequences(model, length, tails[kappa - start - length])
        scores = backups if start == 0 else beliefs @ backups  # the first chunk starts from certainty
        actions = decode_sequences(np.argmax(scores, axis=1), length, model.num_actions)
        plans[:, start : start + length] = actions
        for offset in range(length):
            beliefs, rewards = extend_rows(model, beliefs, rewards, start + offset, actions[:, offset])
    return plans, beliefs, rewards


def plan_suffix_values(model: PSOMDP, plans: np.ndarray, completions: List[np.ndarray]) -> np.ndarray:
    """(κ, S, S): entry [m, s, s'] is the value from s' of the last m < κ actions of
    ``plans[s]`` followed by the terminal values V at the check-in.

    ``completions[m]`` is the (S, A^m) table of backups of V over every m-sequence
    (``completions[0]`` is V as a column), so the first ``len(completions)`` entries are
    columns of it; the rest add one action at a time.
    """
    kappa, num_actions = model.kappa, model.num_actions
    starts = np.arange(model.num_states)
    codes = encode_sequences(plans, num_actions)
    values = np.empty((kappa, model.num_states, model.num_states))
    tabulated = min(len(completions), kappa)
    for remaining in range(tabulated):
        values[remaining] = completions[remaining][:, codes % num_actions**remaining].T
    for remaining in range(tabulated, kappa):
        actions = plans[:, kappa - remaining]
        successors = model.expected_successor_rows(values[remaining - 1])
        values[remaining] = model.rewards.T[actions] + model.discount * successors[starts, actions]
    return values


class PrefixSearch:
    """One improvement step: the level-by-level search of Algorithm 1 for terminal values V.

    Levels are searched until the surviving prefixes have at most ``ENUMERATION_LIMIT``
    completions in all and the rest of the period is no longer than the lookahead, or until
    one step remains; those completions are then scored exactly at once,
    ``R^τ + γ^τ T^τ G_{κ−τ}`` with ``G_m`` the (S, A^m) table of
    :func:`~psomdp_core.composition.backups_by_length` (the last level, κ, is always scored
    that way).

    After construction: ``best_values[s]`` / ``best_plans[s]`` are the best backup of V
    over all κ-sequences (to within the pruning slack) and a sequence attaining it,
    ``best_compositions`` their ``T^κ`` and ``R^{κ,γ}``; ``kept`` holds each state's best
    sequence and its current plan with their backups; ``levels`` has one LevelStatistics
    per searched prefix length, ending with κ.
    """

    def __init__(
        self, model: PSOMDP, plans: np.ndarray, values: np.ndarray, chunk: int, slack: float
    ) -> None:
        self.model = model
        self.slack = slack
        kappa, num_actions = model.kappa, model.num_actions
        self.completions = [values.reshape(-1, 1), *backups_by_length(model, min(chunk, kappa - 1), values)]
        exact_tails = [table.max(axis=1) for table in self.completions[1:]]
        self.tails = tail_upper_bounds(model, values, kappa - 1, chunk, exact_tails)
        plan_codes = encode_sequences(plans, num_actions)
        self.suffix_values = plan_suffix_values(model, plans, self.completions)
        self.levels: List[LevelStatistics] = []
        states = np.arange(model.num_states)
        codes = np.zeros(model.num_states, dtype=np.int64)
        beliefs = np.eye(model.num_states)
        rewards = np.zeros(model.num_states)
        for depth in range(1, kappa + 1):
            started = time.perf_counter()
            beliefs, rewards = expand_rows(model, beliefs, rewards, depth - 1)
            states = np.repeat(states, num_actions)
            codes = (codes[:, None] * num_actions + np.arange(num_actions)).ravel()
            remaining = kappa - depth
            if remaining == 0:
                break
            keep, gap = self._prune(depth, states, beliefs, rewards)
            keep |= codes == plan_codes[states] // num_actions**remaining
            candidates = keep.shape[0]
            states, codes, beliefs, rewards = states[keep], codes[keep], beliefs[keep], rewards[keep]
            self._record(depth, candidates, states, started, gap)
            started = time.perf_counter()
            if remaining < len(self.completions) and (
                remaining == 1 or states.shape[0] * num_actions**remaining <= ENUMERATION_LIMIT
            ):
                break
        self._complete(depth, states, codes, beliefs, rewards, plan_codes, started)

    def _prune(
        self, depth: int, states: np.ndarray, beliefs: np.ndarray, rewards: np.ndarray
    ) -> Tuple[np.ndarray, float]:
        """Rows to keep at prefix length ``depth`` and the largest gap between a state's
        best upper and best lower bound."""
        remaining = self.model.kappa - depth
        prefix_discount = self.model.discount**depth
        upper_rows = rewards + prefix_discount * (beliefs @ self.tails[remaining])
        lower_rows = rewards + prefix_discount * self._suffix_dots(beliefs, states, self.suffix_values[remaining])
        best_lower, witnesses = group_best(lower_rows, group_starts(states, self.model.num_states), states)
        margins = upper_rows - best_lower[states]
        keep = margins > self.slack
        keep[witnesses] = True
        return keep, max(float(np.max(margins)), 0.0)

    def _complete(
        self,
        depth: int,
        states: np.ndarray,
        codes: np.ndarray,
        beliefs: np.ndarray,
        rewards: np.ndarray,
        plan_codes: np.ndarray,
        started: float,
    ) -> None:
        """Score every completion of the rows at prefix length ``depth`` exactly; keep each
        state's best sequence and its current plan."""
        model = self.model
        remaining = model.kappa - depth
        width = model.num_actions**remaining
        # A row's reward and discount are the same for all its completions: rank by the tails.
        tails = beliefs @ self.completions[remaining]
        columns = np.argmax(tails, axis=1)
        every_row = np.arange(states.shape[0])
        row_values = rewards + model.discount**depth * tails[every_row, columns]
        self.best_values, best_rows = group_best(row_values, group_starts(states, model.num_states), states)
        best_codes = codes[best_rows] * width + columns[best_rows]
        self.best_plans = decode_sequences(best_codes, model.kappa, model.num_actions)
        self._completed_depth = depth
        self._best_prefix_compositions = beliefs[best_rows], rewards[best_rows]
        plan_rows = np.flatnonzero(codes == plan_codes[states] // width)
        plan_q_values = rewards[plan_rows] + model.discount**depth * tails[plan_rows, plan_codes % width]
        other_plans = np.flatnonzero(plan_codes != best_codes)
        kept_states = np.concatenate([np.arange(model.num_states), other_plans])
        order = np.argsort(kept_states, kind="stable")
        self.kept = KeptSequences(
            kept_states[order],
            np.concatenate([best_codes, plan_codes[other_plans]])[order],
            np.concatenate([self.best_values, plan_q_values[other_plans]])[order],
            model.kappa,
        )
        self._record(model.kappa, tails.size, self.kept.states, started, 0.0)

    def best_compositions(self, selected: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """``T^κ(·, best_plans[s], s)`` (n, S) and ``R^{κ,γ}(s, best_plans[s])`` (n,) for
        the states ``selected`` (a boolean mask or indices)."""
        beliefs, rewards = (array[selected] for array in self._best_prefix_compositions)
        plans = self.best_plans[selected]
        for depth in range(self._completed_depth, self.model.kappa):
            beliefs, rewards = extend_rows(self.model, beliefs, rewards, depth, plans[:, depth])
        return beliefs, rewards

    def _record(self, prefix_length: int, candidates: int, states: np.ndarray, started: float, gap: float) -> None:
        self.levels.append(
            LevelStatistics(
                prefix_length=prefix_length,
                candidates=int(candidates),
                survivors=int(states.shape[0]),
                survivors_per_state=np.bincount(states, minlength=self.model.num_states),
                seconds=time.perf_counter() - started,
                gap=gap,
            )
        )

    @staticmethod
    def _suffix_dots(beliefs: np.ndarray, states: np.ndarray, suffix: np.ndarray) -> np.ndarray:
        """Row i: ``beliefs[i] · suffix[states[i]]``, in blocks so that no (n, S) gather is held."""
        dots = np.empty(states.shape[0])
        for start in range(0, states.shape[0], DOT_BLOCK_ROWS):
            block = slice(start, start + DOT_BLOCK_ROWS)
            dots[block] = np.einsum("ns,ns->n", beliefs[block], suffix[states[block]])
        return dots
