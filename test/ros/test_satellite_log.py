"""What the satellite logs of each event of its runtime: levels, texts and throttle kinds."""

from __future__ import annotations

from common import MAPS_DIRECTORY
import numpy as np
from psomdp_core.execution.checkin_protocol import (
    CheckinRequest,
    Command,
    miss_generator,
    ModelIdentity,
)
from psomdp_core.execution.satellite_runtime import PassFaults, SatelliteRuntime
from psomdp_core.execution.simulation import SimulatedWorld
from psomdp_core.maps.gridworld import load_map
from psomdp_core.maps.live_world import LiveWorld
from psomdp_ros import satellite_log
from psomdp_ros.log_lines import info, Severity, warning
from psomdp_ros.satellite_log import SatelliteLog
import pytest

KAPPA = 3
ROVER = 7
MAX_TICKS = 4


@pytest.fixture
def grid():
    return load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=KAPPA)


def runtime_of(grid, faults=PassFaults()):
    world = SimulatedWorld(
        grid.model,
        grid.start_state,
        grid.goal_states,
        np.random.default_rng(0),
        max_ticks=MAX_TICKS,
    )
    return SatelliteRuntime(grid, world, LiveWorld(grid), session=11, pass_faults=faults)


def request_in(grid, rover=ROVER):
    return CheckinRequest(rover, 0, ModelIdentity.of_world(grid))


def lines_of_request(runtime, request):
    return SatelliteLog(runtime).request(runtime.on_request(request), request)


def test_configured_says_the_faults_the_session_and_the_rovers_cell(grid):
    runtime = runtime_of(grid, PassFaults(0.25, 2, miss_generator(5)))
    row, col = grid.cells[grid.start_state]
    assert SatelliteLog(runtime).configured(5, runtime.pass_faults) == [
        info('seed 5; passes missed with probability 0.25, check-ins 2 ticks after their pass'),
        info(f'session 11; rover starts at cell ({row}, {col})'),
    ]


def test_a_new_rover_served_is_said_once_and_a_refused_one_is_one_error(grid):
    runtime = runtime_of(grid)
    served = info(f'serving rover session {ROVER} from its command 0')
    assert lines_of_request(runtime, request_in(grid)) == [served]
    assert lines_of_request(runtime, request_in(grid)) == []  # the same rover
    assert lines_of_request(runtime, request_in(grid, ROVER + 1)) == [
        info(f'serving rover session {ROVER + 1} from its command 0 (was session {ROVER})')
    ]
    other = request_in(load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=KAPPA + 1))
    refused = lines_of_request(runtime, other)
    assert [line.severity for line in refused] == [Severity.ERROR]
    assert refused[0].text.startswith(f'refusing rover session {ROVER}: it runs another model (')
    assert lines_of_request(runtime, other) == []  # reported once


def test_a_request_in_a_target_world_says_the_switch_first(grid):
    runtime = runtime_of(grid)
    target = runtime.targets.receive_goal(3.5, 0.5)
    row, col = grid.cells[grid.start_state]
    assert lines_of_request(runtime, request_in(target)) == [
        info(
            f'world moved onto {target.model.num_states} states for rover session {ROVER}; '
            f'the rover is at cell ({row}, {col})'
        ),
        info(f'serving rover session {ROVER} from its command 0'),
    ]
    assert SatelliteLog(runtime).target('goal (3.5, 0.5) m') == [
        info('goal (3.5, 0.5) m: the world moves onto it when the rover asks for it')
    ]


def test_dropped_and_lost_commands_missed_passes_and_an_episode_end_are_said(grid):
    runtime = runtime_of(grid, PassFaults(1.0, 0, miss_generator(0)))
    log = SatelliteLog(runtime)
    runtime.on_request(request_in(grid))

    def lines_of(rover, sequence):
        command = Command(rover, sequence, 0)
        return log.command(command, runtime.on_command(command))

    assert lines_of(ROVER, 0) == []
    assert lines_of(ROVER + 1, 1) == [
        warning(
            f'dropped command 1 of rover session {ROVER + 1} (other session); '
            "dropped so far: {'other session': 1}",
            satellite_log.COMMAND_DROPPED,
        )
    ]
    assert lines_of(ROVER, 2) == [
        warning(
            f'1 command(s) of rover session {ROVER} never arrived before command 2; '
            'lost so far: 1',
            satellite_log.COMMANDS_LOST,
        )
    ]
    assert lines_of(ROVER, 3) == [  # the third applied command: a pass, missed
        info('pass after command 3 missed (simulated; 1 so far)', satellite_log.MISSED_PASS)
    ]
    ended = lines_of(ROVER, 4)
    assert [line.severity for line in ended] == [Severity.INFO]
    assert ended[0].text.startswith(f'episode 0 hit the tick limit after {MAX_TICKS} ticks, ')


def test_more_than_one_rover_publisher_is_a_warning(grid):
    log = SatelliteLog(runtime_of(grid))
    assert log.rover_publishers(1, 'rover/action') == []
    assert log.rover_publishers(2, 'rover/action') == [
        warning('2 publishers on rover/action: expected one rover')
    ]
