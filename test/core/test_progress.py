"""Progress reports of both solvers, the per-round filter and the delayed log."""

from __future__ import annotations

import io
import time

from example_models import map_model, write_random_grid_map
from psomdp_core import BranchAndBoundSolver, NaiveSolver, solve
from psomdp_core.maps.gridworld import load_map
from psomdp_core.progress import DelayedLog, LEVEL, per_round, ProgressReport, ROUND_END
from psomdp_core.solvers import branch_and_bound, parallel_search, prefix_search
import pytest


def collected(solver, model) -> tuple:
    reports = []
    solution = solve(solver, model, progress=reports.append)
    return solution, reports


def test_branch_and_bound_reports_every_level_and_every_round():
    model = map_model('rover_6x11', kappa=8)
    solution, reports = collected(BranchAndBoundSolver(), model)
    rounds = [report for report in reports if report.stage == ROUND_END]
    assert [report.round for report in rounds] == list(range(1, solution.iterations + 1))
    assert rounds[-1].improving == 0 and all(report.improving > 0 for report in rounds[:-1])
    last_round = solution.iterations
    last_levels = [r for r in reports if r.stage == LEVEL and r.round == last_round]
    searched = solution.levels[:-1]  # the last level, κ, is scored at once and not reported
    lengths = [level.prefix_length for level in searched]
    assert [report.prefix_length for report in last_levels] == lengths
    assert [report.survivors for report in last_levels] == [level.survivors for level in searched]
    seconds = [report.seconds for report in reports]
    assert seconds == sorted(seconds)


def test_branch_and_bound_counts_its_seconds_from_the_start_of_the_solve(monkeypatch):
    """The first plans' seconds were left out: the last round said 3.1 s of a 3.97 s solve."""
    seeded = branch_and_bound.seed_plans

    def slow_seed_plans(*arguments):
        time.sleep(0.3)
        return seeded(*arguments)

    monkeypatch.setattr(branch_and_bound, 'seed_plans', slow_seed_plans)
    _, reports = collected(BranchAndBoundSolver(), map_model('rover_4x7', kappa=3))
    assert reports[0].seconds >= 0.3


@pytest.fixture(scope='module')
def grid_model(tmp_path_factory):
    path = tmp_path_factory.mktemp('grid') / 'grid.yaml'
    return load_map(write_random_grid_map(path, 15, seed=4, kappa=5)).model.with_discount(0.99)


def test_round_reports_count_the_states_searched(grid_model):
    solution, reports = collected(BranchAndBoundSolver(workers=1), grid_model)
    rounds = [report for report in reports if report.stage == ROUND_END]
    assert rounds[0].searched == rounds[0].searchable == grid_model.num_states
    assert all(0 <= report.searched <= grid_model.num_states for report in rounds)
    assert min(report.searched for report in rounds) < grid_model.num_states
    assert all(report.step_seconds <= report.seconds for report in rounds)
    line = rounds[-1].describe()
    assert f'searched {rounds[-1].searched} of {grid_model.num_states} states' in line


def test_one_worker_reports_each_blocks_levels_while_it_searches(grid_model):
    """Every level is reported while its block is searched, blocks in order within a round."""
    run = prefix_search.PrefixSearch.run
    running, started, reports = [], [0], []

    def counted_run(search, states=None, on_level=None):
        started[0] += 1
        running.append(states)
        try:
            return run(search, states, on_level)
        finally:
            running.pop()

    def live(report) -> None:
        if report.stage == LEVEL:
            assert running and report.block == started[0]
        else:
            started[0] = 0
        reports.append(report)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(parallel_search, 'MIN_BLOCK_STATES', 16)
        patch.setattr(prefix_search.PrefixSearch, 'run', counted_run)
        solution = solve(BranchAndBoundSolver(workers=1), grid_model, progress=live)
    levels = [report for report in reports if report.stage == LEVEL]
    assert max(report.blocks for report in levels) > 1
    assert all(report.level_seconds >= 0 for report in levels)
    assert [report.seconds for report in reports] == sorted(r.seconds for r in reports)
    last = [r for r in levels if r.round == solution.iterations]
    for level in solution.levels[:-1]:
        same = [report for report in last if report.prefix_length == level.prefix_length]
        assert sum(report.survivors for report in same) == level.survivors
    assert 'block 1 of ' in levels[0].describe()


def test_naive_policy_iteration_reports_every_round():
    model = map_model('rover_4x7', kappa=3)
    solution, reports = collected(NaiveSolver(), model)
    assert [report.stage for report in reports] == [ROUND_END] * solution.iterations
    assert reports[-1].improving == 0


def test_per_round_logs_one_line_per_round():
    lines = []
    model = map_model('rover_6x11', kappa=8)
    solution = solve(BranchAndBoundSolver(), model, progress=per_round(lines.append))
    assert len(lines) == solution.iterations
    last = f'branch and bound: round {solution.iterations} done, improving states: 0'
    assert lines[-1].startswith(last)


@pytest.mark.parametrize('delay, printed', [(0.0, True), (3600.0, False)])
def test_delayed_log_prints_only_after_its_delay(delay, printed):
    stream = io.StringIO()
    model = map_model('rover_4x7', kappa=4)
    solve(BranchAndBoundSolver(), model, progress=DelayedLog(stream, delay))
    assert bool(stream.getvalue()) == printed
    lines = stream.getvalue().splitlines()
    assert all(line.startswith('branch and bound: round ') for line in lines)


def test_delayed_log_writes_every_round_end_and_levels_at_most_once_an_interval():
    stream = io.StringIO()
    reports = []
    model = map_model('rover_6x11', kappa=8)
    solve(BranchAndBoundSolver(), model, progress=reports.append)
    levels = [report for report in reports if report.stage == LEVEL]
    rounds = [report for report in reports if report.stage == ROUND_END]
    assert len(levels) > len(rounds) > 0
    throttled = DelayedLog(stream, delay=0.0, interval=3600.0)
    for report in reports:
        throttled(report)
    lines = stream.getvalue().splitlines()
    # The first report is written; after it, only the round ends (the interval never passes).
    assert lines == [reports[0].describe()] + [
        report.describe() for report in reports[1:] if report.stage == ROUND_END
    ]
    every = io.StringIO()
    unthrottled = DelayedLog(every, delay=0.0, interval=0.0)
    for report in reports:
        unthrottled(report)
    assert every.getvalue().splitlines() == [report.describe() for report in reports]


def test_levels_added_up_over_workers_name_their_blocks():
    def level(blocks):
        return ProgressReport(
            'branch and bound', LEVEL, 2, 9.0, 3, 40, blocks=blocks, level_seconds=1.5
        )

    assert ' in 1 block on a worker, the longest 1.5 s ' in level(1).describe()
    assert ' in 4 blocks on workers, the longest 1.5 s ' in level(4).describe()
