"""
Upper and lower bounds together: on the shipped maps, and lower never above upper.

Orderings are checked on certified values (see bound_checks).
"""

from __future__ import annotations

from bound_checks import (
    assert_at_least,
    assert_lower_bound,
    assert_upper_bound,
    divisors,
    scale,
    TOLERANCE,
)
from example_models import large_sparse_model, map_model
from hypothesis import given
import numpy as np
from psomdp_core import NaiveSolver, solve
from psomdp_core.bounds.lower_bounds import dilatory_lower_bound, restricted_suffix_lower_bound
from psomdp_core.bounds.upper_bounds import (
    announced_checkin_value,
    extra_checkin_upper_bound,
    omniscient_upper_bound,
    unannounced_checkin_value,
)
import pytest
import reference as ref
from strategies import FAST, small_psomdps

# ----------------------------------------------------------------------------------------
# The shipped maps


@pytest.mark.parametrize(
    'name, kappa', [('rover_4x7', 4), ('rover_4x7', 3), ('counterexample', 2), ('rover_6x11', 2)]
)
def test_bounds_on_maps(name, kappa):
    model = map_model(name, kappa=kappa)
    optimal = solve(NaiveSolver(), model)
    assert ref.certified_distance_to_optimum(model, optimal.values) <= optimal.error_bound + 1e-9
    for ell in divisors(kappa):
        assert_upper_bound(extra_checkin_upper_bound(model, ell), optimal)
    noop = model.action_names.index('noop')
    for tau in range(1, kappa):
        assert_lower_bound(restricted_suffix_lower_bound(model, [noop] * (kappa - tau)), optimal)
        announced = announced_checkin_value(model, tau, optimal)
        unannounced = unannounced_checkin_value(model, tau, optimal)
        margin = TOLERANCE * scale(optimal.values)
        assert np.all(announced >= unannounced - margin) and np.all(
            unannounced >= optimal.values - margin
        )


def test_bounds_on_a_large_sparse_model():
    model = large_sparse_model(kappa=2)
    optimal = solve(NaiveSolver(), model)
    omniscient = omniscient_upper_bound(model)
    assert_upper_bound(omniscient, optimal)
    distance = ref.certified_distance_to_optimum(model.with_kappa(1), omniscient.values)
    assert distance <= TOLERANCE * scale(omniscient.values)
    assert_lower_bound(restricted_suffix_lower_bound(model, [0]), optimal)
    announced = announced_checkin_value(model, 1, optimal)
    unannounced = unannounced_checkin_value(model, 1, optimal)
    margin = TOLERANCE * scale(optimal.values)
    assert np.all(announced >= unannounced - margin) and np.all(
        unannounced >= optimal.values - margin
    )


@FAST
@given(model=small_psomdps(min_kappa=2, noop=True))
def test_lower_bounds_never_exceed_the_upper_bounds(model):
    upper = min(
        (extra_checkin_upper_bound(model, ell) for ell in divisors(model.kappa)),
        key=lambda b: b.values.sum(),
    )
    for tau in range(1, model.kappa):
        assert_at_least(upper.certified_upper, dilatory_lower_bound(model, tau).certified_lower)
