"""
Check-in bounds against brute force over every sequence (Section III, Eqs. (6), (15)–(17)).

For terminal values V, ``W_m(s) = max_{u ∈ A^m} R^{m,γ}(s, u) + γ^m Σ T^m(s'|s, u) V(s')`` is
the value of m blind steps (Eq. (6) with m = κ − τ, Eq. (15)). Row m of
``tail_upper_bounds`` must be at least ``W_m`` (extra check-ins only help, Eq. (17)), equal to
it for m ≤ ``lookahead`` (there it is the open-loop backup itself), beyond it the least bound
over one extra check-in after j ≤ ``lookahead`` steps (Eq. (17) with B = {1, …, lookahead}),
and at most the value of checking in after every step (j = 1 is always an option). Then the
branch and bound's prefix bound ``R^τ + γ^τ T^τ W̄_{κ−τ}`` is above the Q-value of every
completion of the prefix, which is what makes pruning on it sound. The reference pushes every
sequence's belief forward on its own (``reference.open_loop_backup``); V is arbitrary, since
the search bounds the plans' own values, not only U*.
"""

from __future__ import annotations

from example_models import map_model
from hypothesis import given, strategies as st
import numpy as np
from psomdp_core import BranchAndBoundSolver, solve
from psomdp_core.model import PSOMDP
from psomdp_core.solvers.tail_bounds import open_loop_backups, tail_upper_bounds
import pytest
import reference as ref
import scipy.sparse as sp
from strategies import FAST, small_psomdps

MAX_HORIZON = 5
"""Longest tail drawn: at most 3^5 = 243 sequences per state for the brute force."""


def tolerance(model: PSOMDP, values: np.ndarray, horizon: int) -> float:
    """Round-off allowance for values of this size over ``horizon`` steps."""
    scale = 1.0 + np.max(np.abs(values)) + horizon * np.max(np.abs(model.rewards), initial=0.0)
    return 1e-10 * scale


@st.composite
def tails(draw):
    """Return a model, terminal values V, a horizon and a lookahead."""
    model = draw(small_psomdps(max_actions=3))
    values = np.array(
        draw(
            st.lists(
                st.floats(-1000.0, 1000.0, allow_nan=False),
                min_size=model.num_states,
                max_size=model.num_states,
            )
        )
    )
    horizon = draw(st.integers(0, MAX_HORIZON))
    lookahead = draw(st.integers(1, max(1, min(3, horizon - 1))))  # mostly rows beyond it
    return model, values, horizon, lookahead


def brute_force_rows(model: PSOMDP, values: np.ndarray, horizon: int) -> np.ndarray:
    """(horizon + 1, S): ``W_m`` for m = 0 … horizon, by brute force."""
    T, R, gamma, _ = ref.model_arrays(model)
    return np.array([ref.open_loop_backup(T, R, gamma, m, values) for m in range(horizon + 1)])


@FAST
@given(tails())
def test_each_row_is_at_least_the_best_backup_over_every_sequence_and_equal_within_lookahead(
    tail,
):
    """W_m ≤ W̄_m (equal up to the lookahead) ≤ the value of a check-in after every step."""
    model, values, horizon, lookahead = tail
    bounds = tail_upper_bounds(model, values, horizon, lookahead)
    exact = brute_force_rows(model, values, horizon)
    slack = tolerance(model, values, horizon)
    assert bounds.shape == (horizon + 1, model.num_states)
    within = min(lookahead, horizon) + 1
    np.testing.assert_allclose(bounds[:within], exact[:within], rtol=0, atol=slack)
    assert np.all(bounds >= exact - slack)
    T, R, gamma, _ = ref.model_arrays(model)
    observed = [ref.observed_backup(T, R, gamma, m, values) for m in range(horizon + 1)]
    assert np.all(bounds <= np.array(observed) + slack)  # never looser than a check-in per step


@FAST
@given(tails())
def test_beyond_the_lookahead_a_row_is_the_least_bound_over_one_extra_check_in(tail):
    model, values, horizon, lookahead = tail
    T, R, gamma, _ = ref.model_arrays(model)
    np.testing.assert_allclose(
        tail_upper_bounds(model, values, horizon, lookahead),
        ref.checkin_bound_rows(T, R, gamma, horizon, lookahead, values),
        rtol=0,
        atol=tolerance(model, values, horizon),
    )


@FAST
@given(tails())
def test_a_longer_lookahead_never_loosens_a_row(tail):
    model, values, horizon, lookahead = tail
    shorter = tail_upper_bounds(model, values, horizon, lookahead)
    longer = tail_upper_bounds(model, values, horizon, lookahead + 1)
    assert np.all(longer <= shorter + tolerance(model, values, horizon))


@FAST
@given(tails())
def test_a_prefix_bound_is_above_every_completion_of_the_prefix(tail):
    """R^τ(s, p) + γ^τ Σ T^τ(s'|s, p) W̄_{κ−τ}(s') ≥ Q(s, p c) for every completion c."""
    model, values, kappa, lookahead = tail
    T, R, gamma, _ = ref.model_arrays(model)
    bounds = tail_upper_bounds(model, values, kappa, lookahead)
    P, r = ref.composite_by_propagation(T, R, gamma, kappa)
    full = ref.q_from_values(P, r, gamma**kappa, values)  # (S, A^κ), first action leading
    slack = tolerance(model, values, kappa)
    for tau in range(kappa + 1):
        P_prefix, r_prefix = ref.composite_by_propagation(T, R, gamma, tau)
        prefix_bound = ref.q_from_values(P_prefix, r_prefix, gamma**tau, bounds[kappa - tau])
        best_completion = full.reshape(model.num_states, model.num_actions**tau, -1).max(axis=2)
        assert np.all(prefix_bound >= best_completion - slack), f'τ = {tau}'


@pytest.mark.parametrize('lookahead', [1, 2, 3])
def test_on_a_map_with_its_optimal_values(lookahead):
    """rover_4x7 at κ = 5 with V = U*: exact up to the lookahead, an upper bound beyond."""
    model = map_model('rover_4x7', kappa=5)
    optimal = solve(BranchAndBoundSolver(), model).values
    T, R, gamma, kappa = ref.model_arrays(model)
    bounds = tail_upper_bounds(model, optimal, kappa, lookahead)
    exact = [ref.sequence_backups(T, R, gamma, m, optimal).max(axis=1) for m in range(kappa + 1)]
    slack = tolerance(model, optimal, kappa)
    np.testing.assert_allclose(
        bounds, ref.checkin_bound_rows(T, R, gamma, kappa, lookahead, optimal), rtol=0, atol=slack
    )
    np.testing.assert_allclose(bounds[: lookahead + 1], exact[: lookahead + 1], rtol=0, atol=slack)
    assert np.all(bounds >= np.array(exact) - slack)
    assert np.any(bounds[lookahead + 1:] > np.array(exact[lookahead + 1:]) + slack)


@FAST
@given(tails())
def test_given_exact_rows_give_the_same_bounds(tail):
    model, values, horizon, lookahead = tail
    exact = open_loop_backups(model, min(lookahead, horizon), values)
    np.testing.assert_array_equal(
        tail_upper_bounds(model, values, horizon, lookahead, exact),
        tail_upper_bounds(model, values, horizon, lookahead),
    )


def test_tail_bounds_refuse_a_wrong_number_of_exact_rows():
    swap = np.array([[0.0, 1.0], [1.0, 0.0]])
    transitions = [sp.csr_matrix(swap), sp.identity(2, format='csr')]
    model = PSOMDP(transitions, np.zeros((2, 2)), kappa=2, discount=0.9)
    with pytest.raises(ValueError, match='exact must hold min'):
        tail_upper_bounds(model, np.zeros(2), horizon=3, lookahead=2, exact=[np.zeros(2)])
