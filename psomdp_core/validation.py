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
