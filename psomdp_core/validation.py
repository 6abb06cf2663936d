"""Checks of the scalar arguments users pass to models and solvers, with clear errors."""

from __future__ import annotations

import numbers

import numpy as np


def shown(value: object) -> str:
    """``repr`` of a value for an error message, numpy scalars shown as plain numbers."""
    return repr(value.item() if isinstance(value, np.generic) else value)


def validated_kappa(kappa: object) -> int:
    """κ as an int, or ValueError: it must be a positive integer."""
    if isinstance(kappa, bool) or not isinstance(kappa, numbers.Integral) or kappa < 1:
        raise ValueError(f'kappa must be a positive integer, got {shown(kappa)}')
    return int(kappa)


def validated_discount(discount: object) -> float:
    """γ as a float, or ValueError: it must lie in [0, 1)."""
    if isinstance(discount, bool) or not isinstance(discount, numbers.Real):
        raise ValueError(f'discount must be a number in [0, 1), got {shown(discount)}')
    if not (0.0 <= float(discount) < 1.0):
        raise ValueError(f'discount must lie in [0, 1), got {shown(discount)}')
    return float(discount)


def validated_tolerance(tolerance: object) -> float:
    """Return a solver tolerance as a float, or ValueError: it must be a positive finite number."""
    if (
        isinstance(tolerance, bool)
        or not isinstance(tolerance, numbers.Real)
        or not 0 < float(tolerance) < np.inf
    ):
        raise ValueError(f'tolerance must be a positive number, got {shown(tolerance)}')
    return float(tolerance)


def validated_count(name: str, value: object, minimum: int = 1) -> int:
    """Return an integer option of at least ``minimum``, or ValueError naming the option."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f'{name} must be an integer >= {minimum}, got {shown(value)}')
    return int(value)


def validated_probability(name: str, value: object) -> float:
    """Return a probability as a float, or ValueError naming the option: a number in [0, 1]."""
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Real)
        or not 0.0 <= float(value) <= 1.0
    ):
        raise ValueError(f'{name} must be a probability in [0, 1], got {shown(value)}')
    return float(value)


def validated_indices(indices: object, count: int, what: str) -> np.ndarray:
    """Return ``indices`` as int64, or raise ValueError naming the first one outside [0, count)."""
    indices = np.asarray(indices)
    if indices.dtype.kind not in 'iu':
        raise ValueError(f'{what} must be an integer index, got {indices.dtype} values')
    outside = (indices < 0) | (indices >= count)
    if outside.any():
        raise ValueError(f'{what} must lie in [0, {count}), got {int(indices[outside].flat[0])}')
    return indices.astype(np.int64)


def validated_plans(plans: object, num_states: int, kappa: int, num_actions: int) -> np.ndarray:
    """Return plans (S, κ) of actions as int64, or raise ValueError naming what is wrong."""
    plans = np.asarray(plans)
    expected = (num_states, kappa)
    if plans.shape != expected or plans.dtype.kind not in 'iu':
        raise ValueError(
            'plans must be integer actions of shape (S, kappa) = '
            f'{expected}, got {plans.dtype} array of shape {plans.shape}'
        )
    outside = (plans < 0) | (plans >= num_actions)
    if outside.any():
        raise ValueError(
            f'plan action must lie in [0, {num_actions}), got {int(plans[outside].flat[0])}: '
            f'plans hold the indices of actions in [0, {num_actions})'
        )
    return plans.astype(np.int64)
