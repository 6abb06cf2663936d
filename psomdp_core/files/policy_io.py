"""
Solved policies on disk: the plan of every state (per phase of a schedule), values, certificates.

A policy file is an ``.npz`` archive with the arrays ``values`` (S,), ``plans`` (S, κ)
action indices, the scalars ``kappa``, ``discount``, ``solver``, ``error_bound`` and
``fingerprint`` (``PSOMDP.fingerprint()`` of the model it was solved for) and, for grid
maps, ``cells`` (S, 2) with the (row, col) of each state. For a pass schedule of m > 1 gaps
``values`` is (m, S), ``plans`` (m, S, max gap) padded with −1 past each phase's gap, and
``schedule`` (m,) the gaps replaces ``kappa``. Files written before the keys were renamed
hold ``policy`` for ``plans`` and ``bound_gap`` for ``error_bound``; they are read as well
(:data:`OLD_KEYS`). Every array is checked on loading: shapes, finite values, actions within
the model's range.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import tempfile
from typing import Optional, Tuple

import numpy as np
from psomdp_core.files.file_schema import (
    check_keys,
    check_not_special_file,
    npz_scalar,
    PathLike,
    read_npz_arrays,
)
from psomdp_core.model import PSOMDP
from psomdp_core.solution import padded_plans, PhasePlans, Solution
from psomdp_core.validation import validated_discount, validated_kappa, validated_schedule

REQUIRED_KEYS = ('values', 'plans', 'discount', 'solver', 'error_bound', 'fingerprint')
PERIOD_KEYS = ('kappa', 'schedule')
"""A file holds exactly one: ``kappa`` if it is periodic, ``schedule`` for a pass schedule."""
OPTIONAL_KEYS = ('cells',)
OLD_KEYS = {'policy': 'plans', 'bound_gap': 'error_bound'}  # key in older files: key now
POLICY_FILE_MODE = 0o644  # readable by other users (e.g. a planner node), unlike mkstemp's 0o600


class PolicyMismatchError(ValueError):
    """Raised for a policy file that is malformed or was solved for another model, κ or γ."""


@dataclass(frozen=True, eq=False)
class Policy(PhasePlans):
    """
    The solved plan of a PSO-MDP, per phase of its pass schedule.

    ``phase_plans[i][s]`` is the g_i-step action sequence to run after a check-in of phase i
    in state s and ``phase_values[i, s]`` its value U_i(s) (Eq. (4); a periodic model has
    phase 0 only); the exact values lie within ``± error_bound``. ``fingerprint`` identifies
    the model (T, R, γ, and a schedule of several gaps) and ``cells`` holds the (row, col) of
    each state for grid maps, else None.
    """

    phase_values: np.ndarray
    phase_plans: Tuple[np.ndarray, ...]
    discount: float
    solver: str
    error_bound: float
    fingerprint: str
    cells: Optional[np.ndarray] = None


def policy_from_solution(
    model: PSOMDP, solution: Solution, cells: Optional[np.ndarray] = None
) -> Policy:
    """
    Return the policy of a full solve of ``model`` (plans of each phase's gap, every state).

    ``cells`` (S, 2) are the (row, col) of the states of a grid map. ValueError names plans or
    cells of the wrong shape.
    """
    expected = [(model.num_states, gap) for gap in model.schedule]
    shapes = [plans.shape for plans in solution.phase_plans]
    if shapes != expected and len(shapes) == 1 == len(expected):
        raise ValueError(
            f'solution plans must have shape (S, kappa) = {expected[0]}, got {shapes[0]}'
        )
    if shapes != expected:
        raise ValueError(
            f'solution plans must have the shapes (S, g_i) = {expected} of the schedule, '
            f'got {shapes}'
        )
    if cells is not None and (
        np.shape(cells) != (model.num_states, 2) or np.asarray(cells).dtype.kind not in 'iu'
    ):
        raise ValueError(
            f'cells must be integer (row, col) of shape (S, 2) = ({model.num_states}, 2), got '
            f'{np.asarray(cells).dtype} of shape {np.shape(cells)}'
        )
    return Policy(
        phase_values=np.asarray(solution.phase_values, dtype=np.float64),
        phase_plans=tuple(np.asarray(plans, dtype=np.int64) for plans in solution.phase_plans),
        discount=model.discount,
        solver=solution.solver,
        error_bound=float(solution.error_bound),
        fingerprint=model.fingerprint(),
        cells=None if cells is None else np.asarray(cells, dtype=np.int64),
    )


def save_policy(path: PathLike, policy: Policy) -> None:
    """
    Write ``policy`` to ``path`` atomically: readers see the old file or the whole new one.

    It raises ValueError (:func:`~psomdp_core.files.file_schema.check_not_special_file`) for an
    existing path that is not a regular file, and OSError when the file cannot be written.
    """
    path = Path(path)
    check_not_special_file(path)
    if len(policy.phase_plans) == 1:
        period = {'values': policy.values, 'plans': policy.plans, 'kappa': np.int64(policy.kappa)}
    else:
        period = {
            'values': policy.phase_values,
            'plans': padded_plans(policy.phase_plans),
            'schedule': np.asarray(policy.schedule, dtype=np.int64),
        }
    arrays = {
        **period,
        'discount': np.float64(policy.discount),
        'solver': np.str_(policy.solver),
        'error_bound': np.float64(policy.error_bound),
        'fingerprint': np.str_(policy.fingerprint),
    }
    if policy.cells is not None:
        arrays['cells'] = policy.cells
    try:
        descriptor, temporary = tempfile.mkstemp(
            dir=path.parent, prefix=f'.{path.name}.', suffix='.tmp'
        )
    except OSError as error:
        raise OSError(error.errno, error.strerror, str(path)) from error
    try:
        with os.fdopen(descriptor, 'wb') as stream:
            os.fchmod(stream.fileno(), POLICY_FILE_MODE)
            np.savez(stream, **arrays)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        os.unlink(temporary)
        raise


def load_policy(path: PathLike, model: Optional[PSOMDP] = None) -> Policy:
    """
    Return the policy in ``path``, checked against ``model`` when given.

    Raises PolicyMismatchError when the file is not a well-formed policy (a missing or
    unknown key, a shape, a non-finite value, an action outside the model's range), or
    when its number of states, κ or schedule, discount or model fingerprint differ from
    ``model``'s, and OSError when it cannot be read.
    """
    path = Path(path)
    try:
        policy = _policy_from_arrays(_current_keys(read_npz_arrays(path)))
    except ValueError as error:
        raise PolicyMismatchError(f'{path}: not a valid policy file: {error}') from None
    if model is not None:
        differences = _differences(policy, model)
        if differences:
            raise PolicyMismatchError(
                f'{path} was not solved for this problem: {"; ".join(differences)}'
            )
        largest = max(int(plans.max(initial=0)) for plans in policy.phase_plans)
        if largest >= model.num_actions:
            raise PolicyMismatchError(
                f'{path}: not a valid policy file: plans must hold actions in '
                f'[0, {model.num_actions}), got {largest}'
            )
    return policy


def _current_keys(arrays: dict) -> dict:
    """
    Return the arrays under today's keys.

    An older file's ``policy`` and ``bound_gap`` are renamed; a file that holds both an old and
    a new key raises ValueError.
    """
    renamed = {OLD_KEYS.get(key, key): value for key, value in arrays.items()}
    if len(renamed) != len(arrays):
        keys = ', '.join(sorted(arrays))
        raise ValueError(f'both old and new keys in the policy archive: {keys}')
    return renamed


def _policy_from_arrays(arrays: dict) -> Policy:
    check_keys(
        arrays,
        required=REQUIRED_KEYS,
        optional=(*PERIOD_KEYS, *OPTIONAL_KEYS),
        what='the policy archive',
    )
    if all(key in arrays for key in PERIOD_KEYS) or not any(key in arrays for key in PERIOD_KEYS):
        raise ValueError(f'the policy archive must hold one of {" or ".join(PERIOD_KEYS)}')
    if 'kappa' in arrays:
        kappa = validated_kappa(npz_scalar(arrays['kappa'], 'kappa', 'iu'))
        phase_values, phase_plans = _periodic_arrays(arrays['values'], arrays['plans'], kappa)
    else:
        phase_values, phase_plans = _schedule_arrays(arrays)
    num_states = phase_values.shape[1]
    cells = arrays.get('cells')
    if cells is not None and (cells.dtype.kind not in 'iu' or cells.shape != (num_states, 2)):
        raise ValueError(
            'cells must be integers of shape (S, 2) = '
            f'({num_states}, 2), got shape {cells.shape}'
        )
    if cells is not None:
        _check_fits_int64(cells, 'cells')
    error_bound = npz_scalar(arrays['error_bound'], 'error_bound', 'f')
    if not 0.0 <= error_bound < np.inf:
        raise ValueError(f'error_bound must be a finite number >= 0, got {error_bound}')
    return Policy(
        phase_values=phase_values,
        phase_plans=phase_plans,
        discount=validated_discount(npz_scalar(arrays['discount'], 'discount', 'f')),
        solver=npz_scalar(arrays['solver'], 'solver', 'U'),
        error_bound=error_bound,
        fingerprint=npz_scalar(arrays['fingerprint'], 'fingerprint', 'U'),
        cells=None if cells is None else cells.astype(np.int64),
    )


def _periodic_arrays(
    values: np.ndarray, plans: np.ndarray, kappa: int
) -> Tuple[np.ndarray, Tuple[np.ndarray, ...]]:
    """Return the phase values (1, S) and plans of a periodic file's ``values`` and ``plans``."""
    if values.ndim != 1 or values.dtype.kind != 'f':
        raise ValueError(
            f'values must be a 1-d float array, got {values.dtype} array of shape {values.shape}'
        )
    _check_finite(values)
    if (
        plans.dtype.kind not in 'iu'
        or plans.shape != (values.shape[0], kappa)
        or np.any(plans < 0)
    ):
        raise ValueError(
            'plans must be non-negative action indices of shape (S, kappa) = '
            f'({values.shape[0]}, {kappa}), got {plans.dtype} array of shape {plans.shape}'
        )
    _check_fits_int64(plans, 'plans')
    return values[None, :], (plans.astype(np.int64),)


def _schedule_arrays(arrays: dict) -> Tuple[np.ndarray, Tuple[np.ndarray, ...]]:
    """Return the phase values (m, S) and plans of a schedule file's arrays."""
    schedule_array = arrays['schedule']
    if schedule_array.ndim != 1 or schedule_array.dtype.kind not in 'iu':
        raise ValueError(
            'schedule must be a 1-d integer array, got a '
            f'{schedule_array.dtype} array of shape {schedule_array.shape}'
        )
    schedule = validated_schedule(schedule_array, 'schedule')
    values, plans = arrays['values'], arrays['plans']
    if values.ndim != 2 or values.shape[0] != len(schedule) or values.dtype.kind != 'f':
        raise ValueError(
            f'values must be a float array of shape (m, S) with m = {len(schedule)} phases, '
            f'got {values.dtype} array of shape {values.shape}'
        )
    _check_finite(values)
    expected = (len(schedule), values.shape[1], max(schedule))
    if plans.dtype.kind not in 'iu' or plans.shape != expected:
        raise ValueError(
            f'plans must be action indices of shape (m, S, max gap) = {expected}, '
            f'got {plans.dtype} array of shape {plans.shape}'
        )
    _check_fits_int64(plans, 'plans')
    for phase, gap in enumerate(schedule):
        if np.any(plans[phase, :, :gap] < 0) or np.any(plans[phase, :, gap:] != -1):
            raise ValueError(
                f'plans of phase {phase} must be non-negative action indices for its gap of '
                f'{gap} ticks, then -1'
            )
    unpadded = (plans[phase, :, :gap].astype(np.int64) for phase, gap in enumerate(schedule))
    return values, tuple(unpadded)


def _check_fits_int64(indices: np.ndarray, key: str) -> None:
    """
    Raise ValueError naming ``key`` and the value if integer ``indices`` do not fit in int64.

    uint64 values of 2^63 or more would wrap to negative numbers when cast (2^64 − 1 to −1).
    """
    largest = int(indices.max(initial=0))
    if largest > np.iinfo(np.int64).max:
        raise ValueError(f'{key} must be indices below 2^63, got {largest}')


def _check_finite(values: np.ndarray) -> None:
    """Raise ValueError naming the first non-finite value and its state."""
    bad = np.argwhere(~np.isfinite(values))
    if bad.size:
        where = bad[0]
        state = int(where[-1])
        raise ValueError(f'values must be finite, got {values[tuple(where)]} at state {state}')


def _differences(policy: Policy, model: PSOMDP) -> list:
    """Return what differs between ``policy`` and ``model``, one phrase each."""
    differences = []
    num_states = policy.phase_values.shape[1]
    if num_states != model.num_states:
        differences.append(f'{num_states} states in the file, {model.num_states} in the model')
    if policy.schedule != model.schedule:
        if len(policy.schedule) == 1 == model.num_phases:
            differences.append(f'kappa {policy.kappa} in the file, {model.kappa} in the model')
        else:
            differences.append(
                f'schedule {list(policy.schedule)} in the file, {list(model.schedule)} in the '
                'model'
            )
    if policy.discount != model.discount:
        differences.append(
            f'discount {policy.discount} in the file, {model.discount} in the model'
        )
    fingerprint = model.fingerprint()
    schedule_only = (
        policy.schedule != model.schedule
        and model.with_schedule(policy.schedule).fingerprint() == policy.fingerprint
    )
    if policy.fingerprint != fingerprint and not schedule_only:  # it covers the schedule
        differences.append(
            f'model fingerprint {policy.fingerprint[:12]}… in the '
            f'file, {fingerprint[:12]}… for the model '
            '(different transitions, rewards or discount)'
        )
    return differences
