"""bench/exactness.py: an exactness check that shares no code with the solvers."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from bench.exactness import exactness_record, largest_sequence_gain, plan_value_residual
import numpy as np
from psomdp_core import BranchAndBoundSolver, solve
from psomdp_core.maps.gridworld import load_map
from psomdp_core.solvers.composition import best_sequence_backups
from psomdp_core.solvers.sequence_mdp import evaluate_plans
from psomdp_core.solvers.sequences import decode_sequences
import pytest

REPO = Path(__file__).resolve().parents[2]


@pytest.fixture(scope='module')
def solved():
    grid = load_map(REPO / 'config' / 'maps' / 'rover_4x7.yaml', kappa=4, discount=0.99)
    return grid, solve(BranchAndBoundSolver(workers=1), grid.model)


def test_an_exact_solution_passes_both_checks(solved):
    grid, solution = solved
    check = exactness_record(grid.model, solution, grid.start_state)
    assert check['holds'] and check['sampled_states'] == min(32, grid.model.num_states)
    assert check['largest_sequence_gain'] <= check['allowed_gain']
    assert check['plan_value_error'] <= solution.error_bound


def test_the_gains_are_those_of_every_sequence(solved):
    grid, solution = solved
    model, states = grid.model, np.arange(grid.model.num_states)
    best, _ = best_sequence_backups(model, model.kappa, solution.values)
    gains = [
        largest_sequence_gain(model, solution.values, [state], model.kappa) for state in states
    ]
    np.testing.assert_allclose(gains, best - solution.values, atol=1e-9)


def test_worse_plans_or_values_fail(solved):
    grid, solution = solved
    model = grid.model
    # The plans of the first state's best sequence everywhere: exact values, but not optimal.
    first = decode_sequences(np.zeros(model.num_states, dtype=np.int64), model.kappa,
                             model.num_actions)
    values = evaluate_plans(model, first)
    assert plan_value_residual(model, first, values) < 1e-9
    worse = replace(solution, phase_values=values[None, :], phase_plans=(first,))
    assert not exactness_record(model, worse, grid.start_state)['holds']
    shifted = solution.values.copy()
    shifted[grid.start_state] += 1e-6
    assert plan_value_residual(model, solution.plans, shifted) > 5e-7
    moved = replace(solution, phase_values=shifted[None, :])
    assert not exactness_record(model, moved, grid.start_state)['holds']
