"""
Planning from a belief: the best open-loop sequence for a distribution over states.

Between check-ins the rover knows only its belief b over states. With L ticks to go until
the next check-in, whose values are V, the best it can do is the sequence

``max_{σ ∈ A^L} Σ_s b(s) [R^{L,γ}(s, σ) + γ^L Σ_{s'} T^L(s', σ, s) V(s')]``

— the right-hand side of Eq. (4) (with V for U* and L for κ) averaged over b; from a
point mass it is the unannounced-bonus value of Eq. (6). It is what the rover plans when a
pass is missed (the belief it already tracks instead of the dilatory no-ops of Section IV-A)
and after a late check-in.

:func:`best_sequence_for_belief` finds it exactly by the prefix search of Algorithm 1 over
the single start row b, level by level, with a bound at every prefix length:

* upper bound of a prefix p of length τ: an announced extra check-in right after it
  (Lemma 2, Eq. (8)) and the open-loop check-in bounds of
  :mod:`psomdp_core.solvers.tail_bounds`, ``R^τ(b, p) + γ^τ Σ T^τ(s', p, b) W̄_{L−τ}(s')``,
  exact for the last ``lookahead`` levels;
* lower bound: p followed by the rest of a *dive* sequence, the sequence that picks at
  every step the action of the best upper bound (Eq. (20) with that suffix, Theorem 6
  [thm:lb:ext]). The row with the best lower bound, the witness, is never pruned.

Rows whose upper bound is not above the best lower bound by more than the round-off are
pruned; once at most ``lookahead`` steps remain and the survivors have few enough
completions, every completion is scored exactly with the backup tables ``G_m`` the bounds
are made of (as :class:`~psomdp_core.solvers.prefix_search.PrefixSearch` does).

The search runs on the states the belief can reach in L steps only
(:func:`reachable_region`): a belief τ steps on lives on the states reachable in τ steps, so
the work does not grow with |S| — 100 × 100 grid cells cost what the neighbourhood of the
belief costs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import List, Tuple

import numpy as np
from psomdp_core.model import PSOMDP
from psomdp_core.solvers.composition import backups_by_length, expand_rows
from psomdp_core.solvers.iteration import ROUNDING
from psomdp_core.solvers.operators import belief_operators, Beliefs
from psomdp_core.solvers.prefix_search import ENUMERATION_LIMIT
from psomdp_core.solvers.sequences import check_codable, decode_sequences
from psomdp_core.solvers.tail_bounds import tail_upper_bounds
from psomdp_core.validation import shown, validated_count, validated_values
import scipy.sparse as sp

BELIEF_TOLERANCE = 1e-6
"""How far a belief's total may lie from 1 (beliefs propagated over many ticks drift by
round-off, far less than this)."""
LOOKAHEAD = 3
"""The longest open-loop chunk of the check-in bounds. A single start row makes the bound tables
the main cost, so the best value is shorter than branch and bound's: measured at L = 6 and 8
from a belief after one period, 2 and 3 take 6–10 ms on rover_6x11 and 4 takes 40–67 ms; on a
100 × 100 grid at L = 8 from beliefs over the cells reachable in 8 steps, 3 takes 23–41 ms,
2 takes 55–84 ms and 4 27–42 ms."""


@dataclass(frozen=True, eq=False)
class BeliefSequence:
    """
    The best sequence for a belief.

    ``actions`` (L,) are its action indices and ``value`` its expected value under the belief
    (the objective of :func:`best_sequence_for_belief`); ``scored`` counts the prefixes and
    completions the search bounded or scored (at most about ``|A|^L``; far fewer where it
    prunes).
    """

    actions: np.ndarray
    value: float
    scored: int


def best_sequence_for_belief(
    model: PSOMDP,
    belief: np.ndarray,
    length: int,
    terminal_values: np.ndarray,
    lookahead: int = LOOKAHEAD,
) -> BeliefSequence:
    """
    Return the sequence σ of ``length`` actions that maximises the value of belief ``belief``.

    The value is ``Σ_s b(s) [R^{L,γ}(s, σ) + γ^L Σ_{s'} T^L(s', σ, s) V(s')]`` with V =
    ``terminal_values`` (S,) (module docstring); the result is exact up to the round-off of
    computing it (64 ulps of the largest magnitude involved). ``belief`` is a distribution
    over the model's states (S,); a bad argument raises ValueError naming it.
    """
    belief = validated_belief(belief, model.num_states)
    length = validated_count('length', length)
    lookahead = validated_count('lookahead', lookahead)
    check_codable(model.num_actions, length)
    terminal_values = validated_values(terminal_values, model.num_states, 'terminal_values')
    states, region = reachable_region(model, np.flatnonzero(belief), length)
    search = _BeliefSearch(region, belief[states], terminal_values[states], length, lookahead)
    return search.run()


def validated_belief(belief: object, num_states: int) -> np.ndarray:
    """Return ``belief`` as (S,) floats; raise ValueError unless it is a distribution."""
    belief = np.asarray(belief, dtype=np.float64)
    if belief.shape != (num_states,):
        raise ValueError(
            f'belief must hold one probability per state ({num_states}), got shape {belief.shape}'
        )
    bad = np.flatnonzero(~np.isfinite(belief) | (belief < 0))
    if bad.size:
        raise ValueError(
            f'belief must be non-negative and finite, got {shown(belief[bad[0]])} at state '
            f'{int(bad[0])}'
        )
    if abs(belief.sum() - 1.0) > BELIEF_TOLERANCE:
        raise ValueError(f'belief must sum to 1, got {shown(belief.sum())}')
    return belief


def reachable_region(model: PSOMDP, support: np.ndarray, steps: int) -> Tuple[np.ndarray, PSOMDP]:
    """
    Return the states reachable from ``support`` in at most ``steps`` steps and the model on them.

    In the restricted model the states first reached at step ``steps`` keep still under every
    action (their own successors lie outside). Nothing else changes, so for every τ ≤ ``steps``
    and every sequence the belief τ steps on, and every value of the last ``steps − τ`` steps at
    the states it covers, are the full model's: a search from a belief on ``support`` is exact on
    it. When every state is reachable, the model returned is the model itself.
    """
    stacked = model.stacked_transitions  # row a·S + s holds P(· | s, a)
    num_states, num_actions = model.num_states, model.num_actions
    distance = np.full(num_states, steps + 1)
    distance[support] = 0
    frontier = np.asarray(support, dtype=np.int64)
    for step in range(1, steps + 1):
        rows = (np.arange(num_actions)[:, None] * num_states + frontier[None, :]).ravel()
        successors = np.unique(stacked[rows].indices)
        frontier = successors[distance[successors] > step]
        if frontier.size == 0:
            break
        distance[frontier] = step
    states = np.flatnonzero(distance <= steps)
    if states.size == num_states:
        return states, model
    inner = (distance[states] < steps).astype(np.float64)
    keep, still = sp.diags(inner), sp.diags(1.0 - inner)
    transitions = [keep @ matrix[states][:, states] + still for matrix in model.transitions]
    region = PSOMDP(
        transitions,
        model.rewards[states],
        discount=model.discount,
        schedule=model.schedule,
        noop=model.noop,
    )
    return states, region


class _BeliefSearch:
    """
    The prefix search of one belief row over ``length`` steps, on ``model`` (module docstring).

    ``completions[m]`` (S, A^m) are the backups ``G_m`` of V for m ≤ ``lookahead``,
    ``checkin_bounds[m]`` the check-in bound on m remaining steps, ``dive`` the dive sequence
    and ``dive_suffixes[m]`` (S,) the value of its last m actions, then V.
    """

    def __init__(
        self,
        model: PSOMDP,
        belief: np.ndarray,
        values: np.ndarray,
        length: int,
        lookahead: int,
    ) -> None:
        self.model, self.length = model, length
        self.operators = belief_operators(model)
        self.root = self.operators.belief_rows(belief[None, :])
        tabulated = list(backups_by_length(model, min(lookahead, length), values))
        self.completions = [values.reshape(-1, 1), *tabulated]
        horizon = length - 1
        exact = [table.max(axis=1) for table in self.completions[1: min(lookahead, horizon) + 1]]
        self.checkin_bounds = tail_upper_bounds(model, values, horizon, lookahead, exact)
        magnitude = np.max(np.abs(values)) + length * np.max(np.abs(model.rewards)) + 1.0
        self.slack = ROUNDING * float(magnitude)
        self.dive = self._dive()
        self.dive_suffixes = self._suffix_values(self.dive, values)

    def _dive(self) -> np.ndarray:
        """Return the sequence that takes, at every step, the action of the best upper bound."""
        beliefs, rewards = self.root, np.zeros(1)
        actions = np.empty(self.length, dtype=np.int64)
        for depth in range(self.length):
            children, child_rewards = expand_rows(self.model, beliefs, rewards, depth)
            upper = self._upper(children, child_rewards, depth + 1)
            actions[depth] = int(np.argmax(upper))
            beliefs = self.operators.select(children, [actions[depth]])
            rewards = child_rewards[[actions[depth]]]
        return actions

    def _suffix_values(self, sequence: np.ndarray, values: np.ndarray) -> List[np.ndarray]:
        """Return, per m = 0 … L − 1, each state's value of the last m actions of ``sequence``."""
        model = self.model
        suffixes = [values]
        for remaining in range(1, self.length):
            action = int(sequence[self.length - remaining])
            expected = self.operators.action_successor_values(action, suffixes[-1])
            suffixes.append(model.rewards[:, action] + model.discount * expected)
        return suffixes

    def _upper(self, beliefs: Beliefs, rewards: np.ndarray, depth: int) -> np.ndarray:
        """
        Return the upper bounds of rows of prefix length ``depth``.

        Each is the value of an extra check-in right after the row's prefix.
        """
        bounds = self.checkin_bounds[self.length - depth]
        return rewards + self.model.discount**depth * self.operators.expected(beliefs, bounds)

    def _enumerable(self, depth: int, rows: int) -> bool:
        """Return whether the completions of ``rows`` rows of length ``depth`` are all scored."""
        remaining = self.length - depth
        return remaining < len(self.completions) and (
            remaining == 1 or rows * self.model.num_actions**remaining <= ENUMERATION_LIMIT
        )

    def run(self) -> BeliefSequence:
        """Search level by level, score the completions of the survivors, return the best."""
        model, operators = self.model, self.operators
        codes, beliefs, rewards = np.zeros(1, dtype=np.int64), self.root, np.zeros(1)
        depth, scored = 0, 0
        while not self._enumerable(depth, codes.shape[0]):
            beliefs, rewards = expand_rows(model, beliefs, rewards, depth)
            codes = (codes[:, None] * model.num_actions + np.arange(model.num_actions)).ravel()
            depth += 1
            scored += codes.shape[0]
            upper = self._upper(beliefs, rewards, depth)
            suffix = self.dive_suffixes[self.length - depth]
            lower = rewards + model.discount**depth * operators.expected(beliefs, suffix)
            witness = int(np.argmax(lower))
            keep = upper - lower[witness] > self.slack
            keep[witness] = True
            codes, rewards = codes[keep], rewards[keep]
            beliefs = operators.select(beliefs, keep)
        remaining = self.length - depth
        completion_values = operators.expected(beliefs, self.completions[remaining])
        scores = rewards[:, None] + model.discount**depth * completion_values
        row, column = np.unravel_index(int(np.argmax(scores)), scores.shape)
        code = codes[row] * model.num_actions**remaining + column
        return BeliefSequence(
            actions=decode_sequences(np.array([code]), self.length, model.num_actions)[0],
            value=float(scores[row, column]),
            scored=scored + int(scores.size),
        )
