"""
The first plans of branch and bound: a rollout from the fully observable values.

The fully observable MDP is the loosest check-in relaxation, Eq. (19) with ℓ = 1
(Section III-D). The seeding is only a heuristic: the solve is exact whatever the first plans
are; they decide how many policy-iteration rounds (searches) are needed.
"""

from __future__ import annotations

import numpy as np

from psomdp_core.model import PSOMDP
from psomdp_core.solvers.composed_plans import ComposedPlans
from psomdp_core.solvers.composition import backup_all_sequences, compose_rows
from psomdp_core.solvers.iteration import switching_slack
from psomdp_core.solvers.operators import belief_operators
from psomdp_core.solvers.sequence_mdp import AtomicActions, ChosenCandidates, PhaseFamilies
from psomdp_core.solvers.sequences import decode_sequences
from psomdp_core.solvers.tail_bounds import tail_upper_bounds

SEED_ROUNDS = 1
"""The rollout-improvement rounds of :func:`seed_plans` (of 1, 3 and 10 measured, 1 is fastest on
the 20×20 and 50×50 maps and the 6×11 one; more rounds save at most one search)."""
SEED_ROUND_STATES = 1024
"""Models with fewer states skip those rounds: measured at κ = 8, a round costs 18% on the
56-state map and 12% on a 783-state grid (no search saved) and saves 20% on a 2109-state grid
and 55% on an 8469-state one (one search saved)."""
STABLE_SWEEPS = 10
"""The number of sweeps without a change of the greedy policy that ends the value iteration of
:func:`fully_observable_values`."""


def seed_plans(model: PSOMDP, lookahead: int, margin: float) -> ComposedPlans:
    """
    Return the first plans of every phase, with their compositions.

    They start as the :func:`rollout_plans` from the fully observable values, then run policy
    iteration whose improvement step is a rollout from the current values — a (phase, state)
    switches to its rollout plan where that plan's Q-value beats its value by more than the
    :func:`~psomdp_core.solvers.iteration.switching_slack` of ``margin`` — for
    ``SEED_ROUNDS`` rounds on models of at least ``SEED_ROUND_STATES`` states.

    A rollout costs about one level of a search, so the searches start from plans that
    are much closer to optimal and fewer of them are needed (4 instead of 6 on a 50×50 map
    at κ = 6).
    """
    operators = belief_operators(model)
    states, schedule = np.arange(model.num_states), model.schedule
    fully_observable = fully_observable_values(model)
    seeded = ComposedPlans(
        model,
        [rollout_plans(model, fully_observable, min(lookahead, gap), gap) for gap in schedule],
    )
    for _ in range(SEED_ROUNDS if model.num_states >= SEED_ROUND_STATES else 0):
        values = seeded.evaluate()
        slack = switching_slack(margin, values)
        switched = False
        for phase, gap in enumerate(schedule):
            terminal_values = values[(phase + 1) % len(schedule)]
            candidates = rollout_plans(model, terminal_values, min(lookahead, gap), gap)
            candidate_beliefs, candidate_rewards = compose_rows(model, states, candidates)
            expected = operators.expected(candidate_beliefs, terminal_values)
            period_discount = seeded.step_discounts[phase]
            q_values = candidate_rewards + period_discount * expected
            better = q_values > values[phase] + slack
            if not better.any():
                continue
            switched = True
            seeded.plans[phase][better] = candidates[better]
            seeded.rewards[phase][better] = candidate_rewards[better]
            seeded.beliefs[phase] = operators.replaced(
                seeded.beliefs[phase],
                np.flatnonzero(better),
                operators.select(candidate_beliefs, better),
            )
        if not switched:
            break
    return seeded


def fully_observable_values(model: PSOMDP) -> np.ndarray:
    """
    Return U* of the fully observable MDP (a check-in after every step, Eq. (19) with ℓ = 1).

    It is solved exactly by policy iteration from the greedy policy of value-iteration sweeps: at
    least ⌈1/(1 − γ)⌉, then until the greedy policy has not changed for ``STABLE_SWEEPS`` sweeps
    (at most ten times as many). The sweeps save most of the rounds: 12 → 1 on a 20×20 map, 53 → 1
    on a 50×50 one (10 ms → 1.7 ms and 130 ms → 16 ms).

    It is only a heuristic: it seeds the first plans (:func:`rollout_plans`); the solve is
    exact whatever it returns.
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
    current = ChosenCandidates(PhaseFamilies([fully_observable]), [greedy])
    return current.policy_iteration(tolerance=1e-6).values[0]


def rollout_plans(
    model: PSOMDP, terminal_values: np.ndarray, lookahead: int, length: int
) -> np.ndarray:
    """
    Return a plan of ``length`` actions per state (S, length), built ``lookahead`` at a time.

    Each chunk is the best open-loop chunk for the current belief under the check-in bounds of
    ``terminal_values`` (:func:`~psomdp_core.solvers.tail_bounds.tail_upper_bounds`).
    """
    operators = belief_operators(model)
    checkin_bounds = tail_upper_bounds(model, terminal_values, length - lookahead, lookahead)
    beliefs = operators.point_masses(np.arange(model.num_states))
    plans = np.empty((model.num_states, length), dtype=np.int64)
    for start in range(0, length, lookahead):
        chunk = min(lookahead, length - start)
        backups = backup_all_sequences(model, chunk, checkin_bounds[length - start - chunk])
        # The first chunk starts from certainty.
        scores = backups if start == 0 else operators.expected(beliefs, backups)
        actions = decode_sequences(np.argmax(scores, axis=1), chunk, model.num_actions)
        plans[:, start: start + chunk] = actions
        if start + chunk < length:
            for offset in range(chunk):
                beliefs = operators.step(beliefs, actions[:, offset])
    return plans
