"""The states a round does not search again, re-checked against every sequence's backup."""

from __future__ import annotations

from example_models import map_model, write_random_grid_map
import numpy as np
from psomdp_core import BranchAndBoundSolver, solve
from psomdp_core.maps.gridworld import load_map
from psomdp_core.solvers.composition import backup_all_sequences, best_sequence_backups
from psomdp_core.solvers.iteration import round_off
from psomdp_core.solvers.prefix_search import PrefixSearch, SearchTables
from psomdp_core.solvers.rival_bounds import RivalBounds
from psomdp_core.solvers.seeding import seed_plans
from psomdp_core.solvers.sequence_mdp import evaluate_plans
from psomdp_core.solvers.sequences import encode_sequences
import pytest

DISCOUNT = 0.99
SLACK = 1e-9
LOOKAHEAD = 3


def beaten_skipped_states(model, length, values, terminal_values, slack, searched) -> np.ndarray:
    """
    Return the states not in ``searched`` where some sequence beats ``values`` by the slack.

    Every ``length``-sequence's backup of ``terminal_values`` is computed (brute force); the
    plans' values are their own backups, so a skipped state is right only if none is more
    than ``slack`` (and the round-off of the values) above its value.
    """
    skipped = np.setdiff1d(np.arange(model.num_states), searched)
    best, _ = best_sequence_backups(model, length, terminal_values)
    allowed = values + slack + round_off(terminal_values)
    return skipped[best[skipped] > allowed[skipped]]


def assert_rivals_bound_every_other_sequence(model, length, plan_codes, terminal, rivals):
    """Every sequence but a state's plan has a backup of ``terminal`` at most its rival bound."""
    backups = backup_all_sequences(model, length, terminal)
    backups[np.arange(model.num_states), plan_codes] = -np.inf
    assert np.all(backups.max(axis=1) <= rivals + round_off(terminal))


def recorded_rounds(model, patch) -> list:
    """Solve ``model`` with one worker; return each call of states_to_search and its answer."""
    calls = []
    states_to_search = RivalBounds.states_to_search

    def recorded(bounds, plan_codes, values, terminal_values, slack):
        states, rivals = states_to_search(bounds, plan_codes, values, terminal_values, slack)
        calls.append((bounds.length, plan_codes, values, terminal_values, slack, states, rivals))
        return states, rivals

    patch.setattr(RivalBounds, 'states_to_search', recorded)
    solve(BranchAndBoundSolver(workers=1), model)
    return calls


def grid(tmp_path, size, seed, kappa):
    path = write_random_grid_map(tmp_path / f'grid_{size}_{seed}.yaml', size, seed, kappa)
    return load_map(path).model.with_discount(DISCOUNT)


@pytest.mark.parametrize(
    'name, kappa, seed, schedule',
    [
        ('grid', 5, 0, None),
        ('grid', 6, 1, None),
        ('grid', 4, 2, (2, 3)),
        ('rover_6x11', 5, None, None),
    ],
)
def test_no_skipped_state_has_a_sequence_beating_its_plan(
    tmp_path, monkeypatch, name, kappa, seed, schedule
):
    if name == 'grid':
        model = grid(tmp_path, 9, seed, kappa)
    else:
        model = map_model(name, kappa=kappa, discount=DISCOUNT)
    if schedule is not None:
        model = model.with_schedule(schedule)
    calls = recorded_rounds(model, monkeypatch)
    skipped = 0
    for length, plan_codes, values, terminal, slack, states, rivals in calls:
        beaten = beaten_skipped_states(model, length, values, terminal, slack, states)
        assert beaten.shape[0] == 0, f'skipped states {beaten} can switch their plan'
        assert_rivals_bound_every_other_sequence(model, length, plan_codes, terminal, rivals)
        skipped += model.num_states - states.shape[0]
    assert skipped > 0, 'no round skipped a state: nothing was checked'


def search(model, plans, values, states) -> object:
    """Return the prefix search's result from ``states`` for ``plans`` against ``values``."""
    return PrefixSearch(SearchTables(model, plans, values, LOOKAHEAD).built(), SLACK).run(states)


def second_round(model, forget_the_change=False):
    """
    Run two improvement steps by hand; return the second's plans, values and what it searches.

    The first step searches every state from the solver's first plans; the plans switch
    where it found better ones. ``forget_the_change`` records the first search as if its
    terminal values had been the second's: the bound then ignores how far the values moved,
    a wrong bound.
    """
    plans = seed_plans(model, LOOKAHEAD, SLACK).plans[0]
    values = evaluate_plans(model, plans)
    codes = encode_sequences(plans, model.num_actions)
    bounds = RivalBounds(model, model.kappa)
    states, rivals = bounds.states_to_search(codes, values, values, SLACK)
    np.testing.assert_array_equal(states, np.arange(model.num_states))
    found = search(model, plans, values, states)
    improving = found.best_values > values + SLACK
    better = plans.copy()
    better[improving] = found.best_plans[improving]
    better_values = evaluate_plans(model, better)
    bounds.record(better_values if forget_the_change else values, codes, rivals, found)
    better_codes = encode_sequences(better, model.num_actions)
    states, rivals = bounds.states_to_search(better_codes, better_values, better_values, SLACK)
    return better, better_values, states, rivals


def test_states_to_search_skips_only_states_whose_plan_cannot_change(tmp_path):
    model = grid(tmp_path, 10, 2, 5)
    plans, values, states, rivals = second_round(model)
    assert 0 < states.shape[0] < model.num_states
    assert beaten_skipped_states(model, 5, values, values, SLACK, states).shape[0] == 0
    codes = encode_sequences(plans, model.num_actions)
    assert_rivals_bound_every_other_sequence(model, 5, codes, values, rivals)
    found = search(model, plans, values, states)
    assert np.any(found.best_values > values[states] + SLACK), 'a searched state switches'


def test_the_brute_force_check_catches_a_bound_that_ignores_the_change_of_values(tmp_path):
    model = grid(tmp_path, 10, 2, 5)
    plans, values, states, rivals = second_round(model, forget_the_change=True)
    assert beaten_skipped_states(model, 5, values, values, SLACK, states).shape[0] > 0
    codes = encode_sequences(plans, model.num_actions)
    with pytest.raises(AssertionError):
        assert_rivals_bound_every_other_sequence(model, 5, codes, values, rivals)
