"""bench/phases.py: the scaling phase's run order and which failures rule a run out."""

from __future__ import annotations

import argparse

from bench.phases import dominating_failure, run_scaling_pair, scaling_order, ScalingPlan
from bench.runner import Runner
from bench_records import run


def test_scaling_order_runs_required_periods_on_every_size_first():
    plan = ScalingPlan(sizes=(20, 30), kappas=(4, 6, 8), required_kappas=(6, 8))
    assert scaling_order(plan) == [
        (20, 6, True),
        (20, 8, True),
        (30, 6, True),
        (30, 8, True),
        (20, 4, False),
        (30, 4, False),
    ]


def test_a_failure_rules_out_larger_maps_and_periods_only():
    runner = Runner(argparse.Namespace(timeout=900.0, memory_limit_gib=16.0))
    runner.shapes = {'small': (300, 5), 'large': (2000, 5)}
    runner.records = [run('small', 7, 'bnb', status='timeout', timeout_seconds=100.0)]
    assert dominating_failure(runner, 'large', 7, 'bnb', timeout=100.0) is runner.records[0]
    assert dominating_failure(runner, 'small', 8, 'bnb', timeout=60.0) is runner.records[0]
    assert dominating_failure(runner, 'small', 6, 'bnb', timeout=100.0) is None
    assert dominating_failure(runner, 'large', 7, 'naive', timeout=100.0) is None
    assert dominating_failure(runner, 'large', 7, 'bnb', timeout=200.0) is None


class RecordingRunner(Runner):
    """A runner that records which runs it was asked for instead of measuring them."""

    def __init__(self, rounds: int) -> None:
        super().__init__(
            argparse.Namespace(
                timeout=900.0, memory_limit_gib=16.0, rounds=rounds, scaling_budget=1e9,
                scaling_timeout=900.0,
            )
        )
        self.asked = []

    def measure(self, map_name, kappa, method, discount=None, timeout=None):
        self.asked.append((map_name, kappa, method))
        return run(map_name, kappa, method, total_seconds=100.0, solve_seconds=99.0)


def test_the_speedup_pair_plays_every_round_however_long_and_others_one():
    plan = ScalingPlan(
        sizes=(), kappas=(6,), required_kappas=(6,), slow_kappas=(6, 8), slow_sizes=(20,),
        slow_methods=('bnb', 'bnb-2workers'), speedup_pair=(20, 8), speedup_rounds=3,
    )
    runner = RecordingRunner(rounds=10)
    runner.shapes = {'random_20x20': (300, 5)}
    for kappa, rounds in ((6, None), (8, 3)):
        run_scaling_pair(
            runner, plan, 'random_20x20', kappa, None, 0.99, plan.slow_methods, 900.0, rounds
        )
    pairs = [(kappa, method) for _, kappa, method in runner.asked]
    assert pairs == [(6, 'bnb'), (6, 'bnb-2workers')] + [(8, 'bnb'), (8, 'bnb-2workers')] * 3
    kept = [record for record in runner.records if record['kappa'] == 8]
    assert [record['rounds'] for record in kept] == [3, 3]
