"""Checks of the scalar arguments users pass to models and solvers, with clear errors."""

from __future__ import annotations

import math
import numbers
from typing import Iterable, Tuple

import numpy as np
from psomdp_core.solvers.sequences import LARGEST_CODE


REAL_KINDS = 'buif'
"""The numpy dtype kinds of real numbers (bool, int, uint, float): complex, strings, objects and
dates are not."""


SHOWN_CHARACTERS = 80
"""The most characters of a value an error message shows: a hostile message's 1 MB frame id
was written out whole in every warning (1.2 GB of logs from 14 s of goals)."""


def shown(value: object) -> str:
    """
    Return the ``repr`` of a value for an error message, showing numpy scalars as numbers.

    Beyond ``SHOWN_CHARACTERS``, its beginning and its length.
    """
    text = repr(value.item() if isinstance(value, np.generic) else value)
    if len(text) <= SHOWN_CHARACTERS:
        return text
    return f'{text[: SHOWN_CHARACTERS - 20]}… ({len(text)} characters)'


def as_float(value: numbers.Real) -> float:
    """
    Return a real number as a float; an integer too large for one is ±inf.

    A YAML integer of 400 digits is a Python int that ``float()`` refuses with OverflowError.
    """
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def is_real(value: object) -> bool:
    """Return whether ``value`` is a real number, not a bool (a numpy one too)."""
    return isinstance(value, numbers.Real) and not isinstance(value, (bool, np.bool_))


def is_finite_real(value: object) -> bool:
    """Return whether ``value`` is a real number (not a bool) whose float is finite."""
    return is_real(value) and math.isfinite(as_float(value))


def validated_kappa(kappa: object) -> int:
    """Return κ as an int; raise ValueError unless it is a positive integer."""
    if isinstance(kappa, bool) or not isinstance(kappa, numbers.Integral) or kappa < 1:
        raise ValueError(f'kappa must be a positive integer, got {shown(kappa)}')
    if kappa > LARGEST_CODE:
        raise ValueError(
            f'kappa must be at most 2^63 - 1 ticks (what 64-bit sequence codes hold), got {kappa}'
        )
    return int(kappa)


def validated_schedule(schedule: object, what: str = 'checkin_schedule') -> Tuple[int, ...]:
    """
    Return a pass schedule as a tuple of gaps, or raise ValueError naming ``what`` and the value.

    The schedule is a non-empty list, tuple or 1-d integer array of gaps in ticks between
    consecutive check-ins, each an integer >= 1 (no bools or floats), whose total fits in a
    64-bit integer like sequence codes and tick counts.
    """
    message = f'{what} must be a non-empty list of integers >= 1 (ticks between passes)'
    if isinstance(schedule, np.ndarray):
        if schedule.ndim != 1:
            raise ValueError(f'{message}, got an array of shape {schedule.shape}')
        schedule = schedule.tolist()
    if not isinstance(schedule, (list, tuple)) or not schedule:
        raise ValueError(f'{message}, got {shown(schedule)}')
    listed = f"[{', '.join(shown(gap) for gap in schedule)}]"
    for gap in schedule:
        if isinstance(gap, bool) or not isinstance(gap, numbers.Integral) or gap < 1:
            raise ValueError(f'{message}, got {listed}: {shown(gap)} is not one')
    gaps = tuple(int(gap) for gap in schedule)
    if sum(gaps) > LARGEST_CODE:
        raise ValueError(
            f'{what} must total at most 2^63 - 1 ticks (what 64-bit sequence codes hold), '
            f'got {listed}'
        )
    return gaps


def validated_period(kappa: object, schedule: object) -> Tuple[int, ...]:
    """
    Return the schedule that ``kappa`` or ``schedule`` gives (``kappa=K`` is the schedule (K,)).

    Raise ValueError unless exactly one of the two is given (not None), and ValueError naming
    the value when the given one is not a valid period or schedule.
    """
    if kappa is not None and schedule is not None:
        raise ValueError(
            f'give kappa or checkin_schedule, not both: got kappa {shown(kappa)} and '
            f'checkin_schedule {shown(schedule)}'
        )
    if schedule is not None:
        return validated_schedule(schedule)
    if kappa is None:
        raise ValueError('a check-in period is needed: give kappa or checkin_schedule')
    return (validated_kappa(kappa),)


def single_period(schedule: Tuple[int, ...], owner: str) -> int:
    """Return the one gap of ``schedule``; raise ValueError naming ``owner`` if it has several."""
    if len(schedule) > 1:
        raise ValueError(
            f'the {owner} has the pass schedule {list(schedule)}, not one check-in period '
            f'kappa (use {owner}.schedule)'
        )
    return schedule[0]


def validated_discount(discount: object) -> float:
    """Return γ as a float; raise ValueError unless it is a number in [0, 1)."""
    if isinstance(discount, bool) or not isinstance(discount, numbers.Real):
        raise ValueError(f'discount must be a number in [0, 1), got {shown(discount)}')
    if not (0.0 <= as_float(discount) < 1.0):
        raise ValueError(f'discount must lie in [0, 1), got {shown(discount)}')
    return float(discount)


def validated_tolerance(tolerance: object) -> float:
    """Return a solver tolerance as a float; raise ValueError unless it is positive and finite."""
    if (
        isinstance(tolerance, bool)
        or not isinstance(tolerance, numbers.Real)
        or not 0 < as_float(tolerance) < np.inf
    ):
        raise ValueError(f'tolerance must be a positive number, got {shown(tolerance)}')
    return float(tolerance)


def validated_count(name: str, value: object, minimum: int = 1) -> int:
    """Return an integer option as an int; raise ValueError naming it if below ``minimum``."""
    if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < minimum:
        raise ValueError(f'{name} must be an integer >= {minimum}, got {shown(value)}')
    return int(value)


def validated_probability(name: str, value: object) -> float:
    """Return a probability as a float; raise ValueError naming the option unless in [0, 1]."""
    if (
        isinstance(value, bool)
        or not isinstance(value, numbers.Real)
        or not 0.0 <= as_float(value) <= 1.0
    ):
        raise ValueError(f'{name} must be a probability in [0, 1], got {shown(value)}')
    return float(value)


def validated_indices(indices: object, count: int, what: str) -> np.ndarray:
    """Return ``indices`` as int64, or raise ValueError naming the first one outside [0, count)."""
    indices = np.asarray(indices)
    if indices.size == 0 and indices.dtype.kind in REAL_KINDS:  # np.asarray([]) is float
        return indices.astype(np.int64)
    if indices.dtype.kind not in 'iu':
        raise ValueError(f'{what} must be an integer index, got {indices.dtype} values')
    outside = (indices < 0) | (indices >= count)
    if outside.any():
        raise ValueError(f'{what} must lie in [0, {count}), got {int(indices[outside].flat[0])}')
    return indices.astype(np.int64)


def validated_values(values: object, count: int, name: str) -> np.ndarray:
    """Return ``count`` finite real values (one per state) as float64, or raise ValueError."""
    try:
        array = np.asarray(values)
    except (TypeError, ValueError):  # ragged nesting
        array = np.asarray(values, dtype=object)
    if array.dtype.kind not in REAL_KINDS or array.shape != (count,):
        raise ValueError(
            f'{name} must be {count} finite values (one per state), got a {array.dtype} array '
            f'of shape {array.shape}'
        )
    array = array.astype(np.float64)
    bad = np.flatnonzero(~np.isfinite(array))
    if bad.size:
        raise ValueError(f'{name}[{bad[0]}] is not finite: {shown(array[bad[0]])}')
    return array


def validated_actions(actions: object, num_actions: int, what: str) -> Tuple[int, ...]:
    """
    Return a sequence of action indices as ints, or raise ValueError naming ``what``.

    Each must be an integer (no bools, floats or strings) in [0, ``num_actions``).
    """
    if isinstance(actions, (str, bytes)) or not isinstance(actions, Iterable):
        raise ValueError(f'{what} must be a sequence of action indices, got {shown(actions)}')
    actions = tuple(actions)
    for action in actions:
        if (
            isinstance(action, bool)
            or not isinstance(action, numbers.Integral)
            or not 0 <= action < num_actions
        ):
            raise ValueError(
                f'{what} action {shown(action)} is not an action index in [0, {num_actions})'
            )
    return tuple(int(action) for action in actions)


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
