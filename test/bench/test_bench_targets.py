"""bench/targets.py on synthetic records: each kind of target, the slope fit, the declared list."""

from __future__ import annotations

from bench.targets import (
    evaluate_targets,
    ExactWithin,
    FasterThanNaive,
    LinearGrowth,
    log_log_slope,
    NaiveReaches,
    ScheduleCost,
    Speedup,
    TARGETS,
)
from bench_records import run
import pytest


def test_faster_than_naive_counts_out_of_reach_naive_and_lists_the_rest():
    target = FasterThanNaive('paper', maps=('a', 'b'), kappas=(4, 5))
    records = [
        run('a', 4, 'naive', 2.0),
        run('a', 4, 'bnb', 1.0),
        run('a', 5, 'naive', status='timeout'),
        run('a', 5, 'bnb', 50.0),
        run('b', 4, 'naive', 1.0),
        run('b', 4, 'bnb', 4.0),
        run('b', 5, 'naive', status='skipped', skip_reason='budget'),
        run('b', 5, 'bnb', 1.0),
    ]
    result = target.evaluate(records)
    assert not result['met']
    assert result['target'] == 'B&B faster than naive at every κ = 4, 5 on a, b'
    assert result['detail'] == (
        'smallest naive/B&B ratio 0.2×; not faster at b κ=4 (0.25×); '
        'naive out of time or memory at a κ=5; '
        'not both measured at 1 of 4: b κ=5'
    )
    assert target.evaluate(records[:4])['met'] is False  # b is not measured at all
    assert FasterThanNaive('paper', maps=('a',), kappas=(4, 5)).evaluate(records[:4])['met']


def test_speedup_exact_within_and_naive_reaches():
    records = [
        run('m', 8, 'naive', 0.5),
        run('m', 8, 'bnb', 0.01, peak=3000.0),
        run('m', 9, 'naive', status='memory'),
    ]
    assert Speedup('paper', 'm', 8, at_least=50).evaluate(records)['met']
    assert not Speedup('paper', 'm', 8, at_least=51).evaluate(records)['met']
    assert Speedup('paper', 'm', 9, at_least=2).evaluate(records)['detail'] == 'not measured'
    within = ExactWithin('paper', 'm', 8, seconds=1, peak_mib=4096).evaluate(records)
    assert within['met'] and within['target'] == 'κ = 8 on m exactly in < 1 s and < 4 GiB peak'
    assert within['detail'] == '0.010 s, 3000 MiB peak, error bound 1.0e-10'
    assert not ExactWithin('paper', 'm', 8, seconds=None, peak_mib=2048).evaluate(records)['met']
    assert not ExactWithin('paper', 'm', 8, seconds=0.01, peak_mib=4096).evaluate(records)['met']
    assert NaiveReaches('paper', 'm', 8).evaluate(records)['met']
    assert NaiveReaches('paper', 'm', 9).evaluate(records) == {
        'target': 'naive reaches κ = 9 on m',
        'met': False,
        'detail': 'memory',
    }


def test_log_log_slope_recovers_powers():
    assert log_log_slope([10, 100, 1000], [3, 30, 300]) == pytest.approx(1.0)
    assert log_log_slope([10, 100, 1000], [1, 100, 10000]) == pytest.approx(2.0)


def test_linear_growth_needs_every_size_and_small_slopes():
    maps = ('s', 'm', 'l')
    states = {'s': 800, 'm': 2000, 'l': 8000}

    def records(power):
        return [
            run(
                name,
                kappa,
                'bnb',
                total=(states[name] / 800) ** power,
                peak=50 + 10 * states[name] / 800,
                states=states[name],
            )
            for name in maps
            for kappa in (6, 8)
        ]

    target = LinearGrowth('scaling', maps=maps, kappas=(6, 8), max_slope=1.2)
    linear = target.evaluate(records(1.0))
    assert linear['met']
    assert 'κ=6 B&B: time slope 1.00, memory slope 1.00 (3 of 3 sizes)' in linear['detail']
    assert 'κ=8 naive: not measured' in linear['detail']
    assert not target.evaluate(records(1.5))['met']
    assert not target.evaluate(records(1.0)[:4])['met']  # l only at κ = 6


def test_targets_are_declared_once_and_all_evaluate():
    results = evaluate_targets([run('rover_6x11', 8, 'bnb')])
    assert len(results) == len(TARGETS)
    assert all(set(result) == {'target', 'met', 'detail'} for result in results)
    assert not any(result['met'] for result in results)


def test_a_schedule_costs_about_the_sum_of_its_one_gap_solves():
    target = ScheduleCost('schedule', 'grid', gaps=(4, 8, 6), at_most=1.25)
    one_gap = [run('grid', gap, 'bnb', total + 0.01) for gap, total in ((4, 1), (8, 2), (6, 1))]
    cheap = target.evaluate([run('grid', '4,8,6', 'bnb', 4.51), *one_gap])
    assert cheap['met'] and cheap['detail'].endswith('= 4.00 s: 1.12×')
    assert cheap['target'] == (
        'B&B on the schedule [4,8,6] of grid costs at most 1.25× the sum of its one-gap solves'
    )
    assert not target.evaluate([run('grid', '4,8,6', 'bnb', 5.21), *one_gap])['met']
    missing = target.evaluate([run('grid', '4,8,6', 'bnb', 1.0), *one_gap[:2]])
    assert (missing['met'], missing['detail']) == (False, 'not measured')
