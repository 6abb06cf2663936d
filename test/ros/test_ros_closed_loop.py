"""
rover_planner and satellite_checkin closing the loop over DDS, spun in this process.

The ``loop`` harness (conftest.py) runs both nodes on simulated time: every tick is one
/clock step, and a message recorded with label k arrived during tick k (label 0: before
the first tick). The action of tick t is published during tick t + 1.
"""

from __future__ import annotations

from collections import defaultdict
import math
import time

from common import MAPS_DIRECTORY, Z_99
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid
import numpy as np
from psomdp_core import best_sequence_for_belief
from psomdp_core.execution.simulation import truncation_bound
from psomdp_core.files.policy_io import load_policy
from psomdp_core.maps.gridworld import NOOP_ACTION
from psomdp_core.solvers.composition import compose_sequences
from psomdp_ros import conversions, topics
import pytest

SMALL_MAP = str(MAPS_DIRECTORY / 'rover_4x7.yaml')
MONTE_CARLO_EPISODES = 200


def by_label(records):
    grouped = defaultdict(list)
    for label, message in records:
        grouped[label].append(message)
    return grouped


def stamp_seconds(stamp) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def checkin_state(grid, message: PoseStamped) -> int:
    return grid.state_at_position(message.pose.position.x, message.pose.position.y)


def own_checkins(records, rover):
    """
    Return the check-ins (label, message) that name ``rover``'s session, each number once.

    A repeated request is answered with the same check-in again.
    """
    seen, own = set(), []
    for label, message in records:
        report = conversions.checkin_of(message, rover.runtime.grid)
        if report.rover == rover.runtime.executive.session and report.index not in seen:
            seen.add(report.index)
            own.append((label, message))
    return own


def test_checkins_arrive_every_kappa_ticks_and_each_plan_is_the_policy(loop, tmp_path):
    kappa, ticks = 3, 31
    policy_file = tmp_path / 'policy.npz'
    checkins = loop.record(topics.CHECKIN)
    poses = loop.record(topics.CHECKIN_POSE)
    plans = loop.record(topics.PLAN)
    actions = loop.record(topics.ACTION)
    rover = loop.make_rover(map_file=SMALL_MAP, kappa=kappa, policy_file=str(policy_file))
    loop.make_satellite(map_file=SMALL_MAP, kappa=kappa, seed=5)
    loop.start()
    loop.step(ticks)

    grid = rover.runtime.grid
    policy = load_policy(policy_file, grid.model)
    # The satellite's start-up check-in follows no rover; the rover's request is answered at once.
    assert [label for label, _ in own_checkins(checkins, rover)] == list(
        range(0, ticks + 1, kappa)
    )
    poses = poses[len(checkins) - len(own_checkins(checkins, rover)):]
    assert [label for label, _ in plans] == [label for label, _ in poses]
    action_of_tick = {
        label - 1: conversions.command_of(message).action for label, message in actions
    }
    assert [conversions.command_of(message).sequence for _, message in actions] == list(
        range(ticks)
    )
    for (label, checkin), (_, plan) in zip(poses, plans):
        assert checkin.header.frame_id == 'map'
        assert (
            (label - 1) * loop.tick_seconds
            <= stamp_seconds(checkin.header.stamp)
            <= label * loop.tick_seconds
        )
        state = checkin_state(grid, checkin)
        assert (checkin.pose.position.x, checkin.pose.position.y) == grid.position_of(
            state
        )  # a cell centre
        assert [(dim.label, dim.size) for dim in plan.layout.dim] == [
            (conversions.PLAN_LABEL, kappa)
        ]
        assert list(plan.data) == list(policy.plans[state])
        executed = [
            action_of_tick[tick] for tick in range(label, label + kappa) if tick in action_of_tick
        ]
        assert executed == list(plan.data)[: len(executed)]
    assert rover.runtime.executive.dilatory_ticks == 0


def test_belief_before_each_checkin_is_the_composed_state_distribution(loop, tmp_path):
    kappa, ticks = 4, 24
    checkins = loop.record(topics.CHECKIN_POSE)
    actions = loop.record(topics.ACTION)
    beliefs = loop.record(topics.BELIEF_PROBABILITIES)
    grids = loop.record(topics.BELIEF)
    rover = loop.make_rover(kappa=kappa, policy_file=str(tmp_path / 'policy.npz'))
    loop.make_satellite(kappa=kappa, seed=2)
    loop.start()
    loop.step(ticks)

    grid = rover.runtime.grid
    action_of_tick = {
        label - 1: conversions.command_of(message).action for label, message in actions
    }
    belief_messages, grid_messages = by_label(beliefs), by_label(grids)
    checked = 0
    checkins = checkins[
        -(ticks // kappa + 1):
    ]  # the rover's own, from the answer to its request on
    for (start_label, start), (end_label, _) in zip(checkins, checkins[1:]):
        assert end_label == start_label + kappa
        executed = [action_of_tick[tick] for tick in range(start_label, end_label)]
        expected, _ = compose_sequences(
            grid.model, np.array([checkin_state(grid, start)]), np.array([executed])
        )
        # During a check-in tick the rover publishes the propagated belief, then the check-in's.
        before = belief_messages[end_label][0]
        assert [dim.label for dim in before.layout.dim] == [conversions.STATE_LABEL]
        np.testing.assert_allclose(before.data, expected[0], rtol=0, atol=1e-12)
        assert_grid_shows(grid, grid_messages[end_label][0], expected[0])
        checked += 1
    assert checked == ticks // kappa


def assert_grid_shows(grid, message: OccupancyGrid, probabilities: np.ndarray) -> None:
    """
    Assert ``message`` is an RViz-ready grid of ``probabilities``.

    It holds percent per cell, -1 on obstacles, in the map frame.
    """
    assert message.header.frame_id == 'map'
    assert (message.info.width, message.info.height) == (grid.num_cols, grid.num_rows)
    assert message.info.resolution == pytest.approx(grid.cell_size)
    assert message.info.origin.orientation.w == 1.0
    cells = np.array(message.data).reshape(grid.num_rows, grid.num_cols)
    for state, (row, col) in enumerate(grid.cells):
        x, y = grid.position_of(state)
        grid_row, grid_col = int(y // grid.cell_size), int(x // grid.cell_size)
        assert (grid_row, grid_col) == (grid.num_rows - 1 - row, col)
        assert abs(cells[grid_row, grid_col] - 100.0 * probabilities[state]) <= 0.5 + 1e-9
    assert (cells == -1).sum() == grid.num_rows * grid.num_cols - grid.model.num_states


def test_loop_reaches_the_goal_on_the_default_map(loop, tmp_path):
    goal_flags = loop.record(topics.GOAL_REACHED)
    summaries = loop.record(topics.EPISODE_SUMMARY)
    value_maps = loop.record(topics.VALUE_MAP)
    rover = loop.make_rover(policy_file=str(tmp_path / 'policy.npz'))
    satellite = loop.make_satellite(seed=1)
    assert rover.runtime.grid.name == 'rover_6x11' and rover.runtime.grid.model.kappa == 6
    loop.start()
    while satellite.world.finished_episodes == 0 and loop.ticks < 300:
        loop.step()
    loop.spin_until(lambda: goal_flags and goal_flags[-1][1].data and value_maps, 'the goal flag')

    summary = conversions.summary_fields(summaries[-1][1])
    assert summary['goal_reached'] == 1.0 and summary['episode'] == 0
    assert summary['start_state'] == rover.runtime.grid.start_state
    assert summary['checkins'] == math.ceil(summary['ticks'] / 6)
    assert satellite.world.state in rover.runtime.grid.goal_states
    assert [flag.data for _, flag in goal_flags] == [False, True]
    values = rover.runtime.cached.policy.values
    assert_grid_shows(
        rover.runtime.grid,
        value_maps[0][1],
        (values - values.min()) / (values.max() - values.min()),
    )
    assert rover.runtime.executive.dilatory_ticks == 0


def test_monte_carlo_mean_return_matches_the_solver_value(loop, tmp_path):
    max_ticks = 600
    summaries = loop.record(topics.EPISODE_SUMMARY)
    rover = loop.make_rover(quiet=True, policy_file=str(tmp_path / 'policy.npz'))
    satellite = loop.make_satellite(
        quiet=True, seed=2024, episodes=MONTE_CARLO_EPISODES, max_ticks=max_ticks
    )
    started = time.monotonic()
    loop.start()
    while satellite.world.finished_episodes < MONTE_CARLO_EPISODES:
        loop.step()
    seconds = time.monotonic() - started

    fields = [conversions.summary_fields(message) for _, message in summaries]
    assert [field['episode'] for field in fields] == list(range(MONTE_CARLO_EPISODES))
    assert all(field['goal_reached'] == 1.0 for field in fields)
    returns = np.array([field['discounted_return'] for field in fields])
    predicted = rover.runtime.cached.policy.values[rover.runtime.grid.start_state]
    half_width = Z_99 * returns.std(ddof=1) / math.sqrt(returns.size)
    # Goal tails are exact; only an episode that hits max_ticks is truncated, by at most this:
    assert truncation_bound(rover.runtime.grid.model, max_ticks) < 1e-3 * half_width
    print(
        f'\n{MONTE_CARLO_EPISODES} episodes, {loop.ticks} ticks in {seconds:.1f} s: mean return '
        f'{returns.mean():.3f} ± {half_width:.3f} (99%), U*(start) = {predicted:.3f}'
    )
    assert abs(returns.mean() - predicted) <= half_width
    assert rover.runtime.executive.dilatory_ticks == 0


def test_a_waiting_rover_no_ops_and_counts_when_a_checkin_is_late(loop, tmp_path):
    kappa, late = 4, 2
    link = loop.link()
    actions = loop.record(topics.ACTION)
    plans = loop.record(topics.PLAN)
    beliefs = loop.record(topics.BELIEF_PROBABILITIES)
    dilatory = loop.record(topics.DILATORY_TICKS)
    rover = loop.make_rover(
        map_file=SMALL_MAP,
        kappa=kappa,
        policy_file=str(tmp_path / 'policy.npz'),
        on_missed_pass='wait',
    )
    satellite = loop.make_satellite(map_file=SMALL_MAP, kappa=kappa, remaps=link.SATELLITE_REMAPS)
    grid, plans_of = rover.runtime.grid, rover.runtime.cached.policy.plans
    loop.start()
    start_plan = list(plans[-1][1].data)
    link.checkins.holding = True  # the next check-in is delayed by `late` ticks
    loop.step(
        kappa,
        until=lambda: (
            len(link.checkins.held) == 1 or satellite.runtime.link.last_applied < kappa - 1
        ),
    )
    loop.step(
        late,
        until=lambda: (
            satellite.runtime.link.last_applied == rover.runtime.executive.next_sequence - 1
        ),
    )
    issued = [conversions.command_of(message).action for _, message in actions]
    assert issued == start_plan + [NOOP_ACTION] * late
    assert start_plan == list(plans_of[grid.start_state])
    loop.spin_until(lambda: dilatory and dilatory[-1][1].data == late, 'the dilatory count')
    waited = [message.data for _, message in beliefs][-late - 1:]
    assert all(
        np.array_equal(belief, waited[0]) for belief in waited
    )  # the no-op keeps the belief

    link.checkins.release()
    loop.spin_until(loop.settled, 'the late check-in')
    state = satellite.runtime.link.checkin.state
    assert list(plans[-1][1].data) == list(plans_of[state])
    assert rover.runtime.executive.lateness == late
    np.testing.assert_array_equal(beliefs[-1][1].data, np.eye(grid.model.num_states)[state])
    loop.step(kappa)
    issued = [conversions.command_of(message).action for _, message in actions][kappa + late:]
    # The late plan runs until the next check-in is due (κ commands after the observed one),
    # then the rover waits again: the next check-in comes after the satellite applied them.
    assert issued[: kappa - late] == list(plans_of[state][: kappa - late])
    assert rover.runtime.executive.dilatory_ticks == late
    assert (rover.runtime.executive.missed_passes, rover.runtime.executive.late_passes) == (1, 1)


def test_rover_keeps_driving_from_its_belief_when_a_checkin_is_late(loop, tmp_path):
    kappa, late = 4, 2
    link = loop.link()
    actions = loop.record(topics.ACTION)
    plans = loop.record(topics.PLAN)
    beliefs = loop.record(topics.BELIEF_PROBABILITIES)
    rover = loop.make_rover(
        map_file=SMALL_MAP, kappa=kappa, policy_file=str(tmp_path / 'policy.npz')
    )
    satellite = loop.make_satellite(map_file=SMALL_MAP, kappa=kappa, remaps=link.SATELLITE_REMAPS)
    grid, policy = rover.runtime.grid, rover.runtime.cached.policy
    loop.start()
    start_plan = list(plans[-1][1].data)
    assert start_plan == list(policy.plans[grid.start_state])
    link.checkins.holding = True  # the next check-in is delayed by `late` ticks
    loop.step(
        kappa,
        until=lambda: (
            len(link.checkins.held) == 1 or satellite.runtime.link.last_applied < kappa - 1
        ),
    )
    at_the_pass, _ = compose_sequences(
        grid.model, np.array([grid.start_state]), np.array([start_plan])
    )
    loop.step(
        late,
        until=lambda: (
            satellite.runtime.link.last_applied == rover.runtime.executive.next_sequence - 1
        ),
    )
    issued = [conversions.command_of(message).action for _, message in actions]
    from_belief = best_sequence_for_belief(grid.model, at_the_pass[0], kappa, policy.values)
    assert issued == start_plan + list(from_belief.actions[:late])  # no no-op: it drove on
    assert list(plans[-1][1].data) == list(from_belief.actions)  # published when planned
    executive = rover.runtime.executive
    assert executive.missed_passes == 1 and executive.dilatory_ticks == 0

    link.checkins.release()
    loop.spin_until(loop.settled, 'the late check-in')
    state = satellite.runtime.link.checkin.state
    assert executive.lateness == late and executive.late_passes == 1
    # The belief: the observed cell through the commands issued since; the plan: the ticks left.
    belief, _ = compose_sequences(grid.model, np.array([state]), np.array([issued[kappa:]]))
    np.testing.assert_allclose(beliefs[-1][1].data, belief[0], rtol=0, atol=1e-12)
    replanned = best_sequence_for_belief(grid.model, belief[0], kappa - late, policy.values)
    assert list(plans[-1][1].data) == list(replanned.actions)
    loop.step(kappa - late)
    issued = [conversions.command_of(message).action for _, message in actions][kappa + late:]
    assert issued == list(replanned.actions)
    loop.step(kappa)
    assert executive.dilatory_ticks == 0 and executive.missed_passes == 1
