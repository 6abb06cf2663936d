"""
Checks the bound tests share (test_upper_bounds, test_lower_bounds, test_bounds).

Orderings are checked on certified values: if the exact bound B and the exact U* satisfy
B ≥ U*, then B.certified_upper ≥ exact B ≥ exact U* ≥ U*.certified_lower, so a failure
proves a wrong bound or a wrong certificate (``SLACK`` only absorbs float rounding).
"""

from __future__ import annotations

import numpy as np
import reference as ref

TOLERANCE = 1e-7  # agreement with the reference transcriptions, relative to the value scale
SLACK = 1e-12


scale = ref.value_scale


def assert_at_least(upper, lower) -> None:
    """``upper ≥ lower`` elementwise, for certified arrays."""
    upper, lower = np.asarray(upper), np.asarray(lower)
    margin = SLACK * scale(np.concatenate([upper, lower]))
    worst = int(np.argmin(upper - lower))
    assert np.all(upper >= lower - margin), f'state {worst}: {upper[worst]!r} < {lower[worst]!r}'


def assert_upper_bound(bound, optimal) -> None:
    assert_at_least(bound.certified_upper, optimal.certified_lower)


def assert_lower_bound(bound, optimal) -> None:
    assert_at_least(optimal.certified_upper, bound.certified_lower)


def assert_matches(values, expected) -> None:
    np.testing.assert_allclose(values, expected, rtol=0.0, atol=TOLERANCE * scale(expected))


def assert_solves(bound, expected) -> None:
    """
    ``bound`` solves the equations whose exact solution is ``expected``.

    Within its own certificate (values ± error_bound), and that certificate is small.
    """
    ref.assert_certified(bound, expected, TOLERANCE)


def divisors(kappa: int) -> list:
    return [ell for ell in range(1, kappa + 1) if kappa % ell == 0]


def composable_sets(kappa: int) -> list:
    """Every composable B ⊆ {1..κ−1}, by the reference's reading of the condition."""
    candidates = range(1, kappa)
    sets = []
    for mask in range(1, 2 ** (kappa - 1)):
        times = [ell for i, ell in enumerate(candidates) if mask >> i & 1]
        if ref.is_composable(kappa, times):
            sets.append(times)
    return sets
