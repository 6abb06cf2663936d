"""
A solved policy cached on disk: reused when it was solved for this model and κ, else re-solved.

The file format and its checks (fingerprint of T, R, γ; κ; discount) are
:mod:`psomdp_core.files.policy_io`'s; writing goes through its atomic ``save_policy``. A file
that is not a valid policy, however it is corrupt (a device, a truncated archive, an array
header that claims more data than the file holds), is re-solved like a mismatched one. The
default cache file of a map is named after the map, sanitised so that it stays in the cache
directory whatever the map's name (:func:`default_policy_path`).
"""

from __future__ import annotations

from dataclasses import dataclass
import hashlib
from pathlib import Path
import re
import time
from typing import Optional, Sequence, Union

import numpy as np
from psomdp_core import BranchAndBoundSolver, NaiveSolver, solve
from psomdp_core.files.policy_io import (
    load_policy,
    Policy,
    policy_from_solution,
    PolicyMismatchError,
    save_policy,
)
from psomdp_core.model import PSOMDP
from psomdp_core.progress import ProgressCallback

CACHE = 'cache'
SOLVED = 'solved'
CACHE_DIRECTORY = 'psomdp'
MAX_NAME_CHARACTERS = 64
MAX_SCHEDULE_CHARACTERS = 160
"""The most characters of a schedule's gaps in a cache file's name: with the longest map name,
its hash and the rest, 246 of the 255 a file name may have."""
UNSAFE_CHARACTERS = re.compile(r'[^A-Za-z0-9_-]+')
NAME_HASH_DIGITS = 8


def default_policy_path(home: Path, map_name: str, schedule: Sequence[int]) -> Path:
    """
    Return ``home``/psomdp/<name>_kappa<κ>.npz: a map's default cache file, always in that folder.

    For a pass schedule of several gaps, <name>_schedule<g0>-<g1>-….npz; where the gaps would
    take more than :data:`MAX_SCHEDULE_CHARACTERS`, <name>_schedule<n>gaps-<hash>.npz,
    the hash the first hex digits of the gaps' SHA-256 (the gaps in full made names too long
    for the file system: 120 gaps of 1–2 ticks, 261 characters, ended a node's configure).

    <name> is the map's name with every run of characters other than letters, digits, ``-``
    and ``_`` made one ``_`` (no separator, no ``..``), at most
    :data:`MAX_NAME_CHARACTERS` long; when that changed the name, the first hex digits of its
    SHA-256 follow, so that two names never share a file.
    """
    name = UNSAFE_CHARACTERS.sub('_', map_name).strip('_')[:MAX_NAME_CHARACTERS] or 'map'
    if name != map_name:
        name += '-' + hashlib.sha256(map_name.encode('utf-8')).hexdigest()[:NAME_HASH_DIGITS]
    gaps = '-'.join(str(int(gap)) for gap in schedule)
    if len(gaps) > MAX_SCHEDULE_CHARACTERS:
        digest = hashlib.sha256(gaps.encode('ascii')).hexdigest()[:NAME_HASH_DIGITS]
        gaps = f'{len(schedule)}gaps-{digest}'
    period = f'kappa{gaps}' if len(schedule) == 1 else f'schedule{gaps}'
    return Path(home) / CACHE_DIRECTORY / f'{name}_{period}.npz'


@dataclass(frozen=True)
class CachedPolicy:
    """
    A policy and where it came from.

    ``source`` is ``"cache"`` or ``"solved"``; ``rejected`` says why an existing file was
    not used, ``write_error`` why the fresh solve could not be cached (both None when not
    applicable); ``seconds`` is the solve time (0 for a cache hit).
    """

    policy: Policy
    source: str
    rejected: Optional[str] = None
    write_error: Optional[str] = None
    seconds: float = 0.0


def load_or_solve(
    model: PSOMDP,
    path: Optional[Union[str, Path]],
    cells: Optional[np.ndarray] = None,
    resolve_on_mismatch: bool = True,
    solver: Optional[Union[NaiveSolver, BranchAndBoundSolver]] = None,
    progress: Optional[ProgressCallback] = None,
) -> CachedPolicy:
    """
    Return the policy of ``model``: from ``path`` when it matches, else solved and written there.

    A file solved for another model, κ or discount (or not a policy file at all) is
    re-solved and overwritten when ``resolve_on_mismatch``, else its PolicyMismatchError
    propagates. With ``path`` None or empty it always solves and writes nothing. ``solver``
    defaults to branch and bound; ``progress`` gets the solver's reports
    (:mod:`psomdp_core.progress`). A file that cannot be written is reported in
    ``write_error``, not raised; OSError is raised when an existing file cannot be read.
    """
    path = Path(path) if path else None
    rejected = None
    if path is not None and path.exists():
        try:
            return CachedPolicy(policy=load_policy(path, model), source=CACHE)
        except PolicyMismatchError as error:
            if not resolve_on_mismatch:
                raise
            rejected = str(error)
    started = time.perf_counter()
    solver = solver if solver is not None else BranchAndBoundSolver()
    solution = solve(solver, model, progress=progress)
    policy = policy_from_solution(model, solution, cells)
    seconds = time.perf_counter() - started
    write_error = None
    if path is not None:
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            save_policy(path, policy)
        except OSError as error:
            write_error = f'cannot write {path}: {error.strerror or error}'
        except ValueError as error:  # not a regular file: never replaced
            write_error = str(error)
    return CachedPolicy(
        policy=policy, source=SOLVED, rejected=rejected, write_error=write_error, seconds=seconds
    )
