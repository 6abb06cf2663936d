"""bench/phases.py: the scaling phase's run order and which failures rule a run out."""

from __future__ import annotations

import argparse

from bench.phases import dominating_failure, scaling_order, ScalingPlan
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
