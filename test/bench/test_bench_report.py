"""bench/report.py: cells, the scaling table, and the generated section of docs/benchmark.md."""

from __future__ import annotations

import json

from bench.machine import source_line, source_revision
from bench.records import compare_pairs
from bench.report import (
    BEGIN_MARKER,
    BENCHMARK_PAGE,
    cell_seconds,
    END_MARKER,
    figure_directory,
    generated_section,
    page_section,
    scaling_table,
    targets_list,
    update_page,
    workers_table,
)
from bench.runner import BENCH
from bench.targets import evaluate_targets
from bench_records import belief_run, loop_run, run
import pytest


def test_cells_and_the_scaling_table():
    assert (
        cell_seconds(run('a', 4, 'naive', status='skipped', skip_reason='est. 23.0 GiB'))
        == 'skipped (est. 23.0 GiB)'
    )
    assert (
        cell_seconds(run('a', 4, 'naive', status='skipped', naive_estimate_mib=2048.0))
        == 'skipped (est. 2.0 GiB)'
    )
    assert cell_seconds(run('a', 4, 'bnb', status='timeout')) == 'timeout (> 120 s)'
    assert cell_seconds(run('a', 4, 'bnb', status='memory')) == 'out of memory (16 GiB cap)'
    records = [
        run('g', 6, 'naive', 2.0, peak=80.4, states=340),
        run('g', 6, 'bnb', 0.5, peak=111.6, states=340),
        run('g', 8, 'naive', status='timeout'),
        run('g', 8, 'bnb', 1.25, states=340),
    ]
    slow = run('g', 8, 'bnb', 2.5, states=340, discount_override=0.99, start_value=7.25)
    header = [
        '| map | states | κ | naive s | B&B s | naive / B&B | naive peak MiB | B&B peak MiB '
        '| U*(start) |',
        '| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |',
    ]
    assert scaling_table(records + [slow], ['g']) == '\n'.join(
        header
        + [
            '| g | 340 | 6 | 2.00 | 0.500 | 4.0× | 80 | 112 | 1.5000 |',
            '| g | 340 | 8 | timeout (> 120 s) | 1.25 | — | — | 100 | 1.5000 |',
        ]
    )
    assert scaling_table(records + [slow], ['g'], 0.99) == '\n'.join(
        header
        + [
            '| g | 340 | 8 | — | 2.50 | — | — | 100 | 7.2500 |',
        ]
    )


def results_document(records):
    machine = {
        'nproc': 2,
        'cpu': 'cpu',
        'memory_total_mib': 2048.0,
        'platform': 'linux',
        'python': '3.11',
        'numpy': '2',
        'scipy': '1',
        'load_average_at_start': [0.5],
    }
    settings = {
        'extension_seconds': 120.0,
        'naive_memory_estimate': 'estimate',
        'paper_maps': ['rover_6x11'],
        'extension_map': 'rover_6x11',
        'scaling': {
            'seed': 1,
            'timeout_seconds': 120.0,
            'budget_seconds': 480.0,
            'required_kappas': [6, 8],
            'maps': {'g': 'bench/runs/g.yaml'},
        },
    }
    return {
        'command': 'make bench',
        'finished': '2026-12-15T01:00:00+00:00',
        'duration_seconds': 600.0,
        'machine': machine,
        'settings': settings,
        'targets': evaluate_targets(records),
        'comparisons': compare_pairs(records),
        'runs': records,
    }


def test_the_section_holds_the_scaling_table_and_replaces_only_the_marked_section(tmp_path):
    records = [run('g', 6, 'naive', 2.0, states=340), run('g', 6, 'bnb', 0.5, states=340)]
    section = generated_section(results_document(records), '../bench')
    assert section.startswith(BEGIN_MARKER) and section.endswith(END_MARKER)
    assert '| g | 340 | 6 | 2.00 | 0.500 | 4.0× | 100 | 100 | 1.5000 |' in section
    assert 'The same maps at γ' not in section  # no slowly discounted scaling runs
    assert '![Time and peak memory vs number of states](../bench/scaling.png)' in section
    assert 'Fig. 4 redrawn' not in section  # no paper-map runs, no paper table
    assert 'All 1 pairs of methods that solved the same model agree' in section
    page = tmp_path / 'benchmark.md'
    page.write_text(
        f'# t\n\nintro prose\n\n{BEGIN_MARKER}\nold\n{END_MARKER}\n\n## Next\n', encoding='utf-8'
    )
    update_page(page, section)
    assert page.read_text(encoding='utf-8') == f'# t\n\nintro prose\n\n{section}\n\n## Next\n'
    assert page_section(page) == section
    page.write_text('# no markers\n', encoding='utf-8')
    with pytest.raises(ValueError, match='has no <!-- bench:begin -->'):
        update_page(page, section)


def test_figures_are_linked_relative_to_the_page(tmp_path):
    assert figure_directory(BENCHMARK_PAGE, BENCH) == '../bench'
    assert figure_directory(tmp_path / 'page.md', tmp_path / 'out') == 'out'


def test_the_workers_table_sets_one_worker_beside_two():
    records = [
        run('g', 8, 'bnb', 3.0, peak=700.0, states=340, discount_override=0.99, exactness={
            'holds': True, 'largest_sequence_gain': -2e-13, 'sampled_states': 32}),
        run('g', 8, 'bnb-2workers', 2.0, peak=500.0, states=340, discount_override=0.99,
            children_peak_rss_mib=400.0),
        run('h', 8, 'bnb', 3.0, peak=700.0, states=340, discount_override=0.99,
            peak_tree_pss_mib=650.4),
        run('h', 8, 'bnb-2workers', 2.0, peak=500.0, states=340, discount_override=0.99,
            children_peak_rss_mib=400.0, peak_tree_pss_mib=720.0),
        run('g', 6, 'bnb', 1.0, states=340, discount_override=0.99),
        run('g', 6, 'bnb-2workers', status='timeout', discount_override=0.99),
        run('g', 8, 'bnb', 9.0, states=340),
    ]
    assert workers_table(records, ['g', 'h'], 0.99).splitlines()[2:] == [
        '| g | 340 | 6 | 1.00 | timeout (> 120 s) | — | 100 | — | 1.0e-10 | — | 1.5000 |',
        '| g | 340 | 8 | 3.00 | 2.00 | 1.50× | 700 | 500 + 400 | 1.0e-10 '
        '| ok: gain ≤ 0e+00 at 32 states | 1.5000 |',
        '| h | 340 | 8 | 3.00 | 2.00 | 1.50× | 650 | 720 | 1.0e-10 | — | 1.5000 |',
    ]


def test_a_run_records_the_commit_it_measured(tmp_path):
    source = source_revision()
    assert len(source['commit']) == 40 and isinstance(source['modified'], bool)
    assert source_line(source).startswith(f'commit {source["commit"][:10]}')
    assert source_revision(tmp_path) == {'commit': 'unknown', 'modified': False}
    assert source_line({'commit': 'f' * 40, 'modified': True}) == (
        'commit ffffffffff with local changes'
    )


def test_the_large_maps_page_shows_its_committed_results():
    """docs/large_maps.md: its generated section is what bench/large_maps/results.json gives."""
    page = BENCHMARK_PAGE.parent / 'large_maps.md'
    results = json.loads((BENCH / 'large_maps' / 'results.json').read_text(encoding='utf-8'))
    assert page_section(page) == generated_section(
        results, figure_directory(page, BENCH / 'large_maps')
    )


def test_the_benchmark_page_shows_the_committed_results():
    """docs/benchmark.md's generated section is exactly what bench/results.json gives."""
    results = json.loads((BENCH / 'results.json').read_text(encoding='utf-8'))
    assert page_section(BENCHMARK_PAGE) == generated_section(
        results, figure_directory(BENCHMARK_PAGE, BENCH)
    )


def test_the_section_holds_the_schedule_table_when_the_phase_ran():
    records = [
        run('s', '4,8', 'bnb', 3.01, iterations=4),
        run('s', 4, 'bnb', 1.01),
        run('s', 8, 'bnb', status='timeout'),
    ]
    document = results_document(records)
    assert 'pass schedule' not in generated_section(document, '../bench')
    schedule = {'map_name': 's', 'map': 's.yaml', 'gaps': [4, 8], 'seed': 1}
    document['settings']['schedule'] = schedule
    section = generated_section(document, '../bench')
    assert 'A pass schedule on s (bench/random_maps.py, seed 1)' in section
    assert '| schedule [4,8] | 3.000 | 4 | 100 | 1.5000 | 1.0e-10 |' in section
    assert '| κ = 4 | 1.000 | 3 | 100 | 1.5000 | 1.0e-10 |' in section
    assert '| κ = 8 | timeout (> 120 s) | — | — | — | — |' in section


def test_the_section_holds_the_missed_pass_tables():
    records = [
        loop_run(
            'm',
            6,
            {
                ('continue', 0.0): 99.0,
                ('wait', 0.0): 99.0,
                ('continue', 0.2): 97.0,
                ('wait', 0.2): 80.0,
            },
        ),
        belief_run('big', 8, [0.02, 0.04, 0.09]),
    ]
    section = generated_section(results_document(records), '../bench')
    periodic = '| m | 6 | 1000 | 0 | 99.0 ± 1.0 | 1.0 % | 99.0 ± 1.0 | 1.0 % | +0.0 | 100.0 |'
    assert periodic in section
    assert '| m | 6 | 1000 | 0.2 | 97.0 ± 1.0 | 3.0 % | 80.0 ± 1.0 | 20.0 % | +17.0 | 100.0 |' in (
        section
    )
    assert '![Return vs missed passes](../bench/missed_passes.png)' in section
    assert '| big | 8500 | 8 | 40–145 | 0.0400 | 0.0900 | 0.1% |' in section
    assert 'scored, of A^L |' in section
    assert 'Fig. 4 redrawn' not in section  # measurements of the loop are not solves


def test_a_schedule_run_on_a_paper_map_is_not_a_row_of_the_paper_table():
    """The missed-passes phase runs a schedule on rover_6x11: sorting it with κ raised."""
    records = [
        run('rover_6x11', 4, 'naive', 0.2),
        run('rover_6x11', 4, 'bnb', 0.1, levels=[{'survivors': 3, 'max_survivors_per_state': 1}]),
        loop_run('rover_6x11', '4,8,6', {('continue', 0.0): 99.0, ('wait', 0.0): 99.0}),
    ]
    section = generated_section(results_document(records), '../bench')
    assert 'Fig. 4 redrawn' in section and '| rover_6x11 | 4,8,6 |' in section


def test_a_target_nothing_of_which_was_measured_is_not_run_rather_than_not_met():
    targets = [
        {'target': 'a', 'met': True, 'detail': '1.0 s'},
        {'target': 'b', 'met': False, 'detail': '61.0 s'},
        {'target': 'c', 'met': False, 'detail': 'not measured'},
        {'target': 'd', 'met': False, 'detail': 'κ=6 B&B: not measured; κ=8 B&B: not measured'},
        {'target': 'e', 'met': False, 'detail': 'κ=6 B&B: slope 1.5; κ=8 B&B: not measured'},
    ]
    assert targets_list(targets).splitlines() == [
        '- met: a — 1.0 s',
        '- **not met**: b — 61.0 s',
        '- not run: c — not measured',
        '- not run: d — κ=6 B&B: not measured; κ=8 B&B: not measured',
        '- **not met**: e — κ=6 B&B: slope 1.5; κ=8 B&B: not measured',
    ]
