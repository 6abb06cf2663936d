"""The benchmark's pure parts on synthetic records: targets, tables, the README block, the
scaling order and the naive cost estimate (bench/targets.py, report.py, phases.py, runner.py)."""

from __future__ import annotations

import argparse

import pytest

from bench.phases import ScalingPlan, dominating_failure, scaling_order
from bench.records import compare_pairs
from bench.report import (
    BEGIN_MARKER,
    END_MARKER,
    cell_seconds,
    readme_block,
    scaling_table,
    update_readme,
)
from bench.runner import NaiveCostEstimate, Runner
from bench.targets import (
    TARGETS,
    ExactWithin,
    FasterThanNaive,
    LinearGrowth,
    NaiveReaches,
    Speedup,
    evaluate_targets,
    log_log_slope,
)


def run(map_name, kappa, method, total=1.0, peak=100.0, states=100, status='ok', **extra):
    record = {'map_name': map_name, 'kappa': kappa, 'method': method, 'discount_override': None,
              'status': status, 'timeout_seconds': 120.0, 'memory_limit_gib': 16.0}
    if status == 'ok':
        record.update(total_seconds=total, formulate_seconds=0.01, solve_seconds=total - 0.01,
                      peak_rss_mib=peak, rss_before_solve_mib=50.0, num_states=states,
                      num_actions=5, discount=0.95, start_value=1.5, error_bound=1e-10,
                      values=[1.0, 2.0], iterations=3, levels=[], repeats=1)
    return dict(record, **extra)


def test_faster_than_naive_counts_out_of_reach_naive_and_lists_the_rest():
    target = FasterThanNaive('paper', maps=('a', 'b'), kappas=(4, 5))
    records = [run('a', 4, 'naive', 2.0), run('a', 4, 'bnb', 1.0),
               run('a', 5, 'naive', status='timeout'), run('a', 5, 'bnb', 50.0),
               run('b', 4, 'naive', 1.0), run('b', 4, 'bnb', 4.0),
               run('b', 5, 'naive', status='skipped', skip_reason='budget'),
               run('b', 5, 'bnb', 1.0)]
    result = target.evaluate(records)
    assert not result['met']
    assert result['target'] == 'B&B faster than naive at every κ = 4, 5 on a, b'
    assert result['detail'] == ('smallest naive/B&B ratio 0.2×; not faster at b κ=4 (0.25×); '
                                'naive out of time or memory at a κ=5; '
                                'not both measured at 1 of 4: b κ=5')
    assert target.evaluate(records[:4])['met'] is False  # b is not measured at all
    assert FasterThanNaive('paper', maps=('a',), kappas=(4, 5)).evaluate(records[:4])['met']


def test_speedup_exact_within_and_naive_reaches():
    records = [run('m', 8, 'naive', 0.5), run('m', 8, 'bnb', 0.01, peak=3000.0),
               run('m', 9, 'naive', status='memory')]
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
        'target': 'naive reaches κ = 9 on m', 'met': False, 'detail': 'memory'}


def test_log_log_slope_recovers_powers():
    assert log_log_slope([10, 100, 1000], [3, 30, 300]) == pytest.approx(1.0)
    assert log_log_slope([10, 100, 1000], [1, 100, 10000]) == pytest.approx(2.0)


def test_linear_growth_needs_every_size_and_small_slopes():
    maps = ('s', 'm', 'l')
    states = {'s': 800, 'm': 2000, 'l': 8000}

    def records(power):
        return [run(name, kappa, 'bnb', total=(states[name] / 800) ** power,
                    peak=50 + 10 * states[name] / 800, states=states[name])
                for name in maps for kappa in (6, 8)]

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


def test_cells_and_the_scaling_table():
    assert cell_seconds(run('a', 4, 'naive', status='skipped', skip_reason='est. 23.0 GiB')) == \
        'skipped (est. 23.0 GiB)'
    assert cell_seconds(run('a', 4, 'naive', status='skipped', naive_estimate_mib=2048.0)) == \
        'skipped (est. 2.0 GiB)'
    assert cell_seconds(run('a', 4, 'bnb', status='timeout')) == 'timeout (> 120 s)'
    assert cell_seconds(run('a', 4, 'bnb', status='memory')) == 'out of memory (16 GiB cap)'
    records = [run('g', 6, 'naive', 2.0, peak=80.4, states=340),
               run('g', 6, 'bnb', 0.5, peak=111.6, states=340),
               run('g', 8, 'naive', status='timeout'), run('g', 8, 'bnb', 1.25, states=340)]
    assert scaling_table(records, ['g']) == '\n'.join([
        '| map | states | κ | naive s | B&B s | naive / B&B | naive peak MiB | B&B peak MiB |',
        '| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |',
        '| g | 340 | 6 | 2.00 | 0.500 | 4.0× | 80 | 112 |',
        '| g | 340 | 8 | timeout (> 120 s) | 1.25 | — | — | 100 |',
    ])


def results_document(records):
    machine = {'nproc': 2, 'cpu': 'cpu', 'memory_total_mib': 2048.0, 'platform': 'linux',
               'python': '3.11', 'numpy': '2', 'scipy': '1', 'load_average_at_start': [0.5]}
    settings = {'extension_seconds': 120.0, 'naive_memory_estimate': 'estimate',
                'paper_maps': ['rover_6x11'], 'extension_map': 'rover_6x11',
                'scaling': {'seed': 1, 'timeout_seconds': 120.0, 'budget_seconds': 480.0,
                            'required_kappas': [6, 8], 'maps': {'g': 'bench/runs/g.yaml'}}}
    return {'command': 'make bench', 'finished': '2026-12-15T01:00:00+00:00',
            'duration_seconds': 600.0, 'machine': machine, 'settings': settings,
            'targets': evaluate_targets(records), 'comparisons': compare_pairs(records),
            'runs': records}


def test_the_readme_block_holds_the_scaling_table_and_replaces_only_the_marked_block(tmp_path):
    records = [run('g', 6, 'naive', 2.0, states=340), run('g', 6, 'bnb', 0.5, states=340)]
    block = readme_block(results_document(records))
    assert block.startswith(BEGIN_MARKER) and block.endswith(END_MARKER)
    assert '| g | 340 | 6 | 2.00 | 0.500 | 4.0× | 100 | 100 |' in block
    assert '![Time and peak memory vs number of states](bench/scaling.png)' in block
    assert 'Fig. 4 redrawn' not in block  # no paper-map runs, no paper table
    assert 'All 1 pairs of methods that solved the same model agree' in block
    readme = tmp_path / 'README.md'
    readme.write_text(f'# t\n\nintro prose\n\n{BEGIN_MARKER}\nold\n{END_MARKER}\n\n## Next\n',
                      encoding='utf-8')
    update_readme(readme, block)
    assert readme.read_text(encoding='utf-8') == f'# t\n\nintro prose\n\n{block}\n\n## Next\n'
    readme.write_text('# no markers\n', encoding='utf-8')
    with pytest.raises(ValueError, match='has no <!-- bench:begin -->'):
        update_readme(readme, block)


def test_scaling_order_runs_required_periods_on_every_size_first():
    plan = ScalingPlan(sizes=(20, 30), kappas=(4, 6, 8), required_kappas=(6, 8))
    assert scaling_order(plan) == [(20, 6, True), (20, 8, True), (30, 6, True), (30, 8, True),
                                   (20, 4, False), (30, 4, False)]


def test_a_failure_rules_out_larger_maps_and_periods_only():
    runner = Runner(argparse.Namespace(timeout=900.0, memory_limit_gib=16.0))
    runner.shapes = {'small': (300, 5), 'large': (2000, 5)}
    runner.records = [run('small', 7, 'bnb', status='timeout', timeout_seconds=100.0)]
    assert dominating_failure(runner, 'large', 7, 'bnb', timeout=100.0) is runner.records[0]
    assert dominating_failure(runner, 'small', 8, 'bnb', timeout=60.0) is runner.records[0]
    assert dominating_failure(runner, 'small', 6, 'bnb', timeout=100.0) is None
    assert dominating_failure(runner, 'large', 7, 'naive', timeout=100.0) is None
    assert dominating_failure(runner, 'large', 7, 'bnb', timeout=200.0) is None


def test_the_naive_estimates_calibrate_on_large_enough_runs():
    estimate = NaiveCostEstimate(default_factor=3.0, calibration_mib=4.0,
                                 calibration_seconds=1.0)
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
