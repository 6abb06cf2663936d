"""bench/runner.py: the naive memory and time estimates and their calibration."""

from __future__ import annotations

from bench.runner import NaiveCostEstimate
from bench_records import run
import pytest


def test_the_naive_estimates_calibrate_on_large_enough_runs():
    estimate = NaiveCostEstimate(default_factor=3.0, calibration_mib=4.0, calibration_seconds=1.0)
    assert estimate.solve_seconds('naive', 100, 5, 8) is None
    small = run('a', 4, 'naive', total=0.5, peak=60.0, states=100)
    estimate.calibrate(small)
    assert estimate.factor == 3.0 and estimate.solve_seconds('naive', 100, 5, 8) is None
    array = NaiveCostEstimate.array_mib(1000, 5, 8)  # 596 MiB
    large = run('a', 8, 'naive', total=4.01, peak=50.0 + 2 * array, states=1000)
    estimate.calibrate(large)
    assert estimate.factor == pytest.approx(2.0)
    assert estimate.peak_mib(1000, 5, 9) == pytest.approx(50.0 + 2 * 5 * array)
    assert estimate.solve_seconds('naive', 2000, 5, 9) == pytest.approx(4.0 * 2 * 5)
    assert estimate.solve_seconds('naive-vi', 2000, 5, 9) is None
