"""What the rover logs of each event of its runtime: levels, texts and throttle kinds."""

from __future__ import annotations

import dataclasses

from common import MAPS_DIRECTORY, solved_small_map
import numpy as np
from psomdp_core.execution.checkin_protocol import ModelIdentity, SatelliteLink
from psomdp_core.execution.executive import CONTINUE, WAIT
from psomdp_core.execution.replanning import BackgroundSolver
from psomdp_core.execution.rover_runtime import RoverRuntime
from psomdp_core.execution.simulation import SimulatedWorld
from psomdp_core.maps.gridworld import load_map
from psomdp_ros import rover_log
from psomdp_ros.log_lines import error, info, Severity, warning
from psomdp_ros.rover_log import RoverLog
import pytest

WAIT_SECONDS = 120.0
KAPPA = 3
SATELLITE = 50


@pytest.fixture(scope='module')
def small():
    return solved_small_map(KAPPA)


def runtime_of(small, on_missed_pass=WAIT):
    grid, cached = small
    sessions = iter(range(1, 100))
    solver = BackgroundSolver()
    return RoverRuntime(
        grid, cached, solver, sessions=lambda: next(sessions), on_missed_pass=on_missed_pass
    )


@pytest.fixture
def runtime(small):
    runtime = runtime_of(small)
    yield runtime
    runtime.solver.close()


def satellite_of(grid):
    world = SimulatedWorld(
        grid.model, grid.start_state, grid.goal_states, np.random.default_rng(0), max_ticks=1000
    )
    return SatelliteLink(world, SATELLITE, identity=ModelIdentity.of_world(grid))


def test_a_check_in_for_another_rover_is_a_throttled_note_and_its_own_one_the_plan(runtime):
    log, link = RoverLog(runtime), satellite_of(runtime.grid)
    assert log.checkin(runtime.on_checkin(link.checkin)) == [
        info(
            f'dropped a check-in (other session): satellite session {SATELLITE}, check-in 0, '
            "for rover session 0; dropped so far: {'other session': 1}; "
            'asking for a check-in of its own',
            rover_log.DROPPED_ASKING,
        )
    ]
    report = link.request(runtime.executive.request())
    row, col = runtime.grid.cells[report.state]
    assert log.checkin(runtime.on_checkin(report)) == [
        info(f'check-in #1 at cell ({row}, {col}) after command -1: plan E E E')
    ]
    again = log.checkin(runtime.on_checkin(report))  # two requests, two answers: a note
    assert [(line.severity, line.kind) for line in again] == [(Severity.INFO, rover_log.DROPPED)]
    assert again[0].text.startswith('dropped a check-in (duplicate)')
    assert again[0].text.endswith(': the check-in held, again')
    older = dataclasses.replace(report, index=report.index - 1)
    stale = log.checkin(runtime.on_checkin(older))  # an older one: a warning
    assert [(line.severity, line.kind) for line in stale] == [
        (Severity.WARNING, rover_log.DROPPED)
    ]


def test_a_satellite_on_another_model_is_one_error_line(runtime):
    log = RoverLog(runtime)
    other = satellite_of(load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=KAPPA + 1))
    first = log.checkin(runtime.on_checkin(other.checkin))
    assert [line.severity for line in first] == [Severity.ERROR]
    assert first[0].text.startswith(
        f'refusing the check-ins of satellite session {SATELLITE}: it runs another model ('
    )
    assert f'kappa {KAPPA + 1} there, {KAPPA} here' in first[0].text
    assert log.checkin(runtime.on_checkin(other.checkin)) == []  # reported once


@pytest.mark.parametrize(
    'on_missed_pass, replacement',
    [(CONTINUE, 'plan from the belief E E E'), (WAIT, 'waiting (no-op) for a check-in')],
)
def test_a_missed_pass_says_what_replaces_its_check_in(small, on_missed_pass, replacement):
    runtime = runtime_of(small, on_missed_pass)
    try:
        log, link = RoverLog(runtime), satellite_of(runtime.grid)
        runtime.on_checkin(link.request(runtime.executive.request()))
        assert [log.tick(runtime.on_tick(commands_heard=True)) for _ in range(KAPPA)] == [[]] * 3
        missed = log.tick(runtime.on_tick(commands_heard=True))  # the pass after command 2
    finally:
        runtime.solver.close()
    expected = [
        warning(
            f'pass of phase 0 missed before command 3 (1 so far): {replacement}',
            rover_log.MISSED_PASS,
        )
    ]
    if on_missed_pass == WAIT:
        expected.append(
            warning(
                'command 3: plan ran out before the check-in, waiting (no-op); '
                'dilatory ticks so far: 1',
                rover_log.DILATORY,
            )
        )
    assert missed == expected


def test_a_new_target_is_announced_solved_and_switched_onto(runtime):
    log, link = RoverLog(runtime), satellite_of(runtime.grid)
    runtime.on_checkin(link.request(runtime.executive.request()))
    target = runtime.grid.with_goal((3.5, 0.5))
    runtime.retarget(target, 'goal (3.5, 0.5) m')
    assert log.target(target, 'goal (3.5, 0.5) m') == [
        info(
            f'goal (3.5, 0.5) m: solving {target.model.num_states} states in the background; '
            'ticks go on with the current plan'
        )
    ]
    assert runtime.solver.wait(WAIT_SECONDS)
    assert log.solve_news(runtime.solve_news()) == [
        info('background solve done: the new plan starts at the next check-in')
    ]
    assert log.solve_news(runtime.solve_news()) == []  # said once
    switched = log.checkin(runtime.on_checkin(link.checkin))
    assert [line.severity for line in switched] == [Severity.INFO]
    assert switched[0].text.startswith(
        f'switched to the plan for the goal (3.5, 0.5) m: {target.model.num_states} states, '
    )
    assert switched[0].text.endswith(f'; session {runtime.executive.session}')


def test_a_failed_solve_is_an_error_line(small, tmp_path):
    grid, cached = small
    solver = BackgroundSolver(policy_file=lambda world: (tmp_path / 'x').resolve(strict=True))
    try:
        runtime = RoverRuntime(grid, cached, solver)
        runtime.retarget(grid.with_goal((3.5, 0.5)), 'goal')
        assert solver.wait(WAIT_SECONDS)
        lines = RoverLog(runtime).solve_news(runtime.solve_news())
    finally:
        solver.close()
    assert len(lines) == 1 and lines[0].severity == Severity.ERROR
    assert lines[0].text.startswith('background solve failed, keeping the current plan: ')
    assert lines[0] == error(lines[0].text)
