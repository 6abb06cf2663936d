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
from psomdp_core.solvers.composition import (
    backup_all_sequences,
    backups_by_length,
    best_prepended_backups,
    compose_rows,
)
from psomdp_core.solvers.forked_workers import consecutive_blocks, forked_map, worth_forking
from psomdp_core.solvers.iteration import round_off, switching_slack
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
SWEEP_HORIZON_LIMIT = 100
"""The most sweeps :func:`fully_observable_values` must run before it may stop, ⌈1/(1 − γ)⌉
up to γ = 0.99; it runs at most ten times as many. Without the limit, their number grew as
1/(1 − γ): a rover_4x7 solve at γ = 1 − 1e-10 did not end (10^10 sweeps), where the naive
solver takes 0.01 s."""


def seed_plans(
    model: PSOMDP, lookahead: int, margin: float, workers: int = 1
) -> ComposedPlans:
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
    schedule = model.schedule
    fully_observable = fully_observable_values(model)
    seeded = ComposedPlans(
        model,
        [
            rollout_plans(model, fully_observable, min(lookahead, gap), gap, workers)
            for gap in schedule
        ],
    )
    for _ in range(SEED_ROUNDS if model.num_states >= SEED_ROUND_STATES else 0):
        values = seeded.evaluate()
        slack = switching_slack(margin, values)
        switched = False
        for phase, gap in enumerate(schedule):
            terminal_values = values[(phase + 1) % len(schedule)]
            candidates = rollout_plans(
                model, terminal_values, min(lookahead, gap), gap, workers
            )
            # Only a state whose rollout plan differs from its plan can switch: only those
            # are composed (on a 200×200 map at κ = 8, 2709 of 34 000).
            changed = np.flatnonzero(np.any(candidates != seeded.plans[phase], axis=1))
            if changed.shape[0] == 0:
                continue
            candidate_beliefs, candidate_rewards = compose_rows(
                model, changed, candidates[changed]
            )
            expected = operators.expected(candidate_beliefs, terminal_values)
            period_discount = seeded.step_discounts[phase]
            q_values = candidate_rewards + period_discount * expected
            better = q_values > values[phase][changed] + slack
            if not better.any():
                continue
            switched = True
            switching = changed[better]
            seeded.plans[phase][switching] = candidates[switching]
            seeded.rewards[phase][switching] = candidate_rewards[better]
            seeded.beliefs[phase] = operators.replaced(
                seeded.beliefs[phase], switching, operators.select(candidate_beliefs, better)
            )
        if not switched:
            break
    return seeded


def fully_observable_values(model: PSOMDP) -> np.ndarray:
    """
    Return U* of the fully observable MDP (a check-in after every step, Eq. (19) with ℓ = 1).

    It is solved exactly by policy iteration from the greedy policy of value-iteration sweeps: at
    least the horizon ⌈1/(1 − γ)⌉ (at most ``SWEEP_HORIZON_LIMIT``), then until the greedy
    policy has not changed for ``STABLE_SWEEPS`` sweeps (at most ten times the horizon). A
    greedy action that changes only to another within the round-off of the values
    (:func:`~psomdp_core.solvers.iteration.round_off`) does not count as a change: ties
    flipping on round-off kept a 200×200 grid sweeping to the cap (1000 sweeps, 1.6 s; 453
    now, 0.7 s). Only the last ``STABLE_SWEEPS`` sweeps decide when to stop, so the sweeps
    before the last ``STABLE_SWEEPS`` of the horizon are not compared (comparing them cost the
    24-state rover map a quarter of this function: 275 µs → 204 µs). The sweeps save most of
    the rounds: 12 → 1 on a 20×20 map, 53 → 1 on a 50×50 one.

    It is only a heuristic: it seeds the first plans (:func:`rollout_plans`); the solve is
    exact whatever it returns.
    """
    fully_observable = AtomicActions(model)
    rows = np.arange(model.num_states) * model.num_actions  # of the flattened (S, A) backups
    horizon = min(int(np.ceil(1.0 / (1.0 - model.discount))), SWEEP_HORIZON_LIMIT)
    values, greedy, unchanged = np.zeros(model.num_states), None, 0
    for sweep in range(1, 10 * horizon + 1):
        backups = fully_observable.all_backups(values)
        choices = np.argmax(backups, axis=1)
        flat = backups.ravel()
        values = flat[rows + choices]
        same = greedy is not None and sweep > horizon - STABLE_SWEEPS and (
            np.array_equal(choices, greedy)
            or not np.any(values > flat[rows + greedy] + round_off(values))
        )
        unchanged = unchanged + 1 if same else 0
        greedy = choices
        if sweep >= horizon and unchanged >= STABLE_SWEEPS:
            break
    current = ChosenCandidates(PhaseFamilies([fully_observable]), [greedy], values[None, :])
    return current.policy_iteration(tolerance=1e-6).values[0]


def rollout_plans(
    model: PSOMDP, terminal_values: np.ndarray, lookahead: int, length: int, workers: int = 1
) -> np.ndarray:
    """
    Return a plan of ``length`` actions per state (S, length), built ``lookahead`` at a time.

    Each chunk is the best open-loop chunk for the current belief under the check-in bounds of
    ``terminal_values`` (:func:`~psomdp_core.solvers.tail_bounds.tail_upper_bounds`). The
    first chunk starts from certainty; the later ones, a state's own belief. Every chunk is
    chosen for blocks of consecutive states on up to ``workers`` forked processes (the plans
    do not depend on it): the first chunk's longest backups for the block's states only
    (:func:`~psomdp_core.solvers.composition.best_prepended_backups`), from the shorter ones
    built here for every state.

    It raises ValueError unless 1 ≤ ``lookahead`` ≤ ``length``.
    """
    if not 1 <= lookahead <= length:
        raise ValueError(f'lookahead must be 1 … length = {length}, got {lookahead}')
    horizon = length - lookahead
    first = lookahead  # the first chunk's length
    chunks = [
        (start, min(lookahead, length - start)) for start in range(first, length, lookahead)
    ]
    # The backups of V over every sequence up to the lookahead: their maxima are the exact
    # check-in bounds, and the last chunk is scored against the longest.
    longest = max(min(lookahead, horizon), chunks[-1][1] if chunks else 0)
    values_backups = list(backups_by_length(model, longest, terminal_values))
    exact = [backups.max(axis=1) for backups in values_backups[: min(lookahead, horizon)]]
    checkin_bounds = tail_upper_bounds(
        model, terminal_values, horizon, lookahead, exact, workers
    )
    # The first chunk's shorter backups, whose best prepended action each block finds.
    first_shorter = backup_all_sequences(model, first - 1, checkin_bounds[length - first])
    tables = [
        values_backups[chunk - 1]
        if start + chunk == length
        else backup_all_sequences(model, chunk, checkin_bounds[length - start - chunk])
        for start, chunk in chunks
    ]
    operators = belief_operators(model)

    def block_plans(states: slice) -> np.ndarray:
        first_codes = best_prepended_backups(model, first_shorter, states)[1]
        plans = np.empty((first_codes.shape[0], length), dtype=np.int64)
        plans[:, :first] = decode_sequences(first_codes, first, model.num_actions)
        if not chunks:
            return plans
        beliefs = operators.point_masses(np.arange(model.num_states)[states])
        for (start, chunk), table in zip(chunks, tables):
            for offset in range(start - lookahead, start):
                beliefs = operators.step(beliefs, plans[:, offset])
            codes = operators.best_expected_columns(beliefs, table)
            plans[:, start: start + chunk] = decode_sequences(codes, chunk, model.num_actions)
        return plans

    workers = worth_forking(model.num_states, workers)
    blocks = consecutive_blocks(model.num_states, workers)
    return np.concatenate(forked_map(block_plans, blocks, workers))
