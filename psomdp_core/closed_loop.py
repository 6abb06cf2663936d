"""The two ends of the check-in loop, without ROS: what the rover and the satellite compute.

Time is counted in ticks, one action each. The satellite observes the rover at ticks
0, κ, 2κ, … (Definition 1); the rover commits to ``π(cell)`` at each check-in and issues
one action per tick.

* :class:`RoverExecutive` — the rover: plan lookup at a check-in, the action of each tick,
  the belief over states propagated with T through the executed actions. When the next
  check-in is due but has not arrived (a late or missed pass) it issues the no-op — the
  dilatory behaviour of Section V — and counts the tick. A late check-in is attributed to
  the tick it was due, ``κ·⌊ticks/κ⌋``, and the plan it starts runs until the tick after
  that, so every action the rover issued between the observation and its receipt is a
  no-op and the observed cell is still the rover's cell.
* :class:`SimulatedWorld` — the satellite's world: the true state, sampled with T; a
  check-in every κ applied actions; the discounted return Σ γ^t R(s_t, a_t) of each
  episode. Entering a goal ends an episode; when the goal is absorbing with the same
  reward r for every action, the rest of the infinite sum is exactly γ^t·r/(1−γ) and is
  added, so the expected return equals U*(start) with no truncation bias.
"""

from __future__ import annotations

import numbers
from dataclasses import dataclass, field
from typing import List, Optional, Sequence

import numpy as np

from psomdp_core.model import PSOMDP
from psomdp_core.simulation import EpisodeResult, TransitionSampler


@dataclass(frozen=True)
class CheckIn:
    """A check-in the rover accepted: the tick it was due, how late it arrived, the plan it starts."""

    tick: int
    lateness: int
    state: int
    plan: np.ndarray


@dataclass(frozen=True)
class TickAction:
    """The action the rover issues at one tick; ``dilatory`` when it is a no-op waiting for a check-in."""

    tick: int
    action: int
    dilatory: bool


class RoverExecutive:
    """Executes κ-step plans between check-ins and tracks the belief over states.

    ``plans[s]`` (S, κ) is the plan to start after a check-in in state s; ``noop`` the action
    that keeps the rover in place. Ticks are counted from the first check-in.
    """

    def __init__(self, model: PSOMDP, plans: np.ndarray, noop: int) -> None:
        plans = np.asarray(plans)
        if plans.ndim != 2 or plans.shape[0] != model.num_states or plans.dtype.kind not in "iu":
            raise ValueError(f"plans must be integer actions of shape (S, kappa) with S = {model.num_states}")
        if not 0 <= noop < model.num_actions:
            raise ValueError(f"noop must be an action in [0, {model.num_actions}), got {noop!r}")
        self.model = model
        self.plans = plans.astype(np.int64)
        self.kappa = int(plans.shape[1])
        self.noop = int(noop)
        self.ticks = 0
        self.checkins = 0
        self.dilatory_ticks = 0
        self.checkin_tick: Optional[int] = None
        self.belief: Optional[np.ndarray] = None
        self.plan: Optional[np.ndarray] = None
        self._plan_start = 0
        self._executed: List[int] = []  # actions issued since checkin_tick

    @property
    def started(self) -> bool:
        """Whether a first check-in has arrived."""
        return self.checkin_tick is not None

    def check_in(self, state: int) -> Optional[CheckIn]:
        """Accept a check-in in ``state``; None when it repeats the check-in already accepted for this tick."""
        if not 0 <= state < self.model.num_states:
            raise ValueError(f"state must lie in [0, {self.model.num_states}), got {state!r}")
        due = self.kappa * (self.ticks // self.kappa)
        if self.checkin_tick is not None and due <= self.checkin_tick:
            return None
        late_actions = self._executed[due - self.checkin_tick:] if self.checkin_tick is not None else []
        belief = np.zeros(self.model.num_states)
        belief[state] = 1.0
        for action in late_actions:
            belief = self._step(belief, action)
        self.belief = belief
        self.checkin_tick = due
        self._executed = list(late_actions)
        self.plan = self.plans[state]
        self._plan_start = self.ticks
        self.checkins += 1
        return CheckIn(tick=due, lateness=self.ticks - due, state=int(state), plan=self.plan)

    def next_action(self) -> Optional[TickAction]:
        """The action of the current tick (None before the first check-in); advances the belief."""
        if self.checkin_tick is None:
            return None
        dilatory = self.ticks >= self.checkin_tick + self.kappa
        if dilatory:
            action = self.noop
            self.dilatory_ticks += 1
        else:
            action = int(self.plan[self.ticks - self._plan_start])
        self.belief = self._step(self.belief, action)
        self._executed.append(action)
        issued = TickAction(tick=self.ticks, action=action, dilatory=dilatory)
        self.ticks += 1
        return issued

    def _step(self, belief: np.ndarray, action: int) -> np.ndarray:
        return self.model.transitions[action].T @ belief


def absorbing_values(model: PSOMDP) -> np.ndarray:
    """Per state, r/(1−γ) when every action keeps it in place with reward r, else NaN."""
    values = np.full(model.num_states, np.nan)
    rewards = model.rewards
    absorbing = np.all(rewards == rewards[:, :1], axis=1)
    for matrix in model.transitions:
        absorbing &= np.isclose(matrix.diagonal(), 1.0, rtol=0.0, atol=1e-12)
    values[absorbing] = rewards[absorbing, 0] / (1.0 - model.discount)
    return values


@dataclass
class _Episode:
    index: int
    ticks: int = 0
    checkins: int = 1
    discounted_return: float = 0.0
    reached: bool = False
    ended: bool = False

    def result(self) -> EpisodeResult:
        return EpisodeResult(self.ticks, self.checkins, self.discounted_return, self.reached)


@dataclass(frozen=True)
class WorldStep:
    """What one applied action led to: a check-in (its state) and/or the end of episode ``episode``."""

    episode: int
    checkin_state: Optional[int] = None
    finished: Optional[EpisodeResult] = None
    new_episode: bool = False


@dataclass
class SimulatedWorld:
    """The true state of the rover under the model's stochastic dynamics, checked in every κ ticks.

    An episode starts in ``start_state`` with a check-in and ends when the rover enters one
    of ``goal_states`` or after ``max_ticks`` ticks. The world keeps running afterwards; with
    ``episodes`` > 1 (0: no limit) the next episode starts at the next check-in, back in
    ``start_state``. All randomness comes from ``rng``.

    ``state`` is the true state, ``phase`` the ticks since the last check-in,
    ``total_ticks`` the actions applied, ``checkins_published`` the check-ins so far (the
    first one, at tick 0, included).
    """

    model: PSOMDP
    start_state: int
    goal_states: Sequence[int]
    rng: np.random.Generator
    max_ticks: int
    episodes: int = 1
    state: int = field(init=False)
    phase: int = field(init=False, default=0)
    total_ticks: int = field(init=False, default=0)
    checkins_published: int = field(init=False, default=1)
    finished_episodes: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        for name, value, low in (("max_ticks", self.max_ticks, 1), ("episodes", self.episodes, 0)):
            if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < low:
                raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
        if not 0 <= self.start_state < self.model.num_states:
            raise ValueError(f"start_state must lie in [0, {self.model.num_states}), got {self.start_state!r}")
        self._sampler = TransitionSampler(self.model)
        self._is_goal = np.zeros(self.model.num_states, dtype=bool)
        self._is_goal[np.asarray(self.goal_states, dtype=np.int64)] = True
        self._tails = absorbing_values(self.model)
        self.state = int(self.start_state)
        self._episode = _Episode(index=0)

    @property
    def kappa(self) -> int:
        return self.model.kappa

    @property
    def episode_index(self) -> int:
        return self._episode.index

    @property
    def discounted_return(self) -> float:
        """The current episode's discounted return so far (final once it has ended)."""
        return self._episode.discounted_return

    @property
    def goal_reached(self) -> bool:
        return self._episode.reached

    def apply(self, action: int) -> WorldStep:
        """Apply one commanded action: sample the next state, account reward, check in every κ ticks."""
        if not 0 <= action < self.model.num_actions:
            raise ValueError(f"action must lie in [0, {self.model.num_actions}), got {action!r}")
        episode = self._episode
        finished = None
        if not episode.ended:
            reward = self.model.rewards[self.state, action]
            episode.discounted_return += self.model.discount**episode.ticks * reward
        self.state = int(self._sampler.sample(np.array([self.state]), np.array([action]), self.rng)[0])
        self.total_ticks += 1
        self.phase += 1
        if not episode.ended:
            finished = self._account_tick(episode)
        if self.phase < self.kappa:
            return WorldStep(episode.index, finished=finished)
        self.phase = 0
        self.checkins_published += 1
        new_episode = episode.ended and (self.episodes == 0 or self.finished_episodes < self.episodes)
        if new_episode:
            self.state = int(self.start_state)
            self._episode = _Episode(index=episode.index + 1)
        elif not episode.ended:
            episode.checkins += 1
        return WorldStep(episode.index, checkin_state=self.state, finished=finished, new_episode=new_episode)

    def reanchor(self) -> int:
        """Restart the check-in schedule now (the rover left; a new one needs a check-in): the state."""
        self.phase = 0
        self.checkins_published += 1
        if not self._episode.ended:
            self._episode.checkins += 1
        return self.state

    def _account_tick(self, episode: _Episode) -> Optional[EpisodeResult]:
        episode.ticks += 1
        if self._is_goal[self.state]:
            episode.reached = True
            tail = self._tails[self.state]
            if np.isfinite(tail):
                episode.discounted_return += self.model.discount**episode.ticks * tail
        elif episode.ticks < self.max_ticks:
            return None
        episode.ended = True
        self.finished_episodes += 1
        return episode.result()
