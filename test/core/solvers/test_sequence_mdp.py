"""
Sequence MDPs (Eq. (4) over a family of sequences) and their exact solvers.

Checked against the reference transcriptions of reference.py.
"""

from __future__ import annotations

from example_models import coin_flip_model, large_sparse_model, map_model, two_state_model
from hypothesis import given, strategies as st
import numpy as np
from psomdp_core import BranchAndBoundSolver, NaiveSolver, PSOMDP, solve
from psomdp_core.progress import ROUND_END
from psomdp_core.solvers.iteration import policy_iteration, ROUNDING, value_iteration
from psomdp_core.solvers.sequence_mdp import (
    AtomicActions,
    ChosenCandidates,
    evaluate_plans,
    group_best,
    group_starts,
    PhaseFamilies,
    required_memory_bytes,
    sequence_family,
    SequenceFamily,
    SequenceMDPSettings,
    solve_sequence_families,
)
from psomdp_core.solvers.sequences import encode_sequences
import pytest
import reference as ref
from strategies import FAST, psomdps, suffixes, tiny_psomdps

ATOL = 1e-10  # agreement with the reference, relative to the value scale


def value_scale(model: PSOMDP) -> float:
    """Return the largest magnitude a value of ``model`` can have, plus one."""
    return float(np.abs(model.rewards).max()) / (1.0 - model.discount) + 1.0


def random_values(model: PSOMDP, seed: int = 0) -> np.ndarray:
    return np.random.default_rng(seed).normal(size=model.num_states) * value_scale(model)


def evaluated(family, choices: np.ndarray) -> np.ndarray:
    """Return the values of playing candidate ``choices[s]`` of ``family`` at every check-in."""
    return PhaseFamilies([family]).evaluate([choices])[0]


@FAST
@given(model=tiny_psomdps(), data=st.data())
def test_backups_of_a_family_are_the_backups_of_its_sequences(model, data):
    """Every candidate ``p u`` backs up V as the full-length sequence does (Eq. (4))."""
    suffix = tuple(suffixes(data, model, min_length=0))
    prefix_length = model.kappa - len(suffix)
    family = SequenceFamily(model, prefix_length, suffix)
    values = random_values(model)
    T, R, gamma, kappa = ref.model_arrays(model)
    every_sequence = ref.sequence_backups(T, R, gamma, kappa, values)
    codes = np.arange(model.num_actions**prefix_length)
    columns = encode_sequences(family.sequences(codes), model.num_actions)
    expected = every_sequence[:, columns]
    scale = ATOL * ref.value_scale(expected)
    np.testing.assert_allclose(family.all_backups(values), expected, rtol=0, atol=scale)
    best_values, best_codes = family.improve(values)
    np.testing.assert_allclose(best_values, expected.max(axis=1), rtol=0, atol=scale)
    chosen = expected[np.arange(model.num_states), best_codes]
    np.testing.assert_allclose(chosen, expected.max(axis=1), rtol=0, atol=scale)
    assert family.step_discount == pytest.approx(model.discount**kappa, rel=1e-12)


@FAST
@given(model=tiny_psomdps(), data=st.data())
def test_a_family_evaluates_its_candidates_exactly(model, data):
    suffix = tuple(suffixes(data, model, min_length=0))
    family = SequenceFamily(model, model.kappa - len(suffix), suffix)
    choices = np.array(
        data.draw(
            st.lists(
                st.integers(0, model.num_actions**family.prefix_length - 1),
                min_size=model.num_states,
                max_size=model.num_states,
            ),
            label='choices',
        )
    )
    plans = family.sequences(choices)
    assert plans.shape == (model.num_states, model.kappa)
    assert all(tuple(plan[family.prefix_length:]) == suffix for plan in plans)
    expected = ref.evaluate_plans(model, plans)
    np.testing.assert_allclose(
        evaluated(family, choices), expected, rtol=0, atol=ATOL * ref.value_scale(expected)
    )


@FAST
@given(model=psomdps(max_states=4, max_actions=3, kappa=1))
def test_atomic_actions_are_the_family_of_one_free_action(model):
    atomic, family = AtomicActions(model), SequenceFamily(model, 1)
    values = random_values(model)
    choices = np.arange(model.num_states) % model.num_actions
    scale = ATOL * value_scale(model)
    np.testing.assert_allclose(atomic.all_backups(values), family.all_backups(values), atol=scale)
    np.testing.assert_allclose(atomic.improve(values)[0], family.improve(values)[0], atol=scale)
    np.testing.assert_allclose(
        evaluated(atomic, choices), evaluated(family, choices), atol=scale
    )
    np.testing.assert_array_equal(atomic.sequences(choices), family.sequences(choices))
    assert (atomic.prefix_length, atomic.step_discount) == (1, model.discount)


def test_sequence_family_takes_the_atomic_form_for_one_free_action_only():
    model = coin_flip_model(kappa=2)
    assert isinstance(sequence_family(model, 1), AtomicActions)
    assert isinstance(sequence_family(model, 1, (0,)), SequenceFamily)
    family = sequence_family(model, 2)
    assert isinstance(family, SequenceFamily)
    assert (family.prefix_length, family.suffix) == (2, ())


def test_group_starts_and_group_best_by_hand():
    groups = np.array([0, 0, 1, 1, 1, 3])
    np.testing.assert_array_equal(group_starts(groups, 4), [0, 2, 5, 5])
    values = np.array([1.0, 3.0, 2.0, 2.0, 0.0, 5.0])
    first_rows = np.array([0, 2, 5])
    maxima, rows = group_best(values, first_rows, np.array([0, 0, 1, 1, 1, 2]))
    np.testing.assert_array_equal(maxima, [3.0, 2.0, 5.0])
    np.testing.assert_array_equal(rows, [1, 2, 5])  # the tie in group 1: its first row


@FAST
@given(model=tiny_psomdps(), data=st.data())
def test_evaluate_plans_is_the_exact_value_of_repeating_them(model, data):
    length = data.draw(st.integers(1, 3), label='length')
    plans = np.array(
        data.draw(
            st.lists(
                st.lists(st.integers(0, model.num_actions - 1), min_size=length, max_size=length),
                min_size=model.num_states,
                max_size=model.num_states,
            ),
            label='plans',
        )
    )
    expected = ref.evaluate_plans(model, plans)
    np.testing.assert_allclose(
        evaluate_plans(model, plans), expected, rtol=0, atol=ATOL * ref.value_scale(expected)
    )


def policy_iteration_from_zero(family, tolerance: float):
    current = ChosenCandidates(
        PhaseFamilies([family]), [np.zeros(family.model.num_states, dtype=np.int64)]
    )
    solved = current.policy_iteration(tolerance)
    return solved, current.choices[0]


def value_iteration_from_zero(family, tolerance: float):
    phases = PhaseFamilies([family])
    start = np.zeros((1, family.model.num_states))
    solved = value_iteration(phases.improve, start, phases.contraction, tolerance)
    return solved, solved.improvement.best_choices[0]


@pytest.mark.parametrize(
    'solve_family',
    [policy_iteration_from_zero, value_iteration_from_zero],
    ids=['policy_iteration', 'value_iteration'],
)
@pytest.mark.parametrize('tolerance', [1e-9, 1e-2])
@FAST
@given(model=tiny_psomdps())
def test_both_iterations_end_within_their_error_bound_of_the_optimum(
    solve_family, tolerance, model
):
    family = sequence_family(model, model.kappa)
    solved, choices = solve_family(family, tolerance)
    exact = ref.optimal_psomdp_values(model)
    margin = ref.REFERENCE_ERROR * ref.value_scale(exact)
    assert solved.values.shape == (1, model.num_states)
    assert np.all(np.abs(solved.values[0] - exact) <= solved.error_bound + margin)
    assert solved.error_bound <= 2 * tolerance + ROUNDING * ref.value_scale(exact) * 1e3
    assert choices.shape == (model.num_states,) and solved.iterations >= 1


def test_policy_iteration_reports_every_round_and_ends_with_none_improving():
    family = sequence_family(map_model('rover_4x7', kappa=2), 2)
    reports = []
    current = ChosenCandidates(
        PhaseFamilies([family]), [np.zeros(family.model.num_states, dtype=np.int64)]
    )
    solved = current.policy_iteration(1e-9, progress=reports.append, name='a test solve')
    assert [report.round for report in reports] == list(range(1, solved.iterations + 1))
    assert {(report.solver, report.stage) for report in reports} == {('a test solve', ROUND_END)}
    assert reports[0].improving > 0 and reports[-1].improving == 0


def test_iterations_out_of_rounds_say_how_many_they_had():
    phases = PhaseFamilies([sequence_family(map_model('rover_4x7', kappa=2), 2)])
    start = np.zeros((1, phases.model.num_states), dtype=np.int64)
    current = ChosenCandidates(phases, start)
    with pytest.raises(RuntimeError, match='^policy iteration did not converge in 1 iterations$'):
        policy_iteration(
            current,
            lambda values, slack, iteration: phases.improve(values),
            phases.contraction,
            1e-9,
            max_iterations=1,
        )
    with pytest.raises(RuntimeError, match='^value iteration did not converge in 3 iterations$'):
        value_iteration(
            phases.improve, start.astype(float), phases.contraction, 1e-9, max_iterations=3
        )


def test_memory_of_kept_q_values_is_three_floats_per_state_and_sequence():
    model = map_model('rover_4x7', kappa=3)
    for length in (1, 2, 3):
        without = required_memory_bytes(model, [length], keep_q_values=False)
        kept = required_memory_bytes(model, [length], keep_q_values=True)
        assert kept - without == 3 * 8 * model.num_states * model.num_actions**length
    assert required_memory_bytes(model, [3], False) > required_memory_bytes(model, [2], False)
    assert required_memory_bytes(model, [3, 2], False) > required_memory_bytes(model, [3], False)


def test_solving_a_family_keeps_each_states_choice_or_every_q_value():
    model = coin_flip_model(kappa=2)
    family = sequence_family(model, 2)
    chosen = solve_sequence_families(SequenceMDPSettings(), [family], 'chosen')
    every = solve_sequence_families(SequenceMDPSettings(keep_q_values=True), [family], 'every')
    assert (chosen.solver, every.solver) == ('chosen', 'every')
    np.testing.assert_array_equal(chosen.kept.states, np.arange(3))
    np.testing.assert_array_equal(chosen.kept.codes, encode_sequences(chosen.plans, 2))
    assert len(every.kept.states) == 3 * 2**2 and every.kept.length == 2
    np.testing.assert_allclose(chosen.values, every.values, atol=1e-12)


def test_a_family_beyond_64_bit_codes_is_refused_before_the_memory_check():
    with pytest.raises(ValueError, match='64-bit codes'):
        solve_sequence_families(
            SequenceMDPSettings(), [sequence_family(two_state_model(64), 64)], 'naive'
        )


def test_the_refusal_names_the_sequences_and_states_it_would_solve():
    family = sequence_family(two_state_model(40), 40)
    with pytest.raises(ValueError, match=r'^solving all 2\^40 sequences on 2 states needs about'):
        solve_sequence_families(SequenceMDPSettings(), [family], 'naive')


@pytest.mark.parametrize(
    'solver',
    [NaiveSolver(1e-14), NaiveSolver(1e-14, 'value_iteration'), BranchAndBoundSolver(1e-14)],
)
def test_a_tolerance_below_round_off_still_terminates_certified(solver):
    """
    γ = 0.99 and values near 8000.

    1e-14 is far below what float64 can resolve there, so the solvers stop at the round-off
    floor and say so in the error bound.
    """
    model = map_model('counterexample', kappa=2)
    solution = solve(solver, model)
    floor = 64 * np.finfo(float).eps * np.max(np.abs(solution.values)) / (1.0 - model.discount**2)
    assert floor <= solution.error_bound <= 1e-6
    assert ref.certified_distance_to_optimum(model, solution.values) <= solution.error_bound + 1e-9


def test_a_solve_that_cannot_fit_in_memory_is_refused_before_it_starts():
    model = large_sparse_model(num_actions=8, kappa=14)
    refusal = r'needs about .* GiB, more than the .* GiB of memory available'
    with pytest.raises(ValueError, match=refusal):
        solve(NaiveSolver(), model)


def test_the_naive_solver_refuses_what_memory_cannot_hold():
    with pytest.raises(ValueError, match='GiB'):
        solve(NaiveSolver(), two_state_model(40))
