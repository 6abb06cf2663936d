"""
psomdp_core.bounds.lower_bounds (Section IV) against U* and against the paper's equations.

Orderings are checked on certified values (see bound_checks).
"""

from __future__ import annotations

from bound_checks import (
    assert_at_least,
    assert_lower_bound,
    assert_matches,
    assert_solves,
    scale,
    TOLERANCE,
)
from hypothesis import given, strategies as st
import numpy as np
from psomdp_core import NaiveSolver, PSOMDP, solve
from psomdp_core.bounds.lower_bounds import dilatory_lower_bound, restricted_suffix_lower_bound
import pytest
import reference as ref
from strategies import FAST, small_psomdps, suffixes, tiny_psomdps

# ----------------------------------------------------------------------------------------
# Lower bounds (Eq. (20), Lemma 7, the dilatory process)


@FAST
@given(model=small_psomdps(min_kappa=2), data=st.data())
def test_restricted_suffix_lower_bounds(model, data):
    suffix = suffixes(data, model)
    optimal = solve(NaiveSolver(), model)
    bound = restricted_suffix_lower_bound(model, suffix)
    assert_solves(bound, ref.restricted_suffix_values(model, suffix))
    assert_lower_bound(bound, optimal)
    # The bound is achieved by a real plan that ends in the suffix.
    assert bound.plans.shape == (model.num_states, model.kappa)
    np.testing.assert_array_equal(
        bound.plans[:, model.kappa - len(suffix):], np.tile(suffix, (model.num_states, 1))
    )
    assert_matches(ref.evaluate_plans(model, bound.plans), bound.values)


@FAST
@given(model=tiny_psomdps(min_kappa=2), data=st.data())
def test_restricted_suffix_q_values_bound_every_sequence_with_the_prefix(model, data):
    """Theorem 6: Q(s, (p suffix)) ≤ max over sequences with prefix p of Q*(s, ·)."""
    suffix = suffixes(data, model)
    bound = restricted_suffix_lower_bound(model, suffix, NaiveSolver(keep_q_values=True))
    q_restricted = ref.restricted_suffix_q_values(model, suffix)
    kept = bound.kept
    assert_matches(kept.q_values, q_restricted[kept.states, kept.codes])
    q_full = ref.optimal_q_values(model)
    prefix_best = q_full.reshape(model.num_states, -1, model.num_actions ** len(suffix)).max(
        axis=2
    )
    assert np.all(
        kept.q_values <= prefix_best[kept.states, kept.codes] + TOLERANCE * scale(q_full)
    )


@FAST
@given(model=small_psomdps(min_kappa=2, noop=True))
def test_dilatory_lower_bound_for_every_tau(model):
    optimal = solve(NaiveSolver(), model)
    previous = None
    for tau in range(1, model.kappa):
        bound = dilatory_lower_bound(model, tau)
        assert_solves(bound, ref.dilatory_values(model, tau))
        assert_matches(
            bound.values,
            restricted_suffix_lower_bound(model, [model.noop] * (model.kappa - tau)).values,
        )
        assert_lower_bound(bound, optimal)
        assert np.all(bound.plans[:, tau:] == model.noop)
        assert_matches(ref.evaluate_plans(model, bound.plans), bound.values)
        if previous is not None:  # waiting sooner is a restriction of waiting later
            assert_at_least(bound.certified_upper, previous.certified_lower)
        previous = bound


def test_dilatory_lower_bound_needs_a_noop():
    model = PSOMDP(np.array([np.eye(2), np.eye(2)[::-1]]), np.ones((2, 2)), kappa=3, discount=0.5)
    with pytest.raises(ValueError):
        dilatory_lower_bound(model, 1)


def test_lower_bounds_reject_bad_arguments():
    model = PSOMDP(
        np.array([np.eye(2), np.eye(2)]),
        np.array([[0.0, 1.0], [0.0, 1.0]]),
        kappa=3,
        discount=0.5,
        noop=0,
    )
    for tau in (0, 4, -1):
        with pytest.raises(ValueError):
            dilatory_lower_bound(model, tau)
    for suffix in ([0, 0, 0], [2], [-1]):
        with pytest.raises(ValueError):
            restricted_suffix_lower_bound(model, suffix)
    for suffix, shown in (([1.7], '1.7'), ([True], 'True')):  # [1.7] was the suffix [1]
        with pytest.raises(ValueError, match=f'suffix action {shown} is not an action index'):
            restricted_suffix_lower_bound(model, suffix)
    with pytest.raises(ValueError, match="suffix must be a sequence of action indices, got '01'"):
        restricted_suffix_lower_bound(model, '01')
