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
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import List, Tuple

import numpy as np

from .composition import backup_all_sequences, expand_rows, extend_rows
from .model import PSOMDP
from .naive import NaiveSolver
from .sequence_mdp import ROUNDING, evaluate_plans, group_best, group_starts
from .sequences import check_codable, decode_sequences
from .solution import KeptSequences, LevelStatistics, Solution
from .tail_bounds import tail_upper_bounds
from .upper_bounds import omniscient_upper_bound
from .validation import validated_count, validated_tolerance

DOT_BLOCK_ROWS = 1 << 15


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
        sweeps = int(np.ceil(1.0 / (1.0 - model.discount)))
        omniscient = omniscient_upper_bound(model, NaiveSolver(self.tolerance, warm_start_sweeps=sweeps))
        plans = rollout_plans(model, omniscient.values, chunk)
        for iteration in range(1, self.max_iterations + 1):
            values = evaluate_plans(model, plans)
            rounding = ROUNDING * (float(np.max(np.abs(values))) + 1.0)
            slack = max(self.tolerance * (1.0 - period_discount) / 2.0, rounding)
            search = PrefixSearch(model, plans, values, chunk, slack)
            improving = search.best_values > values + slack
            if not improving.any():
                break
            plans = np.where(improving[:, None], search.best_plans, plans)
        else:
            raise RuntimeError(f"branch and bound did not converge in {self.max_iterations} iterations")
        # No sequence beats its state's best survivor by more than the slack (pruning rule),
        # so ‖BV − V‖∞ ≤ bellman_gap, up to the round-off of computing it.
        bellman_gap = max(float(np.max(search.best_values - values)), 0.0) + slack
        return Solution(
            values=values,
            plans=plans,
            kept=KeptSequences(search.states, search.codes, search.q_values, model.kappa),
            iterations=iteration,
            error_bound=(bellman_gap + rounding) / (1.0 - period_discount),
            solver="branch and bound",
            levels=tuple(search.levels),
        )


def rollout_plans(model: PSOMDP, terminal_values: np.ndarray, chunk: int) -> np.ndarray:
    """A κ-plan per state, built ``chunk`` actions at a time: each chunk is the best
    open-loop chunk for the current belief under the tail bounds of ``terminal_values``."""
    kappa = model.kappa
    tails = tail_upper_bounds(model, terminal_values, kappa - chunk, chunk)
    beliefs = np.eye(model.num_states)
    rewards = np.zeros(model.num_states)
    plans = np.empty((model.num_states, kappa), dtype=np.int64)
    for start in range(0, kappa, chunk):
        length = min(chunk, kappa - start)
        backups = backup_all_sequences(model, length, tails[kappa - start - length])
        actions = decode_sequences(np.argmax(beliefs @ backups, axis=1), length, model.num_actions)
        plans[:, start : start + length] = actions
        for offset in range(length):
            beliefs, rewards = extend_rows(model, beliefs, rewards, start + offset, actions[:, offset])
    return plans


def plan_suffix_values(model: PSOMDP, plans: np.ndarray, terminal_values: np.ndarray) -> np.ndarray:
    """(κ, S, S): entry [m, s, s'] is the value from s' of the last m < κ actions of
    ``plans[s]`` followed by ``terminal_values`` at the check-in."""
    kappa = model.kappa
    starts = np.arange(model.num_states)
    values = np.empty((kappa, model.num_states, model.num_states))
    values[0] = terminal_values
    for remaining in range(1, kappa):
        actions = plans[:, kappa - remaining]
        successors = model.expected_successor_values(values[remaining - 1].T)
        values[remaining] = model.rewards.T[actions] + model.discount * successors[actions, :, starts]
    return values


class PrefixSearch:
    """One improvement step: the level-by-level search of Algorithm 1 for terminal values V.

    After construction: ``best_values[s]`` / ``best_plans[s]`` are the best backup of V
    over all κ-sequences (to within the pruning slack) and a sequence attaining it;
    ``states``, ``codes``, ``q_values`` are the surviving sequences and their backups —
    they always include every state's current plan; ``levels`` has one LevelStatistics
    per prefix length.
    """

    def __init__(
        self, model: PSOMDP, plans: np.ndarray, values: np.ndarray, chunk: int, slack: float
    ) -> None:
        self.model = model
        self.slack = slack
        self.tails = tail_upper_bounds(model, values, model.kappa - 1, chunk)
        self.suffix_values = plan_suffix_values(model, plans, values)
        self.levels: List[LevelStatistics] = []
        num_actions = model.num_actions
        states = np.arange(model.num_states)
        codes = np.zeros(model.num_states, dtype=np.int64)
        plan_codes = np.zeros(model.num_states, dtype=np.int64)
        beliefs = np.eye(model.num_states)
        rewards = np.zeros(model.num_states)
        for depth in range(1, model.kappa + 1):
            started = time.perf_counter()
            beliefs, rewards = expand_rows(model, beliefs, rewards, depth - 1)
            states = np.repeat(states, num_actions)
            codes = (codes[:, None] * num_actions + np.arange(num_actions)).ravel()
            plan_codes = plan_codes * num_actions + plans[:, depth - 1]
            keep, lower_rows, gap = self._prune(depth, states, beliefs, rewards)
            keep |= codes == plan_codes[states]
            states, codes, beliefs, rewards = states[keep], codes[keep], beliefs[keep], rewards[keep]
            self.levels.append(
                LevelStatistics(
                    prefix_length=depth,
                    candidates=int(keep.shape[0]),
                    survivors=int(states.shape[0]),
                    survivors_per_state=np.bincount(states, minlength=model.num_states),
                    seconds=time.perf_counter() - started,
                    gap=gap,
                )
            )
        self.states, self.codes, self.q_values = states, codes, lower_rows[keep]
        self.best_values, best_rows = group_best(self.q_values, group_starts(states, model.num_states), states)
        self.best_plans = decode_sequences(codes[best_rows], model.kappa, num_actions)

    def _prune(
        self, depth: int, states: np.ndarray, beliefs: np.ndarray, rewards: np.ndarray
    ) -> Tuple[np.ndarray, np.ndarray, float]:
        """Rows to keep at prefix length ``depth``, their lower bounds, and the largest
        gap between a state's best upper and best lower bound."""
        remaining = self.model.kappa - depth
        prefix_discount = self.model.discount**depth
        upper_rows = rewards + prefix_discount * (beliefs @ self.tails[remaining])
        lower_rows = rewards + prefix_discount * self._suffix_dots(beliefs, states, self.suffix_values[remaining])
        best_lower, witnesses = group_best(lower_rows, group_starts(states, self.model.num_states), states)
        margins = upper_rows - best_lower[states]
        keep = margins > self.slack
        keep[witnesses] = True
        return keep, lower_rows, max(float(np.max(margins)), 0.0)

    @staticmethod
    def _suffix_dots(beliefs: np.ndarray, states: np.ndarray, suffix: np.ndarray) -> np.ndarray:
        """Row i: ``beliefs[i] · suffix[states[i]]``, in blocks so that no (n, S) gather is held."""
        dots = np.empty(states.shape[0])
        for start in range(0, states.shape[0], DOT_BLOCK_ROWS):
            block = slice(start, start + DOT_BLOCK_ROWS)
            dots[block] = np.einsum("ns,ns->n", beliefs[block], suffix[states[block]])
        return dots
