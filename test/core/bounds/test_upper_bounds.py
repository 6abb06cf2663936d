"""
psomdp_core.bounds.upper_bounds (Section III) against U* and against the paper's equations.

Orderings are checked on certified values (see bound_checks).
"""

from __future__ import annotations

import dataclasses
from fractions import Fraction

from bound_checks import (
    assert_at_least,
    assert_matches,
    assert_solves,
    assert_upper_bound,
    composable_sets,
    divisors,
    scale,
    TOLERANCE,
)
from example_models import coin_flip_model, map_model, trivial_model
from hypothesis import assume, given, strategies as st
import numpy as np
from psomdp_core import NaiveSolver, PSOMDP, solve
from psomdp_core.bounds.lower_bounds import dilatory_lower_bound
from psomdp_core.bounds.upper_bounds import (
    announced_checkin_value,
    bonus_checkin_values,
    extra_checkin_upper_bound,
    general_upper_bound,
    omniscient_upper_bound,
    unannounced_checkin_value,
)
from psomdp_core.solvers.memory import MemoryRefusalError
import pytest
import reference as ref
from strategies import FAST, psomdps, small_psomdps, tiny_psomdps

# ----------------------------------------------------------------------------------------
# Extra check-ins every ℓ steps, ℓ | κ (Eq. (19))


@FAST
@given(model=small_psomdps(min_kappa=2))
def test_extra_checkin_bounds_for_every_divisor(model):
    optimal = solve(NaiveSolver(), model)
    assert_matches(optimal.values, ref.optimal_psomdp_values(model))
    bounds = {}
    for ell in divisors(model.kappa):
        bound = extra_checkin_upper_bound(model, ell)
        assert bound.plans.shape == (model.num_states, ell)
        assert_solves(bound, ref.extra_checkin_values(model, ell))
        assert_upper_bound(bound, optimal)
        bounds[ell] = bound
    # Check-ins at the multiples of ℓ include those at the multiples of ℓ' when ℓ | ℓ'.
    for ell, finer in bounds.items():
        for coarser_period, coarser in bounds.items():
            if coarser_period % ell == 0:
                assert_at_least(finer.certified_upper, coarser.certified_lower)
    assert_matches(bounds[model.kappa].values, optimal.values)


@FAST
@given(model=tiny_psomdps(min_kappa=2))
def test_extra_checkin_q_values_transcribe_the_equation(model):
    for ell in divisors(model.kappa):
        bound = extra_checkin_upper_bound(model, ell, NaiveSolver(keep_q_values=True))
        q = ref.extra_checkin_q_values(model, ell)
        kept = bound.kept
        assert kept.length == ell
        assert_matches(kept.q_values, q[kept.states, kept.codes])
        assert len(kept.states) == q.size


@FAST
@given(model=small_psomdps())
def test_omniscient_is_the_fully_observed_mdp(model):
    omniscient = omniscient_upper_bound(model)
    assert_solves(omniscient, ref.extra_checkin_values(model, 1))
    assert_solves(omniscient, ref.optimal_psomdp_values(model.with_kappa(1)))
    assert_upper_bound(omniscient, solve(NaiveSolver(), model))


@pytest.mark.parametrize(
    'kappa, period', [(4, 3), (6, 4), (5, 2), (3, 2), (2, 3), (3, 0), (3, -1)]
)
def test_extra_checkin_rejects_a_period_not_dividing_kappa(kappa, period):
    model = trivial_model(kappa)
    with pytest.raises(ValueError):
        extra_checkin_upper_bound(model, period)


# ----------------------------------------------------------------------------------------
# Composable sets B (Eq. (17))


@FAST
@given(model=small_psomdps(min_kappa=2), data=st.data())
def test_general_bound_for_random_composable_sets(model, data):
    times = data.draw(st.sampled_from(composable_sets(model.kappa)), label='B')
    optimal = solve(NaiveSolver(), model)
    bound = general_upper_bound(model, times)
    expected = ref.general_upper_values(model, times)
    assert_solves(bound, expected)
    assert_upper_bound(bound, optimal)
    assert bound.plans.shape == (model.num_states, max(times))
    assert_matches(bound.kept.q_values, expected)


@FAST
@given(model=small_psomdps(min_kappa=2), data=st.data(), tolerance=st.sampled_from([1e-1, 1e-3]))
def test_general_bound_certificate_with_a_loose_tolerance(model, data, tolerance):
    times = data.draw(st.sampled_from(composable_sets(model.kappa)), label='B')
    bound = general_upper_bound(model, times, tolerance=tolerance)
    ref.assert_certified(bound, ref.general_upper_values(model, times))
    assert_upper_bound(bound, solve(NaiveSolver(), model))


@pytest.mark.parametrize(
    'kappa, times',
    [
        (5, [2, 3]),
        (5, [1, 4]),
        (5, [1, 2, 3]),
        (7, [3, 4]),
        (7, [2, 5]),
        (5, [1]),
        (6, [2, 4]),
        (6, [3]),
    ],
)
@FAST
@given(data=st.data())
def test_general_bound_for_prime_and_composite_kappa(kappa, times, data):
    model = data.draw(psomdps(max_states=3, max_actions=2, kappa=kappa), label='model')
    optimal = solve(NaiveSolver(), model)
    bound = general_upper_bound(model, times)
    assert_solves(bound, ref.general_upper_values(model, times))
    assert_upper_bound(bound, optimal)


@FAST
@given(model=small_psomdps(min_kappa=2))
def test_general_bound_with_one_period_is_the_extra_checkin_bound(model):
    for ell in divisors(model.kappa)[:-1]:
        general = general_upper_bound(model, [ell])
        assert_matches(general.values, extra_checkin_upper_bound(model, ell).values)


@FAST
@given(model=psomdps(max_states=3, max_actions=2, min_kappa=3, max_kappa=6), data=st.data())
def test_more_checkin_times_tighten_the_bound(model, data):
    """B ⊆ B' ⇒ the min in Eq. (17) runs over more options for B'."""
    sets = composable_sets(model.kappa)
    smaller = data.draw(st.sampled_from(sets), label='B')
    supersets = [times for times in sets if set(smaller) < set(times)]
    assume(supersets)
    larger = data.draw(st.sampled_from(supersets), label="B'")
    looser, tighter = general_upper_bound(model, smaller), general_upper_bound(model, larger)
    assert_at_least(looser.certified_upper, tighter.certified_lower)


@pytest.mark.parametrize(
    'kappa, times',
    [
        (5, [2]),
        (5, [3, 4]),
        (7, [2, 4]),
        (4, [3]),
        (4, [2, 3]),
        (6, [4]),
        (6, [4, 5]),
        (3, []),
        (4, [0, 2]),
    ],
)
def test_general_bound_rejects_non_composable_sets(kappa, times):
    model = trivial_model(kappa)
    with pytest.raises(ValueError):
        general_upper_bound(model, times)


def test_composability_reference_reads_the_paper():
    assert (
        ref.is_composable(5, [2, 3]) and ref.is_composable(7, [3, 4]) and ref.is_composable(6, [2])
    )
    assert (
        not ref.is_composable(5, [2])
        and not ref.is_composable(4, [2, 3])
        and not ref.is_composable(7, [2, 4])
    )


# ----------------------------------------------------------------------------------------
# Bonus and extra check-ins at one offset τ (Lemmas 1–3)


@FAST
@given(model=small_psomdps(min_kappa=2))
def test_announced_beats_unannounced_beats_optimal(model):
    optimal = solve(NaiveSolver(), model)
    exact = ref.optimal_psomdp_values(model)
    margin = TOLERANCE * scale(exact)
    for tau in range(1, model.kappa):
        unannounced = unannounced_checkin_value(model, tau, optimal)
        announced = announced_checkin_value(model, tau, optimal)
        assert unannounced.shape == announced.shape == (model.num_states,)
        assert_matches(unannounced, ref.unannounced_start_values(model, tau, exact, optimal.plans))
        assert_matches(announced, ref.announced_start_values(model, tau, exact))
        assert np.all(announced >= unannounced - margin), tau
        assert np.all(unannounced >= exact - margin), tau


def test_announced_checkin_has_strict_value_by_hand():
    """
    A coin flip resolved at step 1 and paid for at step 2.

    The extra check-in at τ = 1 is worth the full reward, the regular κ = 2 plan only half of
    it.
    """
    model = coin_flip_model(kappa=2, discount=0.9)
    optimal = solve(NaiveSolver(), model)
    unannounced = unannounced_checkin_value(model, 1, optimal)
    announced = announced_checkin_value(model, 1, optimal)
    # From 0: one blind step, then the bonus check-in reveals 1 or 2 and the agent earns 1.
    expected = 0.9 * (1.0 + 0.9 * optimal.values[0])
    assert unannounced[0] == pytest.approx(expected, abs=1e-9)
    assert announced[0] == pytest.approx(expected, abs=1e-9)
    assert unannounced[0] > optimal.values[0] + 0.1


@pytest.mark.parametrize('tau', [0, 3, 4, -1])
def test_checkin_offsets_outside_the_period_are_rejected(tau):
    model = trivial_model(3)
    optimal = solve(NaiveSolver(), model)
    with pytest.raises(ValueError):
        unannounced_checkin_value(model, tau, optimal)
    with pytest.raises(ValueError):
        announced_checkin_value(model, tau, optimal)


def test_general_bound_on_a_map_with_prime_kappa():
    model = map_model('rover_4x7', kappa=5)
    optimal = solve(NaiveSolver(), model)
    bound = general_upper_bound(model, [2, 3])
    assert_upper_bound(bound, optimal)
    assert_at_least(omniscient_upper_bound(model).certified_upper, bound.certified_lower)
    assert_solves(bound, ref.general_upper_values(model, [2, 3]))


def test_an_extra_checkin_needs_a_period_of_two_steps_or_more():
    model = trivial_model(1)
    optimal = solve(NaiveSolver(), model)
    for value in (unannounced_checkin_value, announced_checkin_value):
        with pytest.raises(ValueError, match='an extra check-in needs kappa >= 2'):
            value(model, 1, optimal)


def test_checkin_values_refuse_a_solution_of_another_model():
    """A solution at another discount gave an announced value of 0 where U* is 1016."""
    model = map_model('rover_4x7', kappa=4)
    optimal = solve(NaiveSolver(), model)
    announced_checkin_value(model, 2, optimal)  # its own solution: accepted
    others = [
        solve(NaiveSolver(), model.with_discount(0.5)),
        solve(NaiveSolver(), map_model('rover_4x7', kappa=3)),
    ]
    messages = ['optimal does not solve this model: its plans earn values', 'kappa 4: its plans']
    for other, message in zip(others, messages):
        for value in (unannounced_checkin_value, announced_checkin_value):
            with pytest.raises(ValueError, match=message):
                value(model, 2, other)


@pytest.mark.parametrize(
    'field, bad, message',
    [
        ('phase_values', 'nan', r'^optimal\.values\[0\] is not finite: nan$'),
        ('error_bound', 'nan', r'^optimal\.error_bound is not finite: nan$'),
        ('error_bound', 'inf', r'^optimal\.error_bound is not finite: inf$'),
    ],
)
def test_checkin_values_name_a_solution_that_is_not_finite(field, bad, message):
    """They said 'its plans earn values up to nan away', or blamed optimal_values for inf."""
    model = map_model('rover_4x7', kappa=4)
    optimal = solve(NaiveSolver(), model)
    if field == 'phase_values':
        broken = dataclasses.replace(optimal, phase_values=np.full((1, 24), float(bad)))
    else:
        broken = dataclasses.replace(optimal, error_bound=float(bad))
    for value in (unannounced_checkin_value, announced_checkin_value):
        with pytest.raises(ValueError, match=message):
            value(model, 2, broken)


@pytest.mark.parametrize(
    'values, message',
    [
        (np.zeros(3), r'optimal_values must be 24 finite values .* shape \(3,\)'),
        (np.full(24, np.nan), r'optimal_values\[0\] is not finite: nan'),
    ],
)
def test_bonus_values_refuse_values_that_are_not_one_finite_value_per_state(values, message):
    with pytest.raises(ValueError, match=message):
        bonus_checkin_values(map_model('rover_4x7', kappa=4), 2, values)


@pytest.mark.parametrize(
    'times, message',
    [
        ([True], 'extra check-in times must be integers, got True'),
        ([2.0], 'extra check-in times must be integers, got 2.0'),
        ('24', "B must be a set of extra check-in times, got '24'"),
    ],
)
def test_the_general_bound_refuses_times_that_are_not_integers(times, message):
    """[True] was B = {1}, [2.0] and '24' were taken as numbers."""
    with pytest.raises(ValueError, match=message):
        general_upper_bound(map_model('rover_4x7', kappa=4), times)


def test_checkin_values_refuse_the_solution_of_a_bound():
    """A dilatory lower bound taken for U* gave "upper bounds" 952 below U*."""
    model = map_model('rover_4x7', kappa=6)
    for bound in (dilatory_lower_bound(model, 1), general_upper_bound(model, [3])):
        for value in (unannounced_checkin_value, announced_checkin_value):
            with pytest.raises(ValueError, match="optimal must be a solver's solution .* bound"):
                value(model, 2, bound)


def test_checkin_values_of_an_inexact_solution_stay_above_u_star():
    """A value-iteration solution of error bound 880 gave announced values 717 below U*."""
    model = map_model('rover_6x11', kappa=4)
    exact = solve(NaiveSolver(), model).values
    rough = solve(NaiveSolver(tolerance=1000.0, algorithm='value_iteration'), model)
    assert rough.error_bound > 100.0
    for tau in (1, 2, 3):
        assert np.all(announced_checkin_value(model, tau, rough) >= exact)


def test_bounds_over_long_sequences_are_refused_before_any_work():
    """B = {20} at kappa 40 built tables until numpy ran out of memory (15 GiB in)."""
    model = map_model('rover_4x7', kappa=26)
    refused = r'general upper bound B=\{13\}: backups of all 5\^13'
    with pytest.raises(MemoryRefusalError, match=refused):
        general_upper_bound(model, [13])
    with pytest.raises(MemoryRefusalError, match=r'bonus check-in values at tau=1: .* 5\^24'):
        bonus_checkin_values(model, 1, np.zeros(model.num_states))


def exact_plan_values(model, plans):
    """Return the exact (rational) values of a deterministic model's plans, a lower bound on U*."""
    states = model.num_states
    successor = [np.asarray(matrix.argmax(axis=1)).ravel() for matrix in model.transitions]
    discount = Fraction(model.discount)
    system = [[Fraction(int(row == column)) for column in range(states)] for row in range(states)]
    rewards = []
    for state in range(states):
        reward, at = Fraction(0), state
        for step, action in enumerate(plans[state]):
            reward += discount**step * Fraction(float(model.rewards[at, action]))
            at = int(successor[action][at])
        system[state][at] -= discount ** len(plans[state])
        rewards.append(reward)
    augmented = [row + [value] for row, value in zip(system, rewards)]
    for column in range(states):  # Gauss-Jordan elimination, exact
        pivot = next(row for row in range(column, states) if augmented[row][column] != 0)
        augmented[column], augmented[pivot] = augmented[pivot], augmented[column]
        for row in range(states):
            if row != column and augmented[row][column] != 0:
                factor = augmented[row][column] / augmented[column][column]
                pivot_row = augmented[column]
                augmented[row] = [a - factor * b for a, b in zip(augmented[row], pivot_row)]
    return [augmented[row][states] / augmented[row][row] for row in range(states)]


def test_the_general_bound_certifies_its_round_off_at_large_rewards():
    """Rewards near 1e12 at γ = 0.999: certified_upper lay 58 below U* (round-off uncounted)."""
    rng = np.random.default_rng(104)
    for _ in range(4):  # the draws the audit's model came after
        rng.integers(2, 8)
    transitions = np.zeros((3, 6, 6))
    for action in range(3):
        for state in range(6):
            transitions[action, state, rng.integers(6)] = 1.0
    model = PSOMDP(transitions, rng.normal(size=(6, 3)) * 1e12, kappa=3, discount=0.999)
    plans = solve(NaiveSolver(), model).plans
    lower = exact_plan_values(model, plans)
    for times in ([1], [1, 2]):
        upper = general_upper_bound(model, times).certified_upper
        assert all(Fraction(float(upper[state])) >= lower[state] for state in range(6))
