"""psomdp_core.execution.satellite_runtime: requests answered, refused, and world switches."""

from __future__ import annotations

from common import MAPS_DIRECTORY
import numpy as np
from psomdp_core.execution.checkin_protocol import (
    CheckinRequest,
    Command,
    MalformedMessageError,
    ModelIdentity,
    ModelMismatchError,
    NO_ROVER,
)
from psomdp_core.execution.satellite_runtime import SatelliteRuntime
from psomdp_core.execution.simulation import SimulatedWorld
from psomdp_core.execution.status import Level
from psomdp_core.maps.gridworld import load_map
from psomdp_core.maps.live_world import LiveWorld
import pytest

KAPPA = 3
ROVER = 7


@pytest.fixture
def grid():
    return load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=KAPPA)


@pytest.fixture
def runtime(grid):
    world = SimulatedWorld(
        grid.model, grid.start_state, grid.goal_states, np.random.default_rng(0), max_ticks=1000
    )
    return SatelliteRuntime(grid, world, LiveWorld(grid), session=11)


def request_in(grid, rover=ROVER, next_sequence=0):
    return CheckinRequest(rover, next_sequence, ModelIdentity.of_world(grid))


def test_a_request_on_this_model_is_served_and_its_commands_applied(runtime, grid):
    assert runtime.status(rover_alive=True).summary == 'no rover has asked for a check-in'
    event = runtime.on_request(request_in(grid))
    assert event.report.rover == ROVER and event.previous == NO_ROVER and event.switch is None
    assert runtime.on_command(Command(ROVER, 0, 0)).step is not None
    assert runtime.status(rover_alive=True).level == Level.OK
    assert runtime.status(rover_alive=False).summary == 'the rover is silent'


def test_a_rover_on_another_model_is_refused_once_per_reason_until_one_is_served(runtime, grid):
    other = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=KAPPA + 1)
    first = runtime.on_request(request_in(other))
    assert first.report is None and first.refusal_reported and first.refusal.rover == ROVER
    assert f'kappa {KAPPA + 1} there, {KAPPA} here' in first.refusal.problem
    assert not runtime.on_request(request_in(other)).refusal_reported
    assert runtime.refused_requests == 2
    status = runtime.status(rover_alive=True)
    assert status.level == Level.ERROR and status.summary.startswith(f'rover session {ROVER}: ')
    served = runtime.on_request(request_in(grid, rover=ROVER + 1))
    assert served.refusals_cleared and runtime.status(True).level == Level.OK


def test_a_refused_other_session_is_a_warning_while_the_served_rover_is_in_step(runtime, grid):
    """One forged request of another model held the satellite at ERROR until its rover asked."""
    runtime.on_request(request_in(grid))
    other = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=KAPPA + 1)
    assert runtime.on_request(request_in(other, rover=ROVER + 1)).refusal_reported
    status = runtime.status(rover_alive=True)
    assert status.level == Level.WARN
    assert status.summary.startswith(f'another rover was refused: rover session {ROVER + 1}: ')
    assert runtime.status(rover_alive=False).level == Level.ERROR  # no rover in step: an error
    assert runtime.on_request(request_in(other)).refusal_reported  # the served one's own
    assert runtime.status(rover_alive=True).level == Level.ERROR


def test_a_request_in_a_recent_target_world_moves_the_world_onto_it_first(runtime, grid):
    target = runtime.targets.receive_goal(3.5, 0.5)
    event = runtime.on_request(request_in(target))
    assert event.switch.grid is target and event.switch.kept and runtime.grid is target
    assert event.report.identity == ModelIdentity.of_world(target)
    assert runtime.link.session == 11


def test_the_link_tells_a_mismatch_from_a_malformed_request(runtime, grid):
    other = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=KAPPA + 1)
    with pytest.raises(ModelMismatchError) as mismatch:
        runtime.link.request(request_in(other))
    assert mismatch.value.differences == [f'kappa {KAPPA + 1} there, {KAPPA} here']
    with pytest.raises(MalformedMessageError, match='next_sequence must be >= 0, got -1'):
        runtime.link.request(request_in(grid, next_sequence=-1))


def test_a_switch_onto_the_same_model_numbers_its_check_ins_on_and_serves_no_rover(runtime, grid):
    served = runtime.on_request(request_in(grid)).report
    runtime.switch_to(load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=KAPPA))
    report = runtime.link.checkin
    assert report.satellite == served.satellite and report.index == served.index + 1
    assert report.rover == NO_ROVER and report.identity == served.identity


def test_a_switch_keeps_the_start_cell_and_numbers_episodes_on(grid):
    """After a live κ the satellite started every episode at the map's S, numbered from 0."""
    start_cell = (0, 0)
    start = grid.state_at(*start_cell)
    assert start != grid.start_state
    world = SimulatedWorld(
        grid.model, start, grid.goal_states, np.random.default_rng(0), max_ticks=1000, episodes=0
    )
    runtime = SatelliteRuntime(grid, world, LiveWorld(grid), session=11, start_cell=start_cell)
    other = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=KAPPA + 1)
    runtime.switch_to(other)
    assert runtime.world.start_state == other.state_at(*start_cell)
    assert runtime.world.episode_index == 1
    unset = SatelliteRuntime(grid, world, LiveWorld(grid), session=11)
    unset.switch_to(other)
    assert unset.world.start_state == other.start_state


def test_a_map_grown_by_a_border_is_another_world_to_both_nodes(grid):
    """Its model is the old one's, its (row, col) are not: the rover read check-ins one off."""
    layer = grid.geometry.layer(grid.cells, np.zeros(len(grid.cells), dtype=np.int8))
    rows, cols = layer.shape
    grown = np.full((rows + 1, cols + 1), -1, dtype=np.int8)  # a row on top, a column left
    grown[:rows, 1:] = layer  # data row 0 at the bottom: the new row is the last
    live = LiveWorld(grid)
    target = live.receive_map(
        grown.ravel().tolist(), cols + 1, rows + 1, grid.cell_size, (-grid.cell_size, 0.0, 0.0)
    )
    assert target.model.fingerprint() == grid.model.fingerprint()
    assert [tuple(cell) for cell in target.cells] == [(r + 1, c + 1) for r, c in grid.cells]
    assert ModelIdentity.of_world(target) != ModelIdentity.of_world(grid)
    world = SimulatedWorld(
        grid.model, grid.start_state, grid.goal_states, np.random.default_rng(0), max_ticks=1000
    )
    runtime = SatelliteRuntime(grid, world, live, session=11)
    event = runtime.on_request(request_in(target))
    assert event.switch is not None and runtime.grid is target and event.report is not None
    assert runtime.link.identity == ModelIdentity.of_world(target)
