"""Paths, constants and file makers shared by the core and ROS test trees (both import it)."""

from __future__ import annotations

import io
from pathlib import Path
import zipfile

import numpy as np

REPO_ROOT = Path(__file__).resolve().parent.parent
MAPS_DIRECTORY = REPO_ROOT / 'config' / 'maps'
Z_99 = 2.5758293035489004  # two-sided 99% normal quantile


def solved_small_map(kappa: int):
    """Return the 4x7 rover map at ``kappa`` and its policy, solved (no policy file)."""
    from psomdp_core.files.policy_cache import load_or_solve
    from psomdp_core.maps.gridworld import load_map

    grid = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=kappa)
    return grid, load_or_solve(grid.model, None, grid.cells)


def lying_archive(path, shape=(4_000_000_000,)):
    """Write an archive whose values.npy header claims ``shape`` doubles but holds 450."""
    header = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        header, {'descr': '<f8', 'fortran_order': False, 'shape': shape}
    )
    with zipfile.ZipFile(path, 'w') as archive:
        archive.writestr('values.npy', header.getvalue() + bytes(3600))
    return path
