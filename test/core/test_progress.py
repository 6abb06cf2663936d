"""Progress reports of both solvers, the per-round filter and the delayed log."""

from __future__ import annotations

import io

from example_models import map_model
from psomdp_core import BranchAndBoundSolver, NaiveSolver, solve
from psomdp_core.progress import DelayedLog, LEVEL, per_round, ROUND_END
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
