"""
The prefix search of Algorithm 1 (Section V): the improvement step of branch and bound.

For terminal values V (the current plans' exact values in policy iteration), it finds per
start state ``max_{a ∈ A^L} R^{L,γ}(s, a) + γ^L Σ T^L(s', a, s) V(s')`` (the right-hand side
of Eq. (4) with V in place of U*, L the plans' length: κ, or a phase's gap of a pass
schedule). The terminal values are known exactly, so the bounds only relax one period:

* upper bound of a prefix p at state s, for every τ (not only divisors of L): an announced
  extra check-in right after p (Section III-A, Lemma 2, Eq. (8)), then the open-loop
  check-in bounds of :mod:`psomdp_core.solvers.tail_bounds` —
  ``R^τ(s, p) + γ^τ Σ T^τ(s', p, s) W̄_{L−τ}(s')``, exact for the last ``lookahead``
  levels;
* lower bound: p completed by the rest of s's current plan (Section IV, Eq. (20) with that
  suffix, Theorem 6 [thm:lb:ext]). s's plan itself is the first *witness*; the witness
  row, the one with the best lower bound, is never pruned and its lower bound never
  decreases from one level to the next.

Each level extends every surviving prefix by every action (Algorithm 1, lines 5–6) and
prunes the rows whose upper bound is at most ``ε`` above the best lower bound of their
state, except the witness (lines 13–17): at an absorbing goal all sequences tie and one
is kept. Both bounds of a child ``p a`` are linear in its parent's belief, so they are
computed from the parent — ``R^{τ−1}(s, p) + γ^{τ−1} Σ_x T^{τ−1}(x, p, s) F(x, a)`` with F
one step of W̄ (upper) or of the plan's suffix values (lower) — and only the children that
survive are composed. A level is built a block of parents at a time, and a block keeps only
the children that can survive the previous level's best lower bounds (which the witnesses
carry forward), so a level never holds every row times every action at once. Belief rows
are kept in the layout of :func:`~psomdp_core.solvers.operators.belief_operators`.

The last levels of a state are not walked one by one: once at most ``lookahead`` steps
remain and its surviving prefixes have few enough completions (its share
``ENUMERATION_LIMIT / |S|``) — and one step before the end in any case — every completion is
scored exactly with the (S, A^m) backup tables the check-in bounds are made of. Every rule
is per start state, so a search over any subset of the states finds, for each of them, what
the search over all of them finds, bit for bit: the improvement step can be split into blocks
of states run anywhere (:class:`SearchTables` is what they share).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
import time
from typing import Callable, Dict, Iterator, List, Optional, Sequence, Tuple

import numpy as np

from psomdp_core.model import PSOMDP
from psomdp_core.solution import KeptSequences, LevelStatistics
from psomdp_core.solvers.composition import backups_by_length
from psomdp_core.solvers.operators import (
    belief_operators,
    BeliefOperators,
    Beliefs,
    ValueTable,
)
from psomdp_core.solvers.sequence_mdp import group_best
from psomdp_core.solvers.sequences import decode_sequences, encode_sequences
from psomdp_core.solvers.tail_bounds import tail_upper_bounds

ENUMERATION_LIMIT = 1 << 25
"""The most (row, completion) Q-values a search over every state scores at once (256 MiB of
float64; a state's share is this over |S|), unless a single step remains (then there are as
many as the rows the next level would have had). Scoring completions at once is much cheaper
than walking the last levels: raising the limit from 2^16 to 2^25 took a 50×50 map at κ = 8
from 7.3 s to 1.8 s."""
LEVEL_BLOCK_BYTES = 1 << 26
"""How many belief rows a level extends at once, in bytes of the rows they would expand to."""


class SearchTables:
    """
    What every search of one improvement step shares, built from the plans and V.

    ``plans`` (S, L) are the current plans, ``values`` the terminal values V at the check-in
    after them. ``completions[m]`` is the (S, A^m) table ``G_m`` of backups of V over every
    m-sequence for m ≤ ``lookahead`` (:func:`backups_by_length`; ``completions[0]`` is V as
    a column: a search of no states never builds them). These are built on first use too:
    ``checkin_bounds[m]``, the upper bound on the
    value of m remaining steps after an extra check-in, whose open-loop passes run on up to
    ``workers`` forked processes (:func:`~psomdp_core.solvers.tail_bounds.tail_upper_bounds`);
    ``stepped_checkin_bound(m)`` (S, A), their expectation one action later, for the m a
    search reaches (:meth:`built` builds every one for searches in other processes). The values
    of the plans' suffixes longer than the completion tables cover are built by each search for
    its own states
    (:meth:`suffix_tables`).
    """

    def __init__(
        self,
        model: PSOMDP,
        plans: np.ndarray,
        values: np.ndarray,
        lookahead: int,
        workers: int = 1,
    ) -> None:
        self.model = model
        self.workers = workers
        self.plans = np.asarray(plans, dtype=np.int64)
        self.values = np.asarray(values, dtype=np.float64)
        self.length = self.plans.shape[1]
        self.lookahead = min(lookahead, self.length)
        self.plan_codes = encode_sequences(self.plans, model.num_actions)
        self._stepped_checkin_bounds: Dict[int, np.ndarray] = {}

    @cached_property
    def operators(self) -> BeliefOperators:
        """Return the belief operators of the model."""
        return belief_operators(self.model)

    @cached_property
    def completions(self) -> List[np.ndarray]:
        """Return ``[V as a column, G_1, …, G_lookahead]``, built on first use."""
        tabulated = backups_by_length(self.model, self.lookahead, self.values)
        return [self.values.reshape(-1, 1), *tabulated]

    @cached_property
    def checkin_bounds(self) -> np.ndarray:
        """Return the (L, S) bounds: row m bounds the value of m steps left after a check-in."""
        horizon = self.length - 1
        tabulated = self.completions[1: min(self.lookahead, horizon) + 1]
        exact = [table.max(axis=1) for table in tabulated]
        return tail_upper_bounds(
            self.model, self.values, horizon, self.lookahead, exact, self.workers
        )

    def stepped_checkin_bound(self, remaining: int) -> np.ndarray:
        """
        Return the (S, A) table ``Σ_y T_a(x, y) W̄_m(y)``, x by a, for m = ``remaining``.

        Built on first use (all the check-in bounds are built with the first): a search whose
        states are all scored exactly ``lookahead`` steps before the end (every state of a small
        model) steps none of the shorter m.
        """
        stepped = self._stepped_checkin_bounds.get(remaining)
        if stepped is None:
            stepped = self.operators.successor_values(self.checkin_bounds[remaining])
            self._stepped_checkin_bounds[remaining] = stepped
        return stepped

    def built(self) -> 'SearchTables':
        """
        Build every table a search can use (m = 1 … L − 1), and return the tables.

        Searches in other processes then share them instead of each building its own.
        """
        for remaining in range(1, self.length):
            self.stepped_checkin_bound(remaining)
        self.completions  # built too where no check-in bound needs them (L = 1)
        return self

    def shared_with_forked_workers(self) -> 'SearchTables':
        """
        Return the tables :meth:`built`, with what the suffix tables read of the model built too.

        Workers forked afterwards inherit both; the model's part (the sparse layout's patterns
        of where the states can be, 0.07 s on a 200×200 grid at κ = 8) is kept by its
        operators for every later round
        (:meth:`~psomdp_core.solvers.operators.BeliefOperators.prepare_suffix_value_tables`).
        """
        self.operators.prepare_suffix_value_tables(
            self.length, self.lookahead, len(self.completions) - 1
        )
        return self.built()

    def suffix_tables(self, states: np.ndarray) -> Dict[int, ValueTable]:
        """
        Return, per m = lookahead … L − 1, the values of the last m actions of each plan.

        Row i of table m belongs to ``states[i]``: a search builds the rows of the states it
        searches (:meth:`~psomdp_core.solvers.operators.BeliefOperators.suffix_value_tables`).
        Shorter suffixes are scored with the completion tables.
        """
        return self.operators.suffix_value_tables(
            self.plans, self.completions, states, shortest=self.lookahead
        )

    def __getstate__(self) -> dict:
        """Return the tables without the operators, which the receiving process rebuilds."""
        return {name: value for name, value in self.__dict__.items() if name != 'operators'}

    @property
    def state_enumeration_limit(self) -> float:
        """Return how many completions of a state's surviving prefixes are scored at once."""
        return ENUMERATION_LIMIT / self.model.num_states


@dataclass(frozen=True)
class PrefixRows:
    """
    Rows of one search level, sorted by (state, prefix code).

    Row i holds the start state ``states[i]``, the code ``codes[i]`` of the prefix, its belief
    ``T^τ(·, prefix, state)`` and its reward ``R^{τ,γ}(state, prefix)``.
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
        Yield the rows in order, at most ``block_rows`` at a time, releasing each block.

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
                    yield _selected(operators, block, rows)
            del block


@dataclass(frozen=True)
class PrefixSearchResult:
    """
    What one search found for its start states ``states`` (sorted).

    The arrays are indexed like ``states``. For a searched state s, ``best_values`` and
    ``best_plans`` are the best backup of V over all L-sequences (to within the pruning slack)
    and a sequence attaining it; ``plan_q_values`` is the backup of s's current plan;
    ``best_rivals`` and ``plan_rivals`` are upper bounds on the backup of every sequence but
    the best one, and but the plan (−inf when there is none). ``kept`` holds each state's best
    sequence and its current plan with their backups, and ``levels`` one LevelStatistics per
    searched prefix length, ending with L (their ``survivors_per_state`` cover every state of
    the model, 0 for states not searched there).
    """

    states: np.ndarray
    best_values: np.ndarray
    best_plans: np.ndarray
    plan_q_values: np.ndarray
    best_rivals: np.ndarray
    plan_rivals: np.ndarray
    kept: KeptSequences
    levels: Tuple[LevelStatistics, ...]


@dataclass
class _Scores:
    """Each searched state's findings, filled in as its completions are scored."""

    best_values: np.ndarray
    best_codes: np.ndarray
    plan_q_values: np.ndarray
    best_rivals: np.ndarray
    scored: int = 0


class PrefixSearch:
    """
    The level-by-level search of Algorithm 1 for the terminal values of ``tables``.

    :meth:`run` searches the start states it is given: a level is pruned per state, and
    each state's completions are scored exactly at once as soon as it is ready (at most the
    lookahead left and its share of ``ENUMERATION_LIMIT``, or one step left), so what a
    state finds does not depend on the other states searched with it. The values of the
    plans' long suffixes are built for the searched states only (``suffixes``, rows in the
    order of ``searched``): split among workers, that work is split too.
    """

    def __init__(self, tables: SearchTables, slack: float) -> None:
        self.tables = tables
        self.model = tables.model
        self.operators = tables.operators
        self.slack = slack
        self.searched = np.arange(0)
        self.suffixes: Dict[int, ValueTable] = {}

    def run(
        self,
        states: Optional[np.ndarray] = None,
        on_level: Optional[Callable[[LevelStatistics], None]] = None,
    ) -> PrefixSearchResult:
        """
        Search from the check-in in each of ``states`` (default: every state).

        ``states`` must be sorted and distinct (ValueError otherwise). ``on_level`` is called
        with the statistics of every searched level.
        """
        num_states = self.model.num_states
        states = np.arange(num_states) if states is None else np.asarray(states, np.int64)
        if np.any(states[1:] <= states[:-1]):
            raise ValueError(f'states must be sorted and distinct, got {states!r}')
        self.searched = states
        if states.shape[0] and self.tables.length - 1 >= self.tables.lookahead:
            self.suffixes = self.tables.suffix_tables(states)
        start = PrefixRows(
            states,
            np.zeros(states.shape[0], dtype=np.int64),
            self.operators.point_masses(states),
            np.zeros(states.shape[0]),
        )
        # Nothing is pruned at the first level: no lower bound yet, each plan its own witness.
        level = Level(
            depth=0,
            blocks=[start],
            best_lower=np.full(num_states, -np.inf),
            witness_codes=np.zeros(num_states, dtype=np.int64),
            candidates=states.shape[0],
            gap=0.0,
        )
        scores = _Scores(
            np.full(num_states, -np.inf),
            np.zeros(num_states, dtype=np.int64),
            np.full(num_states, -np.inf),
            np.full(num_states, -np.inf),
        )
        levels: List[LevelStatistics] = []
        started = time.perf_counter()
        while states.shape[0]:
            level = self._score_ready(level, scores)
            if not level.blocks:
                break
            level = self._next_level(level, scores)
            levels.append(self._statistics(level, started))
            if on_level is not None:
                on_level(levels[-1])
            started = time.perf_counter()
        return self._result(states, scores, levels, started)

    def _score_ready(self, level: Level, scores: _Scores) -> Level:
        """
        Score the completions of the states that are ready; remove their rows from ``level``.

        ``level`` is changed in place and returned. A state is ready when at most the lookahead
        remains and its rows have at most its share of ``ENUMERATION_LIMIT`` completions, or
        when one step remains.
        """
        remaining = self.tables.length - level.depth
        if remaining > self.tables.lookahead or not level.blocks:
            return level
        states = level.states
        counts = np.bincount(states, minlength=self.model.num_states)
        width = self.model.num_actions**remaining
        ready = counts * width <= self.tables.state_enumeration_limit
        if remaining == 1:
            ready[:] = True
        if not ready[states].any():
            return level
        scored, continuing = [], []
        for block in level.blocks:
            chosen = ready[block.states]
            if chosen.all():
                scored.append(block)
            elif chosen.any():
                scored.append(_selected(self.operators, block, chosen))
                continuing.append(_selected(self.operators, block, ~chosen))
            else:
                continuing.append(block)
        self._score(_joined(self.operators, scored), level.depth, scores)
        level.blocks = continuing
        return level

    def _next_level(self, previous: Level, scores: _Scores) -> Level:
        """
        Return the level after ``previous``: its rows that survive pruning, as blocks.

        ``previous`` is released on the way (:meth:`Level.release`). Its blocks are extended one
        at a time and keep only the children whose upper bound beats ``threshold`` by more than
        the slack, or whose lower bound reaches it, and the never-pruned children:
        ``carried[s]`` (the previous witness followed by the next action of s's plan, whose
        lower bound is that witness's) and s's plan prefix. ``threshold`` is the previous
        level's best lower bound less the slack, so this level's best lower bound is at least
        it: a child the blocks drop has an upper bound within the slack of it and would be
        pruned anyway. The upper bound of every pruned child goes to its state's rival bound
        (``scores.best_rivals``).
        """
        model, operators = self.model, self.operators
        num_actions = model.num_actions
        depth = previous.depth + 1
        remaining = self.tables.length - depth
        threshold = previous.best_lower - self.slack
        carried = previous.witness_codes * num_actions + self.tables.plans[:, depth - 1]
        prefix_codes = self.tables.plan_codes // num_actions**remaining
        expanded_row_bytes = num_actions * operators.row_bytes(depth)
        block_rows = max(1, int(LEVEL_BLOCK_BYTES // expanded_row_bytes))
        most_upper = np.full(model.num_states, -np.inf)
        parts, uppers, lowers, pins = [], [], [], []
        candidates = 0
        for parent in previous.release(block_rows, operators):
            rows, upper, lower = self._children(parent, depth)
            candidates += rows.states.shape[0]
            block_first_rows = _group_firsts(rows.states)
            _group_maximum(most_upper, rows.states, block_first_rows, upper)
            limit = threshold[rows.states]
            pinned = rows.codes == prefix_codes[rows.states]
            pinned |= rows.codes == carried[rows.states]
            keep = upper - limit > self.slack
            keep |= lower >= limit
            keep |= pinned
            pruned = np.where(keep, -np.inf, upper)
            _group_maximum(scores.best_rivals, rows.states, block_first_rows, pruned)
            parts.append(self._composed(parent, rows, keep))
            uppers.append(upper[keep])
            lowers.append(lower[keep])
            pins.append(pinned[keep])
        upper, lower = np.concatenate(uppers), np.concatenate(lowers)
        states = np.concatenate([part.states for part in parts])
        codes = np.concatenate([part.codes for part in parts])
        first_rows = _group_firsts(states)
        searched = states[first_rows]
        best_lower = np.full(model.num_states, -np.inf)
        witness_codes = np.zeros(model.num_states, dtype=np.int64)
        maxima, witnesses = group_best(lower, first_rows, _row_groups(first_rows, states.shape[0]))
        best_lower[searched], witness_codes[searched] = maxima, codes[witnesses]
        keep = upper - best_lower[states] > self.slack
        keep[witnesses] = True
        keep |= np.concatenate(pins)
        _group_maximum(scores.best_rivals, states, first_rows, np.where(keep, -np.inf, upper))
        gap = max(float(np.max(most_upper[searched] - best_lower[searched])), 0.0)
        # Select part by part, releasing each part as it is done: a level never holds its
        # candidates twice.
        survivors, offset = [], 0
        while parts:
            part = parts.pop(0)
            count = part.states.shape[0]
            survivors.append(_selected(operators, part, keep[offset: offset + count]))
            offset += count
        return Level(depth, survivors, best_lower, witness_codes, candidates, gap)

    def _children(
        self, parent: PrefixRows, depth: int
    ) -> Tuple[PrefixRows, np.ndarray, np.ndarray]:
        """
        Return every child of ``parent`` and its upper and lower bounds.

        Child ``i·A + a`` is parent row i followed by action a, at prefix length ``depth``,
        with the reward ``R^{τ−1} + γ^{τ−1} Σ_x T^{τ−1}(x) R(x, a)``. The upper bound is the
        parent's belief against one step of the check-in bounds. While the completion table
        ``G_{m+1}`` exists (m the steps left after the child), the lower bound is its column
        ``a·A^m + (plan code mod A^m)``, and the children get no beliefs (those that
        survive are composed later). Before, the children's beliefs are composed and dotted
        with the plan's suffix-value table m (Eq. (20)).
        """
        model, operators, tables = self.model, self.operators, self.tables
        num_actions, remaining = model.num_actions, tables.length - depth
        parent_discount, discount = model.discount ** (depth - 1), model.discount**depth
        step_rewards = operators.expected(parent.beliefs, model.rewards)
        rewards = parent.rewards[:, None] + parent_discount * step_rewards
        checkin = operators.expected(parent.beliefs, tables.stepped_checkin_bound(remaining))
        upper = rewards + discount * checkin
        states = np.repeat(parent.states, num_actions)
        codes = (parent.codes[:, None] * num_actions + np.arange(num_actions)).ravel()
        if remaining + 1 <= tables.lookahead:
            width = num_actions**remaining
            suffixes = tables.plan_codes[parent.states] % width
            columns = np.arange(num_actions) * width + suffixes[:, None]
            completions = tables.completions[remaining + 1]
            lower = parent.rewards[:, None] + parent_discount * operators.column_dots(
                parent.beliefs, completions, columns
            )
            beliefs = None
        else:
            beliefs = operators.expand(parent.beliefs)
            table_rows = np.searchsorted(self.searched, states)
            suffix_values = operators.row_dots(beliefs, table_rows, self.suffixes[remaining])
            lower = rewards + discount * suffix_values.reshape(-1, num_actions)
        children = PrefixRows(states, codes, beliefs, rewards.ravel())
        return children, upper.ravel(), lower.ravel()

    def _composed(
        self, parent: PrefixRows, children: PrefixRows, keep: np.ndarray
    ) -> PrefixRows:
        """Return the ``keep`` children of ``parent`` with their beliefs."""
        rows = np.flatnonzero(keep)
        if children.beliefs is not None:
            return _selected(self.operators, children, rows)
        num_actions = self.model.num_actions
        parents = self.operators.select(parent.beliefs, rows // num_actions)
        beliefs = self.operators.step(parents, rows % num_actions)
        return PrefixRows(
            children.states[rows], children.codes[rows], beliefs, children.rewards[rows]
        )

    def _score(self, rows: PrefixRows, depth: int, scores: _Scores) -> None:
        """
        Score every completion of ``rows`` (prefix length ``depth``) exactly, into ``scores``.

        A row's reward and discount are the same for all its completions, so rows are ranked by
        their expected completion values. At the check-in (``depth`` 0, a period no longer than
        the lookahead) each row is certain of its state, so its expected completions are the
        state's row of the completion table, gathered rather than multiplied; where each state
        has one row, it is its state's best and there is no other row to rival it.
        """
        model, tables = self.model, self.tables
        remaining = tables.length - depth
        width = model.num_actions**remaining
        plan_codes = tables.plan_codes
        completions = tables.completions[remaining]
        if depth == 0:
            completion_values = completions[rows.states]
        else:
            completion_values = self.operators.expected(rows.beliefs, completions)
        columns = np.argmax(completion_values, axis=1)
        every_row = np.arange(rows.states.shape[0])
        discount = model.discount**depth
        row_values = rows.rewards + discount * completion_values[every_row, columns]
        first_rows = every_row if depth == 0 else _group_firsts(rows.states)
        one_row_each = first_rows.shape[0] == rows.states.shape[0]
        if one_row_each:
            states, best_values, best_rows = rows.states, row_values, every_row
        else:
            states = rows.states[first_rows]
            groups = _row_groups(first_rows, rows.states.shape[0])
            best_values, best_rows = group_best(row_values, first_rows, groups)
            # The best rival of each state's best: its other rows' best, or its best row's
            # second (below).
            others = row_values.copy()
            others[best_rows] = -np.inf
            _group_maximum(scores.best_rivals, rows.states, first_rows, others)
        scores.best_values[states] = best_values
        scores.best_codes[states] = rows.codes[best_rows] * width + columns[best_rows]
        plan_rows = np.flatnonzero(rows.codes == plan_codes[rows.states] // width)
        plan_completions = completion_values[plan_rows, plan_codes[rows.states[plan_rows]] % width]
        scores.plan_q_values[rows.states[plan_rows]] = (
            rows.rewards[plan_rows] + discount * plan_completions
        )
        scores.scored += completion_values.size
        if width > 1:
            # The best row's second largest: its largest but at the column chosen (12× faster
            # than np.partition on 56 rows of 625 completions, the same value). The expected
            # completions are this method's own array, no longer needed.
            chosen = completion_values if one_row_each else completion_values[best_rows]
            chosen[np.arange(best_rows.shape[0]), columns[best_rows]] = -np.inf
            second = chosen.max(axis=1)
            seconds = rows.rewards[best_rows] + discount * second
            scores.best_rivals[states] = np.maximum(scores.best_rivals[states], seconds)

    def _result(
        self, states: np.ndarray, scores: _Scores, levels: List[LevelStatistics], started: float
    ) -> PrefixSearchResult:
        """Return what the search found for ``states``: best and plan per state, and levels."""
        model, tables = self.model, self.tables
        best_codes = scores.best_codes[states]
        plan_codes = tables.plan_codes[states]
        other_plans = np.flatnonzero(plan_codes != best_codes)
        kept_states = np.concatenate([states, states[other_plans]])
        order = np.argsort(kept_states, kind='stable')
        plan_q_values = scores.plan_q_values[states]
        best_values = scores.best_values[states]
        kept = KeptSequences(
            kept_states[order],
            np.concatenate([best_codes, plan_codes[other_plans]])[order],
            np.concatenate([best_values, plan_q_values[other_plans]])[order],
            tables.length,
        )
        best_rivals = scores.best_rivals[states]
        levels.append(
            LevelStatistics(
                prefix_length=tables.length,
                candidates=int(scores.scored),
                survivors=int(kept.states.shape[0]),
                survivors_per_state=np.bincount(kept.states, minlength=model.num_states),
                seconds=time.perf_counter() - started,
                gap=0.0,
            )
        )
        return PrefixSearchResult(
            states=states,
            best_values=best_values,
            best_plans=decode_sequences(best_codes, tables.length, model.num_actions),
            plan_q_values=plan_q_values,
            best_rivals=best_rivals,
            plan_rivals=np.where(plan_codes == best_codes, best_rivals, best_values),
            kept=kept,
            levels=tuple(levels),
        )

    def _statistics(self, level: Level, started: float) -> LevelStatistics:
        states = level.states
        return LevelStatistics(
            prefix_length=level.depth,
            candidates=int(level.candidates),
            survivors=int(states.shape[0]),
            survivors_per_state=np.bincount(states, minlength=self.model.num_states),
            seconds=time.perf_counter() - started,
            gap=level.gap,
        )


def _group_firsts(groups: np.ndarray) -> np.ndarray:
    """Return the first row of each group, for rows sorted by group (cheaper than np.unique)."""
    starts = np.empty(groups.shape[0], dtype=bool)
    starts[:1] = True
    np.not_equal(groups[1:], groups[:-1], out=starts[1:])
    return np.flatnonzero(starts)


def _row_groups(first_rows: np.ndarray, num_rows: int) -> np.ndarray:
    """Return each row's group, 0 … n − 1, from the first rows of the n groups."""
    groups = np.zeros(num_rows, dtype=np.int64)
    groups[first_rows[1:]] = 1
    return np.cumsum(groups, out=groups)


def _group_maximum(
    maxima: np.ndarray, groups: np.ndarray, first_rows: np.ndarray, values: np.ndarray
) -> None:
    """
    Raise ``maxima[g]`` to the largest of ``values`` in group g, for rows sorted by group.

    ``first_rows`` are the groups' first rows (:func:`_group_firsts`).
    """
    if first_rows.shape[0] == 0:
        return
    owners = groups[first_rows]
    maxima[owners] = np.maximum(maxima[owners], np.maximum.reduceat(values, first_rows))


def _selected(operators: BeliefOperators, rows: PrefixRows, keep) -> PrefixRows:
    """Return the rows ``keep`` (a mask, indices or a slice) of ``rows``."""
    beliefs = operators.select(rows.beliefs, keep)
    return PrefixRows(rows.states[keep], rows.codes[keep], beliefs, rows.rewards[keep])


def _joined(operators: BeliefOperators, parts: Sequence[PrefixRows]) -> PrefixRows:
    """Return the rows of ``parts`` one after another."""
    if len(parts) == 1:
        return parts[0]
    return PrefixRows(
        np.concatenate([part.states for part in parts]),
        np.concatenate([part.codes for part in parts]),
        operators.concatenate([part.beliefs for part in parts]),
        np.concatenate([part.rewards for part in parts]),
    )
