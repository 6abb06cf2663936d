"""
The prefix search of Algorithm 1 (Section V): the improvement step of branch and bound.

For terminal values V (the current plans' exact values in policy iteration), it finds per
state ``max_{a ∈ A^κ} R^{κ,γ}(s, a) + γ^κ Σ T^κ(s', a, s) V(s')`` (the right-hand side of
Eq. (4) with V in place of U*). The terminal values are known exactly, so the bounds only
relax one period:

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
is kept.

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
from psomdp_core.solution import KeptSequences, LevelStatistics
from psomdp_core.solvers.composition import backups_by_length, expand_rows
from psomdp_core.solvers.operators import belief_operators, BeliefOperators, Beliefs
from psomdp_core.solvers.sequence_mdp import group_best, group_starts
from psomdp_core.solvers.sequences import decode_sequences, encode_sequences
from psomdp_core.solvers.tail_bounds import tail_upper_bounds

ENUMERATION_LIMIT = 1 << 25
"""Most (row, completion) Q-values a search scores in one product at its last level (256 MiB
of float64), unless a single step remains (then there are as many as the rows the next level
would have had). Scoring completions at once is much cheaper than walking the last levels:
raising the limit from 2^16 to 2^25 took a 50×50 map at κ = 8 from 7.3 s to 1.8 s."""
LEVEL_BLOCK_BYTES = 1 << 26
"""Belief rows a level expands at once, in bytes of the expanded rows."""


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


@dataclass
class Level:
    """
    The rows of one prefix length that survived pruning, and what pruning the next one needs.

    ``blocks``: the rows, in order of (state, prefix code) across blocks (a level is held as
    blocks, never joined before it is extended); ``best_lower[s]``: s's best lower bound and
    ``witness_codes[s]`` the prefix attaining it; ``candidates``: the rows scored before pruning;
    ``gap``: the largest gap between a state's best upper and best lower bound.
    """

    depth: int
    blocks: List[PrefixRows]
    best_lower: np.ndarray
    witness_codes: np.ndarray
    candidates: int
    gap: float

    @property
    def states(self) -> np.ndarray:
        """Return the start state of every row."""
        return np.concatenate([block.states for block in self.blocks])

    def release(self, block_rows: int, operators: BeliefOperators) -> Iterator[PrefixRows]:
        """
        Hand the rows over in order, at most ``block_rows`` at a time, releasing each block.

        The level holds no rows afterwards: the next level is built while this one is freed.
        """
        while self.blocks:
            block = self.blocks.pop(0)
            count = block.states.shape[0]
            for start in range(0, count, block_rows):
                rows = slice(start, start + block_rows)
                if count <= block_rows:
                    yield block
                else:
                    yield PrefixRows(
                        block.states[rows],
                        block.codes[rows],
                        operators.select(block.beliefs, rows),
                        block.rewards[rows],
                    )
            del block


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

    The sequences have the length κ of ``plans`` (S, κ), the current plans (a phase's gap
    for a pass schedule); ``values`` are the terminal values V at the check-in after them.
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
        self.length = plans.shape[1]
        tabulated = backups_by_length(model, min(lookahead, self.length), values)
        self.completions = [values.reshape(-1, 1), *tabulated]

    @cached_property
    def checkin_bounds(self) -> np.ndarray:
        """(κ, S): row m bounds the value of m remaining steps after an extra check-in."""
        horizon = self.length - 1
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
        # Nothing is pruned at the first level: no lower bound yet, each plan its own witness.
        level = Level(
            depth=0,
            blocks=[start],
            best_lower=np.full(num_states, -np.inf),
            witness_codes=np.zeros(num_states, dtype=np.int64),
            candidates=num_states,
            gap=0.0,
        )
        survivors, started = num_states, time.perf_counter()
        while not self._enumerable(level.depth, survivors):
            level = self._next_level(level)
            states = level.states
            levels.append(
                self._statistics(level.depth, level.candidates, states, started, level.gap)
            )
            if on_level is not None:
                on_level(levels[-1])
            survivors, started = states.shape[0], time.perf_counter()
        return self._complete(level.depth, self._joined(level.blocks), levels, started)

    def _enumerable(self, depth: int, survivors: int) -> bool:
        """
        Return whether the completions of ``survivors`` rows are scored at once.

        The rows have prefix length ``depth``; when their completions are not scored at once, they
        are searched further.
        """
        remaining = self.length - depth
        return remaining < len(self.completions) and (
            remaining == 1 or survivors * self.model.num_actions**remaining <= ENUMERATION_LIMIT
        )

    def _expand(self, rows: PrefixRows, depth: int) -> PrefixRows:
        """Every row of prefix length ``depth − 1`` extended by every action."""
        num_actions = self.model.num_actions
        beliefs, rewards = expand_rows(self.model, rows.beliefs, rows.rewards, depth - 1)
        codes = (rows.codes[:, None] * num_actions + np.arange(num_actions)).ravel()
        return PrefixRows(np.repeat(rows.states, num_actions), codes, beliefs, rewards)

    def _next_level(self, previous: Level) -> Level:
        """
        Return the level after ``previous``: its rows that survive pruning, as blocks.

        ``previous`` is released on the way (:meth:`Level.release`). Its blocks are expanded one
        at a time and keep only the rows whose upper bound beats ``threshold`` by more than the
        slack, or whose lower bound reaches it, and the never-pruned rows: ``carried[s]`` (the
        previous witness followed by the next action of s's plan, whose lower bound is that
        witness's) and s's plan prefix. ``threshold`` is the previous level's best lower bound
        less the slack, so this level's best lower bound is at least it: a row the blocks drop
        has an upper bound within the slack of it and would be pruned anyway.
        """
        model = self.model
        depth = previous.depth + 1
        remaining = self.length - depth
        threshold = previous.best_lower - self.slack
        carried = previous.witness_codes * model.num_actions + self.plans[:, depth - 1]
        prefix_discount = model.discount**depth
        prefix_codes = self.plan_codes // model.num_actions**remaining
        expanded_row_bytes = model.num_actions * self.operators.row_bytes(depth)
        block_rows = max(1, int(LEVEL_BLOCK_BYTES // expanded_row_bytes))
        most_upper = np.full(model.num_states, -np.inf)
        parts, uppers, lowers, pins = [], [], [], []
        candidates = 0
        for parent in previous.release(block_rows, self.operators):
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
            pinned = child.codes == prefix_codes[child.states]
            pinned |= child.codes == carried[child.states]
            keep = upper - limit > self.slack
            keep |= lower >= limit
            keep |= pinned
            parts.append(self._selected(child, keep))
            uppers.append(upper[keep])
            lowers.append(lower[keep])
            pins.append(pinned[keep])
        upper, lower = np.concatenate(uppers), np.concatenate(lowers)
        states = np.concatenate([part.states for part in parts])
        codes = np.concatenate([part.codes for part in parts])
        best_lower, witnesses = group_best(lower, group_starts(states, model.num_states), states)
        keep = upper - best_lower[states] > self.slack
        keep[witnesses] = True
        keep |= np.concatenate(pins)
        gap = max(float(np.max(most_upper - best_lower)), 0.0)
        # Select part by part, releasing each part as it is done: a level never holds its
        # candidates twice.
        survivors, offset = [], 0
        while parts:
            part = parts.pop(0)
            count = part.states.shape[0]
            survivors.append(self._selected(part, keep[offset: offset + count]))
            offset += count
        return Level(depth, survivors, best_lower, codes[witnesses], candidates, gap)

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
        remaining = self.length - depth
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
            self.length,
        )
        scored = completion_values.size
        levels.append(self._statistics(self.length, scored, kept.states, started, 0.0))
        return PrefixSearchResult(
            best_values=best_values,
            best_plans=decode_sequences(best_codes, self.length, model.num_actions),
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
