"""bench/targets.py on synthetic records: each kind of target, the slope fit, the declared list."""

from __future__ import annotations

from bench.targets import (
    BeliefPlanningWithin,
    ContinueBeatsWaiting,
    evaluate_targets,
    ExactWithin,
    FasterThanNaive,
    LinearGrowth,
    log_log_slope,
    NaiveReaches,
    SameWithoutMisses,
    ScheduleCost,
    Speedup,
    TARGETS,
)
from bench_records import belief_run, loop_run, run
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


def test_continue_beats_waiting_needs_the_loss_and_the_margin():
    target = ContinueBeatsWaiting('missed', 'm', 6, 0.2, max_loss_percent=4, margin=80)
    good = loop_run('m', 6, {('continue', 0.2): 97.0, ('wait', 0.2): 10.0})
    result = target.evaluate([good])
    assert result['met'] and result['detail'] == (
        'continue 97.0 ± 1.0 (3.00 % below), wait 10.0 ± 1.0: 87.0 above'
    )
    lossy = loop_run('m', 6, {('continue', 0.2): 95.0, ('wait', 0.2): 10.0})
    close = loop_run('m', 6, {('continue', 0.2): 97.0, ('wait', 0.2): 20.0})
    assert not target.evaluate([lossy])['met'] and not target.evaluate([close])['met']
    assert target.evaluate([])['detail'] == 'not measured'


def test_same_without_misses_compares_every_loop_at_p_0():
    same = loop_run('a', 6, {('continue', 0.0): 50.0, ('wait', 0.0): 50.0})
    other = loop_run('b', 4, {('continue', 0.0): 50.0, ('wait', 0.0): 49.0})
    assert SameWithoutMisses('missed').evaluate([same])['met']
    result = SameWithoutMisses('missed').evaluate([same, other])
    assert not result['met'] and result['detail'] == '2 maps; not equal at b κ=4'
    assert not SameWithoutMisses('missed').evaluate([])['met']


def test_belief_planning_within_looks_at_the_slowest_belief():
    target = BeliefPlanningWithin('missed', 'big', 8, seconds=0.1)
    assert target.evaluate([belief_run('big', 8, [0.02, 0.09])])['met']
    result = target.evaluate([belief_run('big', 8, [0.02, 0.12])])
    assert not result['met'] and result['detail'].startswith('slowest 0.1200 s, median 0.0700 s')
    assert target.evaluate([belief_run('big', 6, [0.01])])['detail'] == 'not measured'
