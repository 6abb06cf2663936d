"""Sampling the stochastic dynamics of a PSO-MDP and running κ-step plans open loop.

The agent observes its state only at check-ins, ticks t = 0, κ, 2κ, … (Definition 1):
at a check-in in state s it commits to ``plans[s]`` and issues ``plans[s][t mod κ]`` at
every tick until the next check-in, whatever the state meanwhile. All randomness comes
from the ``numpy.random.Generator`` passed in, so a seeded generator reproduces a run.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass
from typing import Sequence

import numpy as np

from psomdp_core.model import PSOMDP


@dataclass(frozen=True)
class EpisodeResult:
    """One simulated episode.

    ``ticks`` actions were taken and the state was observed at ``checkins`` check-ins
    (ticks 0, κ, 2κ, … among them); ``discounted_return`` is Σ_t γ^t R(s_t, a_t) over those
    ticks (Eq. psomdp-discount, truncated) and ``reached`` says whether the episode ended
    by entering a goal state.
    """

    ticks: int
    checkins: int
    discounted_return: float
    reached: bool


class TransitionSampler:
    """Draws successors of many (state, action) pairs at once by inverse-CDF sampling of T."""

    def __init__(self, model: PSOMDP) -> None:
        stacked = model.stacked_transitions  # row a·S + s holds P(· | s, a)
        self.num_states = model.num_states
        self.num_actions = model.num_actions
        self._row_starts = stacked.indptr
        self._successors = stacked.indices
        self._cumulative = np.cumsum(stacked.data)

    def sample(self, states: np.ndarray, actions: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        """One successor of each (states[i], actions[i]), drawn from T(·, actions[i], states[i])."""
        states = _validated_indices(states, self.num_states, "state")
        actions = _validated_indices(actions, self.num_actions, "action")
        rows = actions * self.num_states + states
        first = self._row_starts[rows]
        last = self._row_starts[rows + 1] - 1
        before = np.where(first > 0, self._cumulative[first - 1], 0.0)
        thresholds = before + rng.random(rows.shape) * (self._cumulative[last] - before)
        positions = np.clip(np.searchsorted(self._cumulative, thresholds, side="right"), first, last)
        return self._successors[positions].astype(np.int64)


def sample_next_state(model: PSOMDP, state: int, action: int, rng: np.random.Generator) -> int:
    """A successor of ``state`` under ``action`` (build a TransitionSampler for many draws)."""
    return int(TransitionSampler(model).sample(np.array([state]), np.array([action]), rng)[0])


def step_reward(model: PSOMDP, state: int, action: int) -> float:
    """R(state, action)."""
    state = int(_validated_indices(np.array([state]), model.num_states, "state")[0])
    action = int(_validated_indices(np.array([action]), model.num_actions, "action")[0])
    return float(model.rewards[state, action])


def run_episode(
    model: PSOMDP,
    plans: np.ndarray,
    start_state: int,
    rng: np.random.Generator,
    max_ticks: int,
    goal_states: Sequence[int] = (),
) -> EpisodeResult:
    """Run ``plans`` (S, κ) from ``start_state`` for ``max_ticks`` ticks or until a goal is entered.

    Entering one of ``goal_states`` ends the episode (its later rewards are not counted);
    with no goal states every episode lasts ``max_ticks`` and its return estimates the value
    of the plans up to ``truncation_bound(model, max_ticks)``.
    """
    ticks, checkins, returns, reached = _simulate(model, plans, np.array([start_state]), rng, max_ticks, goal_states)
    return EpisodeResult(int(ticks[0]), int(checkins[0]), float(returns[0]), bool(reached[0]))


def monte_carlo_returns(
    model: PSOMDP,
    plans: np.ndarray,
    start_state: int,
    rng: np.random.Generator,
    episodes: int,
    max_ticks: int,
    goal_states: Sequence[int] = (),
) -> np.ndarray:
    """Discounted returns (episodes,) of independent episodes, simulated side by side (see run_episode)."""
    if isinstance(episodes, bool) or not isinstance(episodes, numbers.Integral) or episodes < 1:
        raise ValueError(f"episodes must be a positive integer, got {episodes!r}")
    start_states = np.full(int(episodes), start_state)
    return _simulate(model, plans, start_states, rng, max_ticks, goal_states)[2]


def truncation_bound(model: PSOMDP, max_ticks: int) -> float:
    """How far a return truncated after ``max_ticks`` ticks can lie from the infinite sum: γ^T·max|R|/(1−γ)."""
    return float(model.discount**max_ticks * np.abs(model.rewards).max() / (1.0 - model.discount))


def _simulate(
    model: PSOMDP,
    plans: np.ndarray,
    start_states: np.ndarray,
    rng: np.random.Generator,
    max_ticks: int,
    goal_states: Sequence[int],
) -> tuple:
    """(ticks, checkins, discounted returns, reached) of one episode per start state."""
    plans = _validated_plans(model, plans)
    states = _validated_indices(start_states, model.num_states, "start_state")
    if isinstance(max_ticks, bool) or not isinstance(max_ticks, numbers.Integral) or max_ticks < 0:
        raise ValueError(f"max_ticks must be a non-negative integer, got {max_ticks!r}")
    is_goal = np.zeros(model.num_states, dtype=bool)
    is_goal[_validated_indices(np.asarray(goal_states, dtype=np.int64), model.num_states, "goal state")] = True
    sampler = TransitionSampler(model)
    count = states.size
    ticks = np.zeros(count, dtype=np.int64)
    checkins = np.zeros(count, dtype=np.int64)
    returns = np.zeros(count)
    reached = is_goal[states]
    checkin_states = states.copy()
    weight = 1.0
    for tick in range(max_ticks):
        running = np.flatnonzero(~reached)
        if running.size == 0:
            break
        offset = tick % model.kappa
        if offset == 0:
            checkin_states[running] = states[running]
            checkins[running] += 1
        actions = plans[checkin_states[running], offset]
        returns[running] += weight * model.rewards[states[running], actions]
        states[running] = sampler.sample(states[running], actions, rng)
        ticks[running] += 1
        reached[running] = is_goal[states[running]]
        weight *= model.discount
    return ticks, checkins, returns, reached


def _validated_plans(model: PSOMDP, plans: np.ndarray) -> np.ndarray:
    plans = np.asarray(plans)
    expected = (model.num_states, model.kappa)
    if plans.shape != expected or plans.dtype.kind not in "iu":
        raise ValueError(
            f"plans must be integer actions of shape (S, kappa) = {expected}, got {plans.dtype} array of shape {plans.shape}"
        )
    return _validated_indices(plans, model.num_actions, "plan action")


def _validated_indices(indices: np.ndarray, count: int, what: str) -> np.ndarray:
    """``indices`` as int64, or ValueError naming the first one outside [0, count)."""
    indices = np.asarray(indices)
    if indices.dtype.kind not in "iu":
        raise ValueError(f"{what} must be an integer index, got {indices.dtype} values")
    outside = (indices < 0) | (indices >= count)
    if outside.any():
        raise ValueError(f"{what} must lie in [0, {count}), got {int(indices[outside].flat[0])}")
    return indices.astype(np.int64)
