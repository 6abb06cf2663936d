"""Live maps and goals: each one retargets the world in order, a bad one changes nothing."""

from __future__ import annotations

from contextlib import suppress
import threading
import time

from common import MAPS_DIRECTORY
import numpy as np
from psomdp_core.execution.simulation import SimulatedWorld
from psomdp_core.maps import live_world
from psomdp_core.maps.gridworld import load_map
from psomdp_core.maps.live_world import (
    LiveInputs,
    LiveWorld,
    MAX_PENDING_INPUTS,
    RECENT_TARGETS,
    switched_world,
    UnusableTargetError,
)
from psomdp_core.maps.occupancy import occupancy_grid_map
import pytest

WAIT_SECONDS = 60.0


@pytest.fixture()
def template():
    return load_map(MAPS_DIRECTORY / 'rover_4x7.yaml')


def published(world):
    """Return ``world``'s cells as a map_server grid: (data, width, height, resolution, origin)."""
    layer = world.geometry.layer(world.cells, np.zeros(len(world.cells), dtype=np.int8))
    return layer.ravel().tolist(), world.num_cols, world.num_rows, world.cell_size, (0.0, 0.0, 0.0)


def goal_cells(world):
    return [tuple(world.cells[goal]) for goal in world.goal_states]


def test_goals_and_maps_retarget_in_order(template):
    live = LiveWorld(template)
    assert live.target is template
    moved = live.receive_goal(3.5, 0.5)
    assert goal_cells(moved) == [(3, 3)] and live.target is moved
    # the same cells at 0.5 m per pixel (2 x 2 pixels per cell), one more column of free pixels
    data, width, height, _, _ = published(template)
    fine = np.repeat(np.repeat(np.array(data).reshape(height, width), 2, axis=0), 2, axis=1)
    wider = np.hstack([fine, np.zeros((2 * height, 2), dtype=int)])
    world = live.receive_map(
        wider.ravel().tolist(), 2 * width + 2, 2 * height, 0.5, (0.0, 0.0, 0.0)
    )
    assert world.rows == tuple(row + '.' for row in moved.rows)  # the goal received stays
    assert world.geometry.pixels_per_cell == 2 and world.num_cols == 8
    again = live.receive_goal(7.5, 3.5)
    assert goal_cells(again) == [(0, 7)] and again.geometry == world.geometry
    outside = r'start \(0.5, 0.5\) m is outside the 4x8 grid \(x in \[1, 9\)'
    with pytest.raises(UnusableTargetError, match=outside):
        live.receive_map(wider.ravel().tolist(), 2 * width + 2, 2 * height, 0.5, (1.0, 0.0, 0.0))


def test_a_map_keeps_the_template_goal_until_one_arrives(template):
    live = LiveWorld(template)
    world = live.receive_map(*published(template))
    assert world.rows == template.rows
    assert world.model.fingerprint() == template.model.fingerprint()


@pytest.mark.parametrize(
    'receive, message',
    [
        (
            lambda live: live.receive_goal(4.5, 3.5),
            r'goal \(4.5, 3.5\) m is in obstacle cell \(0, 4\)',
        ),
        (lambda live: live.receive_goal(-1.0, 0.5), r'goal \(-1, 0.5\) m is outside the 4x7 grid'),
        (lambda live: live.receive_map([0] * 28, 7, 4, 0.3, (0.0, 0.0, 0.0)), r'whole multiple'),
        (lambda live: live.receive_map([100] * 28, 7, 4, 1.0, (0, 0, 0)), r'start \(0.5, 0.5\) m'),
        (
            lambda live: live.receive_map([0] * 28, 7, 4, 1.0, (0.0, 0.0, 1.0)),
            r'origin yaw must be 0',
        ),
    ],
)
def test_unusable_maps_and_goals_change_nothing(template, receive, message):
    live = LiveWorld(template)
    moved = live.receive_goal(3.5, 0.5)
    with pytest.raises(UnusableTargetError, match=message):
        receive(live)
    assert live.target is moved
    assert goal_cells(live.receive_map(*published(template))) == [(3, 3)]


def test_free_thresh_decides_the_free_cells(template):
    data, width, height, resolution, origin = published(template)
    data = [30 if value == 0 else value for value in data]
    assert LiveWorld(template, free_thresh=0.31).receive_map(
        data, width, height, resolution, origin
    )
    with pytest.raises(UnusableTargetError, match='the map has no free cell'):
        LiveWorld(template).receive_map(data, width, height, resolution, origin)


def test_recent_targets_are_found_by_their_world(template):
    live = LiveWorld(template)
    first = live.receive_goal(3.5, 0.5)
    fingerprint = first.model.fingerprint()
    for _ in range(RECENT_TARGETS - 1):  # the template drops out, the first target is the oldest
        live.receive_goal(1.5, 0.5)
    assert live.matching(lambda world: world.model.fingerprint() == fingerprint) is first
    live.receive_goal(1.5, 0.5)
    assert live.matching(lambda world: world.model.fingerprint() == fingerprint) is None
    assert live.matching(lambda world: world is template) is None


def test_switched_world_keeps_the_rover_in_its_cell(template):
    simulated = SimulatedWorld(
        template.model,
        template.start_state,
        template.goal_states,
        np.random.default_rng(3),
        max_ticks=50,
        episodes=2,
    )
    simulated.state = template.state_at(1, 3)
    target = template.with_goal((1.5, 0.5))
    moved, kept = switched_world(simulated, template, target)
    assert kept and moved.model is target.model and moved.rng is simulated.rng
    assert tuple(target.cells[moved.state]) == (1, 3) and moved.start_state == target.start_state
    assert (moved.max_ticks, moved.episodes) == (50, 2)
    assert list(moved.goal_states) == list(target.goal_states)
    walled = template.with_map(
        occupancy_grid_map(
            [100 if (row, col) == (2, 3) else 0 for row in range(4) for col in range(7)],
            7,
            4,
            1.0,
            (0.0, 0.0, 0.0),
        )
    )  # grid row 2 from the bottom is map row 1: cell (1, 3) walled
    moved, kept = switched_world(simulated, template, walled)
    assert not kept and moved.state == walled.start_state


class Recorder:
    """The targets and refusals a LiveInputs reports, and the threads it reports them on."""

    def __init__(self):
        self.targets, self.refusals, self.threads = [], [], set()

    def on_target(self, world, what):
        self.targets.append((what, world))
        self.threads.add(threading.current_thread())

    def on_refused(self, kind, what, error):
        self.refusals.append((what, error))
        self.threads.add(threading.current_thread())


def test_live_inputs_apply_in_order_on_a_worker_and_refuse_whatever_a_change_raises(template):
    recorder = Recorder()
    inputs = LiveInputs(LiveWorld(template), recorder.on_target, recorder.on_refused)
    try:
        inputs.submit('goal', lambda live: live.receive_goal(3.5, 0.5), 'first goal')
        inputs.submit('goal', lambda live: live.receive_goal(1e308, 0.5), 'far goal')
        inputs.submit('goal', lambda live: live.receive_goal(float('nan'), 0.5), 'nan goal')
        inputs.submit('map', lambda live: live.receive_map([0] * 4, 2, 2, 5e-7, (0, 0, 0)), 'tiny')
        inputs.submit('map', lambda live: 1.0e200**2, 'overflowing map')  # OverflowError
        inputs.submit('goal', lambda live: live.receive_goal(5.5, 0.5), 'last goal')
        assert inputs.wait(WAIT_SECONDS) and not inputs.pending
    finally:
        inputs.close()
    assert [what for what, _ in recorder.targets] == ['first goal', 'last goal']
    assert goal_cells(recorder.targets[-1][1]) == [(3, 5)]
    refused = dict(recorder.refusals)
    assert 'goal (1e+308, 0.5) m is outside the 4x7 grid' in str(refused['far goal'])
    assert 'not finite' in str(refused['nan goal'])
    assert 'more than the 2 pixels' in str(refused['tiny'])
    assert isinstance(refused['overflowing map'], OverflowError)
    assert inputs.refused == {'goal': 2, 'map': 2}
    assert threading.current_thread() not in recorder.threads


def held_inputs(template, recorder, release):
    """Return LiveInputs whose worker is held by a first change until ``release`` is set."""
    inputs = LiveInputs(LiveWorld(template), recorder.on_target, recorder.on_refused)
    inputs.submit('held', lambda live: release.wait(WAIT_SECONDS) and live.target, 'held')
    deadline = time.monotonic() + WAIT_SECONDS
    while inputs.waiting and time.monotonic() < deadline:  # until the worker holds it
        time.sleep(0.001)
    return inputs


def goal_burst():
    """Return goals, some unusable (off the map, in the start cell), as (what, x, y)."""
    points = [(3.5, 0.5), (5.5, 0.5), (1e308, 0.5), (2.5, 1.5), (0.5, 3.5), (9e9, 9e9)]
    return [(f'goal {index}', x, y) for index, (x, y) in enumerate(points * 5)]


@pytest.mark.parametrize('cut', [1, 7, 30])
def test_a_burst_of_goals_ends_on_the_world_one_by_one_gives_however_it_is_cut(template, cut):
    """Each node's queue refused another part of a burst beyond 16: the two nodes split."""
    one_by_one = LiveWorld(template)
    for _, x, y in goal_burst():
        with suppress(UnusableTargetError):
            one_by_one.receive_goal(x, y)
    recorder, release = Recorder(), threading.Event()
    inputs = held_inputs(template, recorder, release)
    try:
        burst = goal_burst()
        for what, x, y in burst[:cut]:  # waits behind the held change
            inputs.submit('goal', lambda live, x=x, y=y: live.receive_goal(x, y), what)
        release.set()
        assert inputs.wait(WAIT_SECONDS)
        for what, x, y in burst[cut:]:
            inputs.submit('goal', lambda live, x=x, y=y: live.receive_goal(x, y), what)
        assert inputs.wait(WAIT_SECONDS)
    finally:
        inputs.close()
    assert inputs.live.target.model.fingerprint() == one_by_one.target.model.fingerprint()
    assert goal_cells(inputs.live.target) == goal_cells(one_by_one.target) != goal_cells(template)
    assert inputs.refused['goal'] >= 1  # the newest, off the map, is refused by name


def test_beyond_the_pending_limit_one_more_is_refused_and_goals_may_be_many_more(
    template, monkeypatch
):
    monkeypatch.setattr(live_world, 'GOAL_PENDING_FACTOR', 4)  # 4096 goals: 9 s of worlds
    recorder, release = Recorder(), threading.Event()
    inputs = held_inputs(template, recorder, release)
    data, width, height, resolution, origin = published(template)
    try:
        for index in range(MAX_PENDING_INPUTS + 1):
            inputs.submit(
                'map', lambda live: live.receive_map(data, width, height, resolution, origin),
                f'map {index}',
            )
        goals = MAX_PENDING_INPUTS * live_world.GOAL_PENDING_FACTOR
        for index in range(goals + 1):
            inputs.submit('goal', lambda live: live.receive_goal(3.5, 0.5), f'goal {index}')
        assert inputs.waiting == MAX_PENDING_INPUTS + goals
        release.set()
        assert inputs.wait(WAIT_SECONDS)
    finally:
        inputs.close()
    refused = [what for what, _ in recorder.refusals]
    assert refused == [f'map {MAX_PENDING_INPUTS}', f'goal {goals}']
    assert f'{MAX_PENDING_INPUTS} maps wait already' in str(recorder.refusals[0][1])
    assert len(recorder.targets) == 1 + MAX_PENDING_INPUTS + goals  # every other one applied


def test_a_rebased_live_world_keeps_the_map_and_goal_received(template):
    """A new κ rebuilt the worlds from the map file: the live map and goal were dropped."""
    live = LiveWorld(template)
    data, width, height, resolution, origin = published(template)
    wider = np.hstack([np.array(data).reshape(height, width), np.zeros((height, 1), dtype=int)])
    live.receive_map(wider.ravel().tolist(), width + 1, height, resolution, origin)
    goal = live.receive_goal(7.5, 3.5)
    every_five = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=5)  # the file, a new κ
    rebased = live.rebased(every_five)
    assert rebased.target.rows == goal.rows and goal_cells(rebased.target) == [(0, 7)]
    assert rebased.target.model.kappa == 5
    assert goal_cells(rebased.rebased(template).target) == [(0, 7)]  # and back, both kept
    unused = LiveWorld(template).rebased(every_five)
    assert unused.target.rows == template.rows and unused.target.model.kappa == 5


def test_a_rebased_map_is_built_around_the_live_goal(template):
    """A map that blocks the file's goal, taken with the live goal, was dropped on a new κ."""
    live = LiveWorld(template)
    live.receive_goal(3.5, 0.5)
    data, width, height, resolution, origin = published(template)
    grid = np.array(data).reshape(height, width)
    [goal] = goal_cells(template)
    grid[height - 1 - goal[0], goal[1]] = 100  # data row 0 is the bottom row
    with_goal = live.receive_map(grid.ravel().tolist(), width, height, resolution, origin)
    rebased = live.rebased(load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=5))
    assert rebased.target.rows == with_goal.rows and goal_cells(rebased.target) == [(3, 3)]


def test_a_live_world_rebased_on_other_cells_starts_over(template):
    live = LiveWorld(template)
    live.receive_goal(3.5, 0.5)
    other = load_map(MAPS_DIRECTORY / 'rover_6x11.yaml')
    rebased = live.rebased(other)
    assert rebased.target is other and rebased.template is other


def test_a_world_built_after_close_is_not_handed_over(template):
    """A goal that raced a node's cleanup called back the runtime it had released."""
    recorder, release, started = Recorder(), threading.Event(), threading.Event()
    inputs = LiveInputs(LiveWorld(template), recorder.on_target, recorder.on_refused)

    def slow_goal(live):
        started.set()
        release.wait(WAIT_SECONDS)
        return live.receive_goal(3.5, 0.5)

    inputs.submit('goal', slow_goal, 'slow goal')
    assert started.wait(WAIT_SECONDS)
    inputs.close()
    release.set()
    inputs._thread.join(WAIT_SECONDS)
    assert not inputs._thread.is_alive() and recorder.targets == []
