"""bench/run_benchmark.py's command line: which plan, phases and outputs a run gets."""

from __future__ import annotations

from bench.phases import FULL_PLAN, PHASES, QUICK_PLAN
from bench.report import BENCHMARK_PAGE
from bench.run_benchmark import is_full_run, parse_args
from bench.runner import BENCH, REPO
import pytest


def test_a_full_run_writes_to_bench_and_the_benchmark_page():
    args = parse_args([])
    assert args.plan == FULL_PLAN and args.out == BENCH and args.page == BENCHMARK_PAGE
    assert BENCHMARK_PAGE == REPO / 'docs' / 'benchmark.md'


def test_quick_and_phase_subsets_leave_the_page_alone(tmp_path):
    quick = parse_args(['--quick'])
    assert quick.plan == QUICK_PLAN and quick.page is None and quick.out != BENCH
    scaling = parse_args(
        [
            '--phases',
            'scaling',
            '--scaling-sizes',
            '30',
            '20',
            '--scaling-kappas',
            '5',
            '4',
            '--seed',
            '7',
        ]
    )
    assert scaling.plan.phases == ('scaling',) and scaling.page is None
    assert (scaling.plan.scaling.sizes, scaling.plan.scaling.kappas) == ((20, 30), (4, 5))
    assert scaling.plan.scaling.seed == 7
    assert scaling.plan.scaling.required_kappas == FULL_PLAN.scaling.required_kappas
    chosen = parse_args(['--phases', 'paper,slow', '--page', str(tmp_path / 'b.md')])
    assert chosen.plan.phases == ('paper', 'slow') and chosen.page == tmp_path / 'b.md'
    assert parse_args(['--no-page']).page is None


def test_an_unknown_phase_is_a_usage_error(capsys):
    with pytest.raises(SystemExit):
        parse_args(['--phases', 'paper,figures'])
    phases = 'paper, extension, slow, scaling, schedule, missed'
    message = f'unknown phase figures (choose from {phases})'
    assert message in (
        capsys.readouterr().err
    )


def test_only_results_of_every_phase_count_as_a_full_run():
    assert is_full_run({'settings': {'quick': False, 'phases': list(PHASES)}})
    assert is_full_run({'settings': {'quick': False}})  # written before there were phases
    assert not is_full_run({'settings': {'quick': True, 'phases': list(PHASES)}})
    assert not is_full_run({'settings': {'quick': False, 'phases': ['scaling']}})
