"""
Solved policies on disk: the κ-step plan of every state, its values and certificates.

A policy file is an ``.npz`` archive with the arrays ``values`` (S,), ``plans`` (S, κ)
action indices, the scalars ``kappa``, ``discount``, ``solver``, ``error_bound`` and
``fingerprint`` (``PSOMDP.fingerprint()`` of the model it was solved for) and, for grid
maps, ``cells`` (S, 2) with the (row, col) of each state. Files written before the keys
were renamed hold ``policy`` for ``plans`` and ``bound_gap`` for ``error_bound``; they are
read as well (:data:`OLD_KEYS`). Every array is checked on loading: shapes, finite values,
actions within the model's range.
"""

from __future__ import annotations

from dataclasses import dataclass
import os
from pathlib import Path
import tempfile
from typing import Optional

import numpy as np
from psomdp_core.files.file_schema import (
    check_keys,
    check_not_special_file,
    npz_scalar,
    PathLike,
    read_npz_arrays,
)
from psomdp_core.model import PSOMDP
from psomdp_core.solution import Solution
from psomdp_core.validation import validated_discount, validated_kappa

REQUIRED_KEYS = ('values', 'plans', 'kappa', 'discount', 'solver', 'error_bound', 'fingerprint')
OPTIONAL_KEYS = ('cells',)
OLD_KEYS = {'policy': 'plans', 'bound_gap': 'error_bound'}  # key in older files: key now
POLICY_FILE_MODE = 0o644  # readable by other users (e.g. a planner node), unlike mkstemp's 0o600


class PolicyMismatchError(ValueError):
    """A policy file that is malformed, or was solved for another model, κ or discount."""


@dataclass(frozen=True, eq=False)
class Policy:
    """
    The solved plan of a PSO-MDP.

    ``plans[s]`` is the κ-step action sequence to run after a check-in in state s and
    ``values[s]`` its value U*(s) (Eq. (4)); the exact U* lies within
    ``values ± error_bound``. ``fingerprint`` identifies the model (T, R, γ) and ``cells``
    holds the (row, col) of each state for grid maps, else None.
    """

    values: np.ndarray
    plans: np.ndarray
    kappa: int
    discount: float
    solver: str
    error_bound: float
    fingerprint: str
    cells: Optional[np.ndarray] = None


def policy_from_solution(
    model: PSOMDP, solution: Solution, cells: Optional[np.ndarray] = None
) -> Policy:
    """Return the policy of a full solve of ``model`` (plans of length κ for every state)."""
    expected = (model.num_states, model.kappa)
    if solution.plans.shape != expected:
        raise ValueError(
            f'solution plans must have shape (S, kappa) = {expected}, got {solution.plans.shape}'
        )
    if cells is not None and np.shape(cells) != (model.num_states, 2):
        raise ValueError(
            f'cells must have shape (S, 2) = ({model.num_states}, 2), got {np.shape(cells)}'
        )
    return Policy(
        values=np.asarray(solution.values, dtype=np.float64),
        plans=np.asarray(solution.plans, dtype=np.int64),
        kappa=model.kappa,
        discount=model.discount,
        solver=solution.solver,
        error_bound=float(solution.error_bound),
        fingerprint=model.fingerprint(),
        cells=None if cells is None else np.asarray(cells, dtype=np.int64),
    )


def save_policy(path: PathLike, policy: Policy) -> None:
    """
    Write ``policy`` to ``path`` atomically: readers see the old file or the whole new one.

    ValueError (see :func:`~psomdp_core.files.file_schema.check_output_target`) for a path that is
    not a regular file.
    """
    path = Path(path)
    check_not_special_file(path)
    arrays = {
        'values': policy.values,
        'plans': policy.plans,
        'kappa': np.int64(policy.kappa),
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
    when its number of states, κ, discount or model fingerprint differ from ``model``'s;
    OSError when it cannot be read.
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
        if np.any(policy.plans >= model.num_actions):
            raise PolicyMismatchError(
                f'{path}: not a valid policy file: plans must hold actions in '
                f'[0, {model.num_actions}), got {int(policy.plans.max())}'
            )
    return policy


def _current_keys(arrays: dict) -> dict:
    """
    Return the arrays under today's keys.

    An older file's ``policy`` and ``bound_gap`` renamed.
    """
    renamed = {OLD_KEYS.get(key, key): value for key, value in arrays.items()}
    if len(renamed) != len(arrays):
        keys = ', '.join(sorted(arrays))
        raise ValueError(f'both old and new keys in the policy archive: {keys}')
    return renamed


def _policy_from_arrays(arrays: dict) -> Policy:
    check_keys(arrays, required=REQUIRED_KEYS, optional=OPTIONAL_KEYS, what='the policy archive')
    values, plans = arrays['values'], arrays['plans']
    if values.ndim != 1 or values.dtype.kind != 'f':
        raise ValueError(
            f'values must be a 1-d float array, got {values.dtype} array of shape {values.shape}'
        )
    if not np.all(np.isfinite(values)):
        raise ValueError(
            f'values must be finite, got {values[~np.isfinite(values)][0]} at state '
            f'{int(np.flatnonzero(~np.isfinite(values))[0])}'
        )
    kappa = validated_kappa(npz_scalar(arrays['kappa'], 'kappa', 'iu'))
    if (
        plans.dtype.kind not in 'iu'
        or plans.shape != (values.shape[0], kappa)
        or np.any(plans < 0)
    ):
        raise ValueError(
            'plans must be non-negative action indices of shape (S, kappa) = '
            f'({values.shape[0]}, {kappa}), got {plans.dtype} array of shape {plans.shape}'
        )
    cells = arrays.get('cells')
    if cells is not None and (cells.dtype.kind not in 'iu' or cells.shape != (values.shape[0], 2)):
        raise ValueError(
            'cells must be integers of shape (S, 2) = '
            f'({values.shape[0]}, 2), got shape {cells.shape}'
        )
    error_bound = npz_scalar(arrays['error_bound'], 'error_bound', 'f')
    if not 0.0 <= error_bound < np.inf:
        raise ValueError(f'error_bound must be a finite number >= 0, got {error_bound}')
    return Policy(
        values=values,
        plans=plans.astype(np.int64),
        kappa=kappa,
        discount=validated_discount(npz_scalar(arrays['discount'], 'discount', 'f')),
        solver=npz_scalar(arrays['solver'], 'solver', 'U'),
        error_bound=error_bound,
        fingerprint=npz_scalar(arrays['fingerprint'], 'fingerprint', 'U'),
        cells=None if cells is None else cells.astype(np.int64),
    )


def _differences(policy: Policy, model: PSOMDP) -> list:
    """List what differs between ``policy`` and ``model``, one phrase each."""
    differences = []
    if policy.values.shape[0] != model.num_states:
        differences.append(
            f'{policy.values.shape[0]} states in the file, {model.num_states} in the model'
        )
    if policy.kappa != model.kappa:
        differences.append(f'kappa {policy.kappa} in the file, {model.kappa} in the model')
    if policy.discount != model.discount:
        differences.append(
            f'discount {policy.discount} in the file, {model.discount} in the model'
        )
    fingerprint = model.fingerprint()
    if policy.fingerprint != fingerprint:
        differences.append(
            f'model fingerprint {policy.fingerprint[:12]}… in the '
            f'file, {fingerprint[:12]}… for the model '
            '(different transitions, rewards or discount)'
        )
    return differences
