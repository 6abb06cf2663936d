"""bench/runner.py: the naive memory and time estimates and their calibration, rounds of runs."""

from __future__ import annotations

import argparse

from bench.runner import NaiveCostEstimate, Runner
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


def test_rounds_of_slow_runs_are_played_only_when_every_round_is_asked_for(monkeypatch):
    runner = Runner(argparse.Namespace(timeout=900.0, memory_limit_gib=16.0, rounds=5))
    solve_times = iter([3.0, 2.0, 4.0, 1.0, 5.0, 6.0, 2.0])
    measured = []

    def measure(map_name, kappa, method, discount=None, timeout=None):
        measured.append(kappa)
        total = next(solve_times)
        return dict(run(map_name, kappa, method, total), solve_seconds=total)

    monkeypatch.setattr(runner, 'measure', measure)
    kept = runner.run_rounds('g', [('4,8', 'bnb'), (4, 'bnb')], rounds=3, every_round=True)
    assert measured == ['4,8', 4] * 3
    assert [(record['kappa'], record['solve_seconds'], record['rounds']) for record in kept] == [
        ('4,8', 3.0, 3),
        (4, 1.0, 3),
    ]
    measured.clear()
    runner.run_alternating('g', 6, ['bnb'], rounds=3)
    assert measured == [6]  # a run over a second is not repeated
