"""
The simulated world: sampling the dynamics of a PSO-MDP, episodes, Monte Carlo returns.

The agent observes its state only at check-ins, ticks t = 0, κ, 2κ, … (Definition 1):
at a check-in in state s it commits to ``plans[s]`` and issues ``plans[s][t mod κ]`` at
every tick until the next check-in, whatever the state meanwhile. All randomness comes
from the ``numpy.random.Generator`` passed in, so a seeded generator reproduces a run.

One return everywhere (:class:`EpisodeResult`): Σ_t γ^t R(s_t, a_t) over the ticks taken
(the discounted criterion of Section II, Eq. (1)), plus, when the episode ends by
entering a goal that is absorbing with the same reward r for every action, the exact rest
of the infinite sum, γ^t·r/(1 − γ) (:func:`absorbing_values`). Its expectation is then the
value of the plans with no truncation bias; an episode cut off at ``max_ticks`` is
truncated, by at most :func:`truncation_bound`.

* :func:`run_episode` / :func:`monte_carlo_returns` run plans open loop, vectorised over
  episodes;
* :class:`SimulatedWorld` is the same world one commanded action at a time, as the
  satellite node runs it: a check-in every κ applied actions, episodes one after another.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Optional, Sequence

import numpy as np
from psomdp_core.model import PSOMDP
from psomdp_core.validation import validated_count, validated_indices, validated_plans


@dataclass(frozen=True)
class EpisodeResult:
    """
    One simulated episode.

    ``ticks`` actions were taken and the state was observed at ``checkins`` check-ins
    (ticks 0, κ, 2κ, … among them); ``discounted_return`` is Σ_t γ^t R(s_t, a_t) over those
    ticks plus the exact absorbing-goal tail (see the module docstring) and ``reached``
    says whether the episode ended by entering a goal state.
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

    def sample(
        self, states: np.ndarray, actions: np.ndarray, rng: np.random.Generator
    ) -> np.ndarray:
        """Draw one successor of each (states[i], actions[i]) from T(·, actions[i], states[i])."""
        states = validated_indices(states, self.num_states, 'state')
        actions = validated_indices(actions, self.num_actions, 'action')
        rows = actions * self.num_states + states
        first = self._row_starts[rows]
        last = self._row_starts[rows + 1] - 1
        before = np.where(first > 0, self._cumulative[first - 1], 0.0)
        thresholds = before + rng.random(rows.shape) * (self._cumulative[last] - before)
        positions = np.clip(
            np.searchsorted(self._cumulative, thresholds, side='right'), first, last
        )
        return self._successors[positions].astype(np.int64)

    def sample_one(self, state: int, action: int, rng: np.random.Generator) -> int:
        """
        Return what :meth:`sample` draws for one pair (the same number from ``rng``), faster.

        ``state`` and ``action`` must be valid indices (the caller has checked them).
        """
        row = action * self.num_states + state
        first, last = int(self._row_starts[row]), int(self._row_starts[row + 1]) - 1
        before = float(self._cumulative[first - 1]) if first > 0 else 0.0
        threshold = before + rng.random() * (float(self._cumulative[last]) - before)
        position = first + int(
            np.searchsorted(self._cumulative[first: last + 1], threshold, side='right')
        )
        return int(self._successors[min(position, last)])


def sample_next_state(model: PSOMDP, state: int, action: int, rng: np.random.Generator) -> int:
    """
    Return a successor of ``state`` under ``action``.

    For many draws, build a TransitionSampler instead.
    """
    return int(TransitionSampler(model).sample(np.array([state]), np.array([action]), rng)[0])


def step_reward(model: PSOMDP, state: int, action: int) -> float:
    """Return R(state, action)."""
    state = int(validated_indices(np.array([state]), model.num_states, 'state')[0])
    action = int(validated_indices(np.array([action]), model.num_actions, 'action')[0])
    return float(model.rewards[state, action])


def run_episode(
    model: PSOMDP,
    plans: np.ndarray,
    start_state: int,
    rng: np.random.Generator,
    max_ticks: int,
    goal_states: Sequence[int] = (),
) -> EpisodeResult:
    """
    Run ``plans`` (S, κ) from ``start_state`` for ``max_ticks`` ticks or until a goal is entered.

    Entering one of ``goal_states`` ends the episode; its return then includes the exact
    tail of an absorbing goal (module docstring). With no goal states every episode lasts
    ``max_ticks`` and its return estimates the value of the plans up to
    ``truncation_bound(model, max_ticks)``.
    """
    ticks, checkins, returns, reached = _simulate(
        model, plans, np.array([start_state]), rng, max_ticks, goal_states
    )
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
    """
    Return the discounted returns (episodes,) of independent episodes, simulated side by side.

    Each episode is one :func:`run_episode` of ``plans`` from ``start_state``.
    """
    start_states = np.full(validated_count('episodes', episodes), start_state)
    return _simulate(model, plans, start_states, rng, max_ticks, goal_states)[2]


def truncation_bound(model: PSOMDP, max_ticks: int) -> float:
    """
    Return how far a return truncated after ``max_ticks`` ticks can lie from the infinite sum.

    That is ``γ^T·max|R|/(1−γ)`` for T = ``max_ticks``.
    """
    return float(model.discount**max_ticks * np.abs(model.rewards).max() / (1.0 - model.discount))


def _simulate(
    model: PSOMDP,
    plans: np.ndarray,
    start_states: np.ndarray,
    rng: np.random.Generator,
    max_ticks: int,
    goal_states: Sequence[int],
) -> tuple:
    """Return (ticks, checkins, discounted returns, reached) of one episode per start state."""
    plans = validated_plans(plans, model.num_states, model.kappa, model.num_actions)
    states = validated_indices(start_states, model.num_states, 'start_state')
    max_ticks = validated_count('max_ticks', max_ticks, minimum=0)
    is_goal = np.zeros(model.num_states, dtype=bool)
    is_goal[validated_indices(goal_states, model.num_states, 'goal state')] = True
    sampler = TransitionSampler(model)
    tails = absorbing_values(model)
    count = states.size
    ticks = np.zeros(count, dtype=np.int64)
    checkins = np.zeros(count, dtype=np.int64)
    returns = np.zeros(count)
    reached = is_goal[states]
    returns[reached] = np.nan_to_num(tails[states[reached]])  # started in a goal: its rest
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
        weight *= model.discount
        entered = running[is_goal[states[running]]]
        reached[entered] = True
        returns[entered] += weight * np.nan_to_num(tails[states[entered]])
    return ticks, checkins, returns, reached


def absorbing_values(model: PSOMDP) -> np.ndarray:
    """Return, per state, r/(1−γ) if every action keeps it in place with reward r, else NaN."""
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
    """
    What one applied action led to.

    ``episode`` is the index of the episode the action was applied in. At a pass,
    ``checkin_state`` is the state checked in and ``checkin_phase`` the phase of the pass
    (both None between passes); ``finished`` is the episode's result when the action ended
    it, and ``new_episode`` is true when the pass started the next episode.
    """

    episode: int
    checkin_state: Optional[int] = None
    checkin_phase: Optional[int] = None
    finished: Optional[EpisodeResult] = None
    new_episode: bool = False


@dataclass
class SimulatedWorld:
    """
    The true state of the rover under the model's stochastic dynamics, with passes on schedule.

    A pass checks the rover in: g_i ticks after a pass of phase i comes one of phase i + 1
    mod m (every κ ticks for a periodic model); a satellite link that misses it takes the
    episode's check-in back (:meth:`retract_checkin`). An episode starts in ``start_state`` with a
    check-in and ends when the rover enters one of ``goal_states`` or after ``max_ticks``
    ticks; its return is the module's one return. The world keeps running afterwards; with
    ``episodes`` > 1 (0: no limit) the next episode starts at the next pass of phase 0, back in
    ``start_state``, like the first (a pass of another phase starts none: an episode started
    there would be worth that phase's value, not phase 0's U*(start)). All randomness comes
    from ``rng``.

    ``state`` is the true state, ``ticks_since_pass`` the ticks since the last pass,
    ``pass_phase`` its phase, ``total_ticks`` the actions applied, ``checkins_published`` the
    passes so far (the first one, at tick 0, included). Episodes are numbered from
    ``first_episode`` (a world that goes on from another numbers on from its episodes).
    """

    model: PSOMDP
    start_state: int
    goal_states: Sequence[int]
    rng: np.random.Generator
    max_ticks: int
    episodes: int = 1
    first_episode: int = 0
    state: int = field(init=False)
    ticks_since_pass: int = field(init=False, default=0)
    pass_phase: int = field(init=False, default=0)
    total_ticks: int = field(init=False, default=0)
    checkins_published: int = field(init=False, default=1)
    finished_episodes: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        validated_count('max_ticks', self.max_ticks)
        validated_count('episodes', self.episodes, minimum=0)
        self.start_state = int(
            validated_indices(np.array([self.start_state]), self.model.num_states, 'start_state')[
                0
            ]
        )
        self._sampler = TransitionSampler(self.model)
        self._is_goal = np.zeros(self.model.num_states, dtype=bool)
        goals = validated_indices(self.goal_states, self.model.num_states, 'goal state')
        self._is_goal[goals] = True
        self._tails = absorbing_values(self.model)
        self.state = self.start_state
        self._episode = _Episode(index=validated_count('first_episode', self.first_episode, 0))
        self._pass_counted = True  # the last pass's check-in is counted (none taken back)

    @property
    def schedule(self) -> tuple:
        """Return the gaps between passes, in ticks."""
        return self.model.schedule

    @property
    def episode_index(self) -> int:
        return self._episode.index

    @property
    def discounted_return(self) -> float:
        """Return the current episode's discounted return so far (final once it has ended)."""
        return self._episode.discounted_return

    @property
    def goal_reached(self) -> bool:
        return self._episode.reached

    def apply(self, action: int) -> WorldStep:
        """
        Apply one commanded action.

        Sample the next state, account the reward, check in at the passes of the schedule, and
        return what the action led to. An action outside [0, A) raises ValueError.
        """
        action = int(validated_indices(np.array([action]), self.model.num_actions, 'action')[0])
        episode = self._episode
        finished = None
        if not episode.ended:
            reward = self.model.rewards[self.state, action]
            episode.discounted_return += self.model.discount**episode.ticks * reward
        self.state = self._sampler.sample_one(self.state, int(action), self.rng)
        self.total_ticks += 1
        self.ticks_since_pass += 1
        if not episode.ended:
            finished = self._account_tick(episode)
        if self.ticks_since_pass < self.schedule[self.pass_phase]:
            return WorldStep(episode.index, finished=finished)
        self.ticks_since_pass = 0
        self.pass_phase = (self.pass_phase + 1) % len(self.schedule)
        self.checkins_published += 1
        new_episode = (
            episode.ended
            and self.pass_phase == 0
            and (self.episodes == 0 or self.finished_episodes < self.episodes)
        )
        self._pass_counted = True
        if new_episode:
            self.state = int(self.start_state)
            self._episode = _Episode(index=episode.index + 1)
        elif not episode.ended:
            episode.checkins += 1
        return WorldStep(
            episode.index,
            checkin_state=self.state,
            checkin_phase=self.pass_phase,
            finished=finished,
            new_episode=new_episode,
        )

    def reanchor(self) -> int:
        """
        Restart the schedule now, at phase 0 (an extra check-in for a rover that asks).

        Return the state observed. Right after a pass (no tick since) the observation is that
        pass's, and is not counted again — unless its check-in was taken back
        (:meth:`retract_checkin`: missed, or held back and dropped).
        """
        counted = self.ticks_since_pass == 0 and self._pass_counted
        self.ticks_since_pass = 0
        self.pass_phase = 0
        if counted:
            return self.state
        self.checkins_published += 1
        if not self._episode.ended:
            self._episode.checkins += 1
        return self.state

    def retract_checkin(self, episode: int) -> None:
        """
        Take back a check-in counted at a pass of episode ``episode``: it never reached the rover.

        A satellite link calls it for a pass it missed, or whose check-in it held back and then
        dropped. An episode that has ended keeps its count (its result is out).
        """
        if self._episode.index == episode and not self._episode.ended:
            self._episode.checkins -= 1
            # Right after a pass, what is taken back is that pass's check-in: a missed one, or
            # one held back (every pass is then), and a request answered now counts its own.
            self._pass_counted = self._pass_counted and self.ticks_since_pass > 0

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
