"""Paths and constants shared by the core and ROS test trees (importable from both)."""

from __future__ import annotations

from pathlib import Path

REPO_ROOT = Path(__file__).resolve().parent.parent
MAPS_DIRECTORY = REPO_ROOT / 'config' / 'maps'
Z_99 = 2.5758293035489004  # two-sided 99% normal quantile
