"""psomdp_core.execution.rover_runtime: check-ins, ticks, background solves and the switch."""

from __future__ import annotations

from common import MAPS_DIRECTORY, solved_small_map
import numpy as np
from psomdp_core.execution.checkin_protocol import (
    MISMATCH,
    ModelIdentity,
    OTHER_SESSION,
    PREVIOUS_WORLD,
    SatelliteLink,
)
from psomdp_core.execution.replanning import BackgroundSolver
from psomdp_core.execution.rover_runtime import RESYNC_MISSED_PASSES, RoverRuntime
from psomdp_core.execution.simulation import SimulatedWorld
from psomdp_core.execution.status import Level
from psomdp_core.files.policy_cache import load_or_solve
from psomdp_core.maps.gridworld import load_map
from psomdp_core.tools.plan_path import most_likely_path, most_likely_run
import pytest

WAIT_SECONDS = 120.0
KAPPA = 3


@pytest.fixture(scope='module')
def small():
    return solved_small_map(KAPPA)


@pytest.fixture
def runtime(small):
    grid, cached = small
    sessions = iter(range(1, 100))
    solver = BackgroundSolver()
    yield RoverRuntime(grid, cached, solver, sessions=lambda: next(sessions))
    solver.close()


def satellite_of(grid, session=50, pass_delay=0):
    world = SimulatedWorld(
        grid.model, grid.start_state, grid.goal_states, np.random.default_rng(0), max_ticks=1000
    )
    return SatelliteLink(
        world, session, pass_delay=pass_delay, identity=ModelIdentity.of_world(grid)
    )


def test_the_rover_asks_until_served_and_acts_once_its_commands_are_heard(runtime, small):
    grid, _ = small
    link = satellite_of(grid)
    event = runtime.on_tick(commands_heard=True)
    assert event.request and event.issued is None and runtime.ticks == 1
    latched = runtime.on_checkin(link.checkin)  # the satellite's first, for no rover
    assert latched.reception.dropped == OTHER_SESSION and latched.request
    answer = runtime.on_checkin(link.request(runtime.executive.request()))
    assert answer.reception.accepted is not None and not answer.request
    assert runtime.on_tick(commands_heard=False).issued is None  # the first waits to be heard
    issued = runtime.on_tick(commands_heard=True).issued
    assert issued.command.sequence == 0 and not issued.dilatory
    assert runtime.on_tick(commands_heard=False).issued.command.sequence == 1


def test_a_satellite_on_another_model_is_an_error_reported_once_until_a_check_in_is_accepted(
    runtime, small
):
    grid, _ = small
    other = satellite_of(load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=KAPPA + 1))
    first = runtime.on_checkin(other.checkin)
    assert first.reception.dropped == MISMATCH and first.problem_reported and not first.request
    again = runtime.on_checkin(other.checkin)
    assert not again.problem_reported
    assert runtime.status(satellite_alive=True).level == Level.ERROR
    assert f'kappa {KAPPA + 1} there, {KAPPA} here' in runtime.status(True).summary
    link = satellite_of(grid)
    accepted = runtime.on_checkin(link.request(runtime.executive.request()))
    assert accepted.problems_cleared and not runtime.problems
    assert runtime.status(satellite_alive=True).level == Level.OK
    assert runtime.status(satellite_alive=False).summary == 'the satellite is silent'


def test_a_solved_world_is_switched_onto_at_the_next_check_in_with_a_new_session(runtime, small):
    grid, _ = small
    link = satellite_of(grid)
    runtime.on_checkin(link.request(runtime.executive.request()))
    old_session = runtime.executive.session
    target = grid.with_goal((3.5, 0.5))
    runtime.retarget(target, 'goal (3.5, 0.5) m')
    assert runtime.solver.wait(WAIT_SECONDS)
    news = runtime.solve_news()
    assert news.finished and runtime.solve_news() == type(news)()  # said once
    assert runtime.grid is grid  # no switch before a check-in
    event = runtime.on_checkin(link.checkin)
    assert event.switch.solved.world is target and event.reception is None and event.request
    assert runtime.grid is target and runtime.executive.session != old_session
    assert runtime.executive.dropped == {PREVIOUS_WORLD: 1} and not runtime.executive.started
    assert runtime.executive.identity == ModelIdentity.of_world(target)


def test_without_a_check_in_the_rover_switches_at_its_tick_and_asks_in_the_new_world(
    runtime, small
):
    grid, _ = small
    target = grid.with_goal((3.5, 0.5))
    runtime.retarget(target, 'goal')
    assert runtime.solver.wait(WAIT_SECONDS)
    event = runtime.on_tick(commands_heard=True)
    assert event.switch.solved.world is target and event.request
    assert runtime.executive.request().identity == ModelIdentity.of_world(target)


def test_a_failed_solve_is_said_once_and_the_current_plan_is_kept(small, tmp_path):
    grid, cached = small
    # the policy file cannot be named: whatever fails on the worker is the solve's failure
    solver = BackgroundSolver(policy_file=lambda world: (tmp_path / 'x').resolve(strict=True))
    try:
        runtime = RoverRuntime(grid, cached, solver)
        session = runtime.executive.session
        runtime.retarget(grid.with_goal((3.5, 0.5)), 'goal')
        assert solver.wait(WAIT_SECONDS)
        news = runtime.solve_news()
        assert news.switch.failure and news.switch.solved is None
        assert runtime.grid is grid and runtime.executive.session == session
        assert runtime.solve_news().switch is None
    finally:
        solver.close()


def test_the_expected_path_follows_the_plans_from_the_check_ins_phase_on():
    grid = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', schedule=(2, 3))
    cached = load_or_solve(grid.model, None, grid.cells)
    first, second = cached.policy.phase_plans
    solver = BackgroundSolver()
    try:
        runtime = RoverRuntime(grid, cached, solver)
        link = satellite_of(grid)
        checkin = link.request(runtime.executive.request())
        for phase, plans in ((0, [first, second]), (1, [second, first])):
            accepted = runtime.on_checkin(checkin).reception.accepted
            assert accepted is not None and runtime.executive.phase == phase
            expected = most_likely_path(grid.model, plans, checkin.state)
            assert len(expected) == 1 + grid.model.schedule[phase]  # one period of this gap
            assert np.array_equal(runtime.expected_path(accepted.plan), expected)
            for _ in range(grid.model.schedule[phase]):
                outcome = link.command(runtime.on_tick(commands_heard=True).issued.command)
            checkin = outcome.checkin
    finally:
        solver.close()


def test_after_a_late_check_in_the_path_runs_the_rest_of_the_plan_from_the_likeliest_cell():
    """It was drawn from the stale checked-in cell with the whole plan."""
    grid = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=4)
    cached = load_or_solve(grid.model, None, grid.cells)
    solver = BackgroundSolver()
    try:
        runtime = RoverRuntime(grid, cached, solver)
        link = satellite_of(grid, pass_delay=1)
        runtime.on_checkin(link.request(runtime.executive.request()))
        for _ in range(grid.model.kappa + 1):  # the pass after command 3 is published after 4
            outcome = link.command(runtime.on_tick(commands_heard=True).issued.command)
        late = outcome.checkin
        accepted = runtime.on_checkin(late).reception.accepted
        assert accepted is not None and accepted.lateness == 1
        likeliest = int(np.argmax(runtime.executive.belief))
        path = runtime.expected_path(accepted.plan)
        assert path[0] == likeliest and len(path) == 1 + len(accepted.plan) == grid.model.kappa
        assert np.array_equal(path, most_likely_run(grid.model, likeliest, accepted.plan))
    finally:
        solver.close()


def test_the_world_the_rover_runs_is_no_news(runtime, small):
    """Every republished map started a solve and a new session."""
    grid, _ = small
    session = runtime.executive.session
    runtime.retarget(load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=KAPPA), 'map again')
    assert not runtime.solver.pending and runtime.executive.session == session


def test_the_world_the_rover_runs_again_supersedes_a_solve_not_yet_taken(runtime, small):
    """The solved older target was switched to: a parameter set and set back split the pair."""
    grid, _ = small
    runtime.retarget(grid.with_goal((3.5, 0.5)), 'a goal')
    assert runtime.solver.wait(WAIT_SECONDS) and runtime.solver.ready
    runtime.retarget(load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=KAPPA), 'back')
    assert runtime.solver.wait(WAIT_SECONDS)
    link = satellite_of(grid)
    runtime.on_checkin(link.request(runtime.executive.request()))
    assert ModelIdentity.of_world(runtime.grid) == ModelIdentity.of_world(grid)


def test_a_rover_that_waits_at_missed_passes_says_so_in_its_status(small):
    grid, cached = small
    sessions = iter(range(1, 100))
    solver = BackgroundSolver()
    runtime = RoverRuntime(
        grid, cached, solver, sessions=lambda: next(sessions), on_missed_pass='wait'
    )
    try:
        runtime.on_checkin(satellite_of(grid).request(runtime.executive.request()))
        while runtime.executive.passes_missed_in_a_row < RESYNC_MISSED_PASSES:
            runtime.on_tick(commands_heard=True)
        summary = runtime.status(satellite_alive=True).summary
        assert summary == (
            f'{RESYNC_MISSED_PASSES} passes missed in a row: waiting with the no-op for a check-in'
        )
    finally:
        solver.close()


def test_after_passes_missed_in_a_row_the_rover_asks_again_at_each_and_keeps_acting(
    runtime, small
):
    grid, _ = small
    link = satellite_of(grid)
    runtime.on_checkin(link.request(runtime.executive.request()))
    asked, levels = [], []
    while len(asked) < RESYNC_MISSED_PASSES + 1:  # the satellite has stopped: no check-in
        event = runtime.on_tick(commands_heard=True)
        assert event.issued is not None
        if event.issued.missed_phase is not None:
            asked.append(event.request is not None)
            levels.append(runtime.status(satellite_alive=True).level)
    assert asked == [False] * (RESYNC_MISSED_PASSES - 1) + [True, True]
    # a satellite up but publishing nothing (paused) was OK "in step" for good
    assert levels == [Level.OK] * (RESYNC_MISSED_PASSES - 1) + [Level.WARN, Level.WARN]
    summary = runtime.status(satellite_alive=True).summary
    assert summary == (
        f'{RESYNC_MISSED_PASSES + 1} passes missed in a row: planning from the belief'
    )
    executive = runtime.executive
    assert event.request.next_sequence == event.issued.command.sequence  # names the tick's
    answer = link.request(event.request)  # handled before the tick's command
    assert answer.follows == executive.next_sequence - 2
    assert link.command(event.issued.command).step is not None  # applied after it
    assert runtime.on_checkin(answer).reception.accepted is not None
    assert executive.passes_missed_in_a_row == 0
    for _ in range(KAPPA):
        assert runtime.on_tick(commands_heard=True).request is None
