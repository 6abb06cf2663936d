"""
A planning problem read from a file: a grid map (``.yaml``/``.yml``) or a generic model (``.npz``).

A generic model archive holds ``T`` (A, S, S) with ``T[a, s, s2] = P(s2 | s, a)`` and
``R`` (S, A), and optionally the scalars ``discount``, ``kappa``, ``noop`` and
``start_state`` (default 0), the integer array ``checkin_schedule`` (m,) of the gaps between
passes (instead of ``kappa``) and the string arrays ``state_names`` (S,) and
``action_names`` (A,).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Sequence, Tuple

import numpy as np
from psomdp_core.files.file_schema import (
    check_keys,
    check_regular_file,
    npz_scalar,
    PathLike,
    read_npz_arrays,
)
from psomdp_core.maps.gridworld import GridWorld, load_map, MapFileError
from psomdp_core.model import PSOMDP
from psomdp_core.validation import REAL_KINDS, validated_discount, validated_period

MAP_SUFFIXES = ('.yaml', '.yml')
MODEL_SUFFIX = '.npz'
MODEL_ARRAYS = ('T', 'R')
MODEL_SCALAR_KINDS = {
    'discount': 'fiu',
    'kappa': 'iu',
    'noop': 'iu',
    'start_state': 'iu',
}  # numpy dtype kinds
MODEL_NAMES = ('state_names', 'action_names')
MODEL_SCHEDULE = 'checkin_schedule'


class ProblemFileError(ValueError):
    """Raised for a problem file that cannot be read; the message names the file and the fault."""


@dataclass(frozen=True)
class Problem:
    """
    A PSO-MDP, the state planning starts from, and where it came from.

    ``grid`` is the map when the problem is a grid world, else None.
    """

    model: PSOMDP
    grid: Optional[GridWorld]
    start_state: int
    source: Path

    @property
    def inputs(self) -> Tuple[Path, ...]:
        """Return every file the problem was read from (with an occupancy map's YAML and image)."""
        return (self.source,) if self.grid is None else self.grid.sources


def load_problem(
    path: PathLike,
    kappa: Optional[int] = None,
    discount: Optional[float] = None,
    schedule: Optional[Sequence[int]] = None,
) -> Problem:
    """
    Return the problem in ``path``; the arguments given override the file's values.

    ``kappa`` or ``schedule`` (not both) replaces the file's ``kappa`` or
    ``checkin_schedule``. Raises ProblemFileError for a file that is not a valid problem,
    ValueError for a bad override, OSError when the file cannot be read.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in MAP_SUFFIXES + (MODEL_SUFFIX,) and path.exists():
        try:
            check_regular_file(path)  # a directory is that, whatever its name
        except ValueError as error:
            raise ProblemFileError(f'{path}: {error}') from None
    if suffix in MAP_SUFFIXES:
        try:
            grid = load_map(path, kappa=kappa, discount=discount, schedule=schedule)
        except MapFileError as error:
            raise ProblemFileError(str(error)) from error
        return Problem(model=grid.model, grid=grid, start_state=grid.start_state, source=path)
    if suffix == MODEL_SUFFIX:
        return _load_model_problem(path, kappa, discount, schedule)
    raise ProblemFileError(
        f'{path}: unknown problem file type {path.suffix!r} (expected '
        f'{", ".join(MAP_SUFFIXES)} or {MODEL_SUFFIX})'
    )


def _load_model_problem(
    path: Path,
    kappa: Optional[int],
    discount: Optional[float],
    schedule: Optional[Sequence[int]],
) -> Problem:
    given = None if kappa is None and schedule is None else validated_period(kappa, schedule)
    discount = None if discount is None else validated_discount(discount)
    try:
        return Problem(
            source=path, grid=None, **_model_and_start(read_npz_arrays(path), given, discount)
        )
    except ValueError as error:
        raise ProblemFileError(f'{path}: {error}') from None


def _model_and_start(
    arrays: dict, schedule: Optional[Tuple[int, ...]], discount: Optional[float]
) -> dict:
    """
    Return the PSOMDP and start state of the arrays of a model archive.

    ``schedule`` and ``discount``, when not None, replace the file's. ValueError names the
    bad array.
    """
    check_keys(
        arrays,
        required=MODEL_ARRAYS,
        optional=(*MODEL_SCALAR_KINDS, MODEL_SCHEDULE, *MODEL_NAMES),
        what='the model archive',
    )
    for key in MODEL_ARRAYS:
        if arrays[key].dtype.kind not in REAL_KINDS:
            raise ValueError(
                f'{key} must be an array of real numbers, got a {arrays[key].dtype} array of '
                f'shape {arrays[key].shape}'
            )
    scalars = {
        key: npz_scalar(arrays[key], key, kinds)
        for key, kinds in MODEL_SCALAR_KINDS.items()
        if key in arrays
    }
    file_schedule = None
    if 'kappa' in scalars or MODEL_SCHEDULE in arrays:
        file_schedule = validated_period(scalars.get('kappa'), _schedule(arrays))
    file_discount = validated_discount(scalars['discount']) if 'discount' in scalars else None
    schedule = schedule if schedule is not None else file_schedule
    discount = discount if discount is not None else file_discount
    if schedule is None:
        raise ValueError(f"no 'kappa' or {MODEL_SCHEDULE!r} in the file and none given")
    if discount is None:
        raise ValueError("no 'discount' in the file and none given")
    model = PSOMDP(
        arrays['T'],
        arrays['R'],
        schedule=schedule,
        discount=discount,
        noop=scalars.get('noop'),
        **{key: _names(arrays[key], key) for key in MODEL_NAMES if key in arrays},
    )
    start_state = scalars.get('start_state', 0)
    if not 0 <= start_state < model.num_states:
        raise ValueError(
            f'start_state must be a state index in [0, {model.num_states}), got {start_state!r}'
        )
    return {'model': model, 'start_state': start_state}


def _schedule(arrays: dict) -> Optional[list]:
    """Return the archive's ``checkin_schedule`` as a list of integers, None when it has none."""
    if MODEL_SCHEDULE not in arrays:
        return None
    array = arrays[MODEL_SCHEDULE]
    if array.ndim != 1 or array.dtype.kind not in 'iu':
        raise ValueError(
            f'{MODEL_SCHEDULE} must be a 1-d integer array, got a {array.dtype} array of '
            f'shape {array.shape}'
        )
    return array.tolist()


def _names(array: np.ndarray, key: str) -> tuple:
    if array.ndim != 1 or array.dtype.kind != 'U':
        raise ValueError(
            f'{key} must be a 1-d array of strings, got a '
            f'{array.dtype} array of shape {array.shape}'
        )
    return tuple(array.tolist())
