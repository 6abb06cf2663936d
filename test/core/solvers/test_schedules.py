"""
Exact solves for pass schedules: U_i of every phase, by both solvers, against the reference.

The reference (reference.py) is value iteration in extended precision over the (phase, state)
MDP with every g_i-sequence enumerated, and a dense solve of the plans' cyclic chain.
"""

from __future__ import annotations

from example_models import coin_flip_model, large_sparse_model, map_model
import numpy as np
from psomdp_core import BranchAndBoundSolver, NaiveSolver, solve
from psomdp_core.progress import LEVEL
from psomdp_core.solvers import operators
from psomdp_core.solvers.composed_plans import ComposedPlans
from psomdp_core.solvers.operators import (
    belief_operators,
    CYCLE_SWEEP_LIMIT,
    cycle_sweeps_needed,
)
import pytest
import reference as ref

SOLVERS = [
    NaiveSolver(),
    NaiveSolver(algorithm='value_iteration'),
    NaiveSolver(warm_start_sweeps=2),
    BranchAndBoundSolver(),
    BranchAndBoundSolver(lookahead=1),
]
SOLVER_IDS = ['naive', 'naive-value-iteration', 'naive-warm', 'bnb', 'bnb-lookahead-1']
EXACT = 1e-6  # the target: values within 1e-6 of an independent solver's

CASES = [
    (lambda: map_model('rover_4x7', kappa=1), (2, 1, 3)),
    (lambda: map_model('rover_4x7', kappa=1), (3, 1)),
    (lambda: map_model('counterexample', kappa=1), (2, 3)),
    (lambda: coin_flip_model(kappa=1), (1, 2, 2, 3)),
    (lambda: large_sparse_model(num_states=150, num_actions=3, kappa=1), (3, 1, 2)),
]
CASE_IDS = ['rover_4x7-213', 'rover_4x7-31', 'counterexample-23', 'coin_flip-1223', 'sparse-312']


@pytest.fixture(scope='module', params=range(len(CASES)), ids=CASE_IDS)
def case(request):
    build, schedule = CASES[request.param]
    model = build().with_schedule(schedule)
    return model, ref.schedule_values(model)


@pytest.mark.parametrize('solver', SOLVERS, ids=SOLVER_IDS)
def test_schedule_solves_are_exact_in_every_phase(case, solver):
    model, exact = case
    solution = solve(solver, model)
    assert solution.schedule == model.schedule
    assert solution.phase_values.shape == (model.num_phases, model.num_states)
    assert [plans.shape for plans in solution.phase_plans] == [
        (model.num_states, gap) for gap in model.schedule
    ]
    np.testing.assert_allclose(solution.phase_values, exact, rtol=0, atol=EXACT)
    margin = ref.REFERENCE_ERROR * ref.value_scale(exact)
    assert np.all(np.abs(solution.phase_values - exact) <= solution.error_bound + margin)
    assert solution.error_bound <= EXACT
    achieved = ref.evaluate_schedule_plans(model, solution.phase_plans)
    np.testing.assert_allclose(achieved, exact, rtol=0, atol=EXACT)


def test_branch_and_bound_keeps_a_search_per_phase_and_reports_its_phase():
    model = map_model('rover_4x7', kappa=1).with_schedule((2, 3))
    reports = []
    solution = solve(BranchAndBoundSolver(lookahead=1), model, progress=reports.append)
    assert [kept.length for kept in solution.phase_kept] == [2, 3]
    assert solution.kept is solution.phase_kept[0]
    last_levels = [level.prefix_length for level in solution.levels]
    assert last_levels[-1] == 3 and 2 in last_levels
    phases = {report.phase for report in reports if report.stage == LEVEL}
    assert phases == {0, 1}
    assert 'phase 1' in next(report for report in reports if report.phase == 1).describe()


@pytest.mark.parametrize('solver', [NaiveSolver(), BranchAndBoundSolver()], ids=['naive', 'bnb'])
@pytest.mark.parametrize('kappa', [1, 3, 5])
def test_a_one_gap_schedule_is_the_period_bit_for_bit(solver, kappa):
    periodic = map_model('rover_6x11', kappa=kappa)
    scheduled = periodic.with_schedule([kappa])
    assert scheduled.schedule == (kappa,) and scheduled.kappa == kappa
    assert scheduled.fingerprint() == periodic.fingerprint()
    expected, got = solve(solver, periodic), solve(solver, scheduled)
    np.testing.assert_array_equal(got.phase_values, expected.phase_values)
    np.testing.assert_array_equal(got.plans, expected.plans)
    assert (got.error_bound, got.iterations) == (expected.error_bound, expected.iterations)
    assert got.phase_values.shape == (1, periodic.num_states)


@pytest.mark.parametrize('solver', [NaiveSolver(), BranchAndBoundSolver()], ids=['naive', 'bnb'])
def test_equal_gaps_give_the_periodic_values_in_every_phase(solver):
    periodic = map_model('rover_6x11', kappa=3)
    twice = periodic.with_schedule((3, 3))
    assert twice.fingerprint() != periodic.fingerprint()
    expected = solve(solver, periodic).values
    got = solve(solver, twice).phase_values
    np.testing.assert_allclose(got, np.stack([expected, expected]), rtol=0, atol=1e-8)


@pytest.mark.parametrize(
    'build, schedule',
    [(lambda: map_model('rover_4x7', kappa=1), (2, 3)), (lambda: large_sparse_model(), (2, 1))],
    ids=['dense', 'sparse'],
)
def test_the_cycle_sweeps_and_the_lu_solve_give_the_same_values(monkeypatch, build, schedule):
    model = build().with_schedule(schedule)
    assert cycle_sweeps_needed([model.discount**gap for gap in schedule]) <= CYCLE_SWEEP_LIMIT
    plans = solve(NaiveSolver(), model).phase_plans
    composed = ComposedPlans(model, [plans_of_phase.copy() for plans_of_phase in plans])
    swept = belief_operators(model).swept_cycle_values(
        composed.beliefs, composed.rewards, composed.step_discounts
    )
    assert swept is not None
    np.testing.assert_array_equal(composed.evaluate(), swept)
    monkeypatch.setattr(operators, 'CYCLE_SWEEP_LIMIT', 0)
    solved = ComposedPlans(model, [plans_of_phase.copy() for plans_of_phase in plans]).evaluate()
    exact = ref.evaluate_schedule_plans(model, plans)
    margin = 64 * np.finfo(float).eps * ref.value_scale(exact) * 10
    np.testing.assert_allclose(swept, exact, rtol=0, atol=margin)
    np.testing.assert_allclose(solved, exact, rtol=0, atol=margin)


def test_slow_discounting_over_a_short_cycle_is_solved_by_lu():
    assert cycle_sweeps_needed([0.99**2, 0.99**3]) > CYCLE_SWEEP_LIMIT
    assert cycle_sweeps_needed([0.95**4, 0.95**8, 0.95**6]) < 40
    assert cycle_sweeps_needed([0.0, 0.5]) == 1.0
