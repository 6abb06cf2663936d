"""Solved policies on disk: the κ-step plan of every state, its values and certificates.

A policy file is an ``.npz`` archive with the arrays ``values`` (S,), ``policy`` (S, κ)
action indices, the scalars ``kappa``, ``discount``, ``solver``, ``bound_gap`` and
``fingerprint`` (``PSOMDP.fingerprint()`` of the model it was solved for) and, for grid
maps, ``cells`` (S, 2) with the (row, col) of each state.
"""

from __future__ import annotations

import os
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Union

import numpy as np

from psomdp_core.file_schema import check_keys, npz_scalar, read_npz_arrays
from psomdp_core.model import PSOMDP
from psomdp_core.solution import Solution

REQUIRED_KEYS = ("values", "policy", "kappa", "discount", "solver", "bound_gap", "fingerprint")
OPTIONAL_KEYS = ("cells",)
POLICY_FILE_MODE = 0o644  # readable by other users (e.g. a planner node), unlike mkstemp's 0o600

PathLike = Union[str, Path]


class PolicyMismatchError(ValueError):
    """A policy file that is malformed, or was solved for another model, κ or discount."""


@dataclass(frozen=True, eq=False)
class Policy:
    """The solved plan of a PSO-MDP.

    ``plans[s]`` is the κ-step action sequence to run after a check-in in state s and
    ``values[s]`` its value U*(s) (Eq. mdp:qvalue); the exact U* lies within
    ``values ± bound_gap``. ``fingerprint`` identifies the model (T, R, γ) and ``cells``
    holds the (row, col) of each state for grid maps, else None.
    """

    values: np.ndarray
    plans: np.ndarray
    kappa: int
    discount: float
    solver: str
    bound_gap: float
    fingerprint: str
    cells: Optional[np.ndarray] = None


def policy_from_solution(model: PSOMDP, solution: Solution, cells: Optional[np.ndarray] = None) -> Policy:
    """The policy of a full solve of ``model`` (plans of length κ for every state)."""
    expected = (model.num_states, model.kappa)
    if solution.plans.shape != expected:
        raise ValueError(f"solution plans must have shape (S, kappa) = {expected}, got {solution.plans.shape}")
    if cells is not None and np.shape(cells) != (model.num_states, 2):
        raise ValueError(f"cells must have shape (S, 2) = ({model.num_states}, 2), got {np.shape(cells)}")
    return Policy(
        values=np.asarray(solution.values, dtype=np.float64),
        plans=np.asarray(solution.plans, dtype=np.int64),
        kappa=model.kappa,
        discount=model.discount,
        solver=solution.solver,
        bound_gap=float(solution.error_bound),
        fingerprint=model.fingerprint(),
        cells=None if cells is None else np.asarray(cells, dtype=np.int64),
    )


def save_policy(path: PathLike, policy: Policy) -> None:
    """Write ``policy`` to ``path`` atomically: readers see the old file or the whole new one."""
    path = Path(path)
    arrays = dict(
        values=policy.values,
        policy=policy.plans,
        kappa=np.int64(policy.kappa),
        discount=np.float64(policy.discount),
        solver=np.str_(policy.solver),
        bound_gap=np.float64(policy.bound_gap),
        fingerprint=np.str_(policy.fingerprint),
    )
    if policy.cells is not None:
        arrays["cells"] = policy.cells
    try:
        descriptor, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as error:
        raise OSError(error.errno, error.strerror, str(path)) from error
    try:
        with os.fdopen(descriptor, "wb") as stream:
            os.fchmod(stream.fileno(), POLICY_FILE_MODE)
            np.savez(stream, **arrays)
            stream.flush()
            os.fsync(stream.fileno())
        os.replace(temporary, path)
    except BaseException:
        os.unlink(temporary)
        raise


def load_policy(path: PathLike, model: Optional[PSOMDP] = None) -> Policy:
    """The policy in ``path``, checked against ``model`` when given.

    Raises PolicyMismatchError when the file is not a well-formed policy, or when its
    number of states, κ, discount or model fingerprint differ from ``model``'s; OSError
    when it cannot be read.
    """
    path = Path(path)
    try:
        policy = _policy_from_arrays(read_npz_arrays(path))
    except ValueError as error:
        raise PolicyMismatchError(f"{path}: not a valid policy file: {error}") from None
    if model is not None:
        differences = _differences(policy, model)
        if differences:
            raise PolicyMismatchError(f"{path} was not solved for this problem: {'; '.join(differences)}")
    return policy


def _policy_from_arrays(arrays: dict) -> Policy:
    check_keys(arrays, required=REQUIRED_KEYS, optional=OPTIONAL_KEYS, what="the policy archive")
    values, plans = arrays["values"], arrays["policy"]
    if values.ndim != 1 or values.dtype.kind != "f":
        raise ValueError(f"values must be a 1-d float array, got {values.dtype} array of shape {values.shape}")
    kappa = npz_scalar(arrays["kappa"], "kappa", "iu")
    if plans.dtype.kind not in "iu" or plans.shape != (values.shape[0], kappa) or np.any(plans < 0):
        raise ValueError(
            f"policy must be non-negative action indices of shape (S, kappa) = ({values.shape[0]}, {kappa}), "
            f"got {plans.dtype} array of shape {plans.shape}"
        )
    cells = arrays.get("cells")
    if cells is not None and (cells.dtype.kind not in "iu" or cells.shape != (values.shape[0], 2)):
        raise ValueError(f"cells must be integers of shape (S, 2) = ({values.shape[0]}, 2), got shape {cells.shape}")
    return Policy(
        values=values,
        plans=plans.astype(np.int64),
        kappa=kappa,
        discount=npz_scalar(arrays["discount"], "discount", "f"),
        solver=npz_scalar(arrays["solver"], "solver", "U"),
        bound_gap=npz_scalar(arrays["bound_gap"], "bound_gap", "f"),
        fingerprint=npz_scalar(arrays["fingerprint"], "fingerprint", "U"),
        cells=None if cells is None else cells.astype(np.int64),
    )


def _differences(policy: Policy, model: PSOMDP) -> list:
    """What differs between ``policy`` and ``model``, one phrase each."""
    differences = []
    if policy.values.shape[0] != model.num_states:
        differences.append(f"{policy.values.shape[0]} states in the file, {model.num_states} in the model")
    if policy.kappa != model.kappa:
        differences.append(f"kappa {policy.kappa} in the file, {model.kappa} in the model")
    if policy.discount != model.discount:
        differences.append(f"discount {policy.discount} in the file, {model.discount} in the model")
    fingerprint = model.fingerprint()
    if policy.fingerprint != fingerprint:
        differences.append(
            f"model fingerprint {policy.fingerprint[:12]}… in the file, {fingerprint[:12]}… for the model "
            "(different transitions, rewards or discount)"
        )
    return differences
