"""
A live map and a live goal.

Solved in the background while the loop keeps ticking, taken over at the next check-in, and the new
goal reached in the simulated world.

The ``loop`` harness (conftest.py) runs both nodes on simulated time. The test publishes an
OccupancyGrid on ``map`` (as map_server would) and a goal on ``goal_pose`` (as RViz's
"2D Goal Pose" does), and counts the commands that arrive while the rover solves.
"""

from __future__ import annotations

from common import MAPS_DIRECTORY
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid
import numpy as np
from psomdp_core.execution.checkin_protocol import ModelIdentity, PREVIOUS_WORLD
from psomdp_core.maps.gridworld import load_map
from psomdp_core.maps.live_world import LiveWorld
from psomdp_core.maps.occupancy import OCCUPIED
from psomdp_core.tools.plan_path import most_likely_path
from psomdp_ros import conversions, topics
from psomdp_ros.live_map_input import LiveMapInput
from psomdp_ros.log_lines import NodeLog
from psomdp_ros.message_guard import MessageGuard
from rclpy.node import Node
from rclpy.parameter import Parameter

CRATER_MAP = str(MAPS_DIRECTORY / 'crater_field.yaml')
LARGE_MAP = str(MAPS_DIRECTORY / 'crater_field_60x30.yaml')  # 1502 free cells
KAPPA = 8  # the 60 x 30 map solves in about a second at κ = 8: many ticks meanwhile
TICK_LIMIT = 20000  # a safety net: the harness ticks as fast as the nodes handle them


def map_server_message(values: np.ndarray, resolution: float, origin) -> OccupancyGrid:
    """
    Return the OccupancyGrid map_server publishes for pixel ``values``.

    Image row 0 at the top.
    """
    message = OccupancyGrid()
    message.header.frame_id = 'map'
    message.info.resolution = resolution
    message.info.height, message.info.width = values.shape
    message.info.origin.position.x, message.info.origin.position.y = origin
    message.info.origin.orientation.w = 1.0
    message.data = values[::-1].ravel().tolist()
    return message


def goal_message(x: float, y: float, frame_id: str = 'map') -> PoseStamped:
    message = PoseStamped()
    message.header.frame_id = frame_id
    message.pose.position.x, message.pose.position.y = x, y
    message.pose.orientation.w = 1.0
    return message


def step_until_switched(loop, actions, checkins):
    """
    Step until the rover runs another session's plan.

    The commands that arrived while it was solving, and the ticks from the end of the solve to
    the switch.
    """
    rover = loop.rover
    old = rover.runtime.executive
    during_solve, solved_at = 0, None
    while rover.runtime.executive is old:
        assert loop.ticks < TICK_LIMIT, 'the rover never switched'
        pending = rover.runtime.solver.pending
        before = len(actions)
        loop.step()
        if pending and rover.runtime.solver.pending:
            during_solve += len(actions) - before
        if solved_at is None and not rover.runtime.solver.pending:
            solved_at = loop.ticks
    switch_tick = loop.ticks
    assert old.dilatory_ticks == 0  # the old plan ran on while the rover solved
    assert any(label == switch_tick for label, _ in checkins)  # taken over at a check-in
    return during_solve, switch_tick - solved_at


def test_live_map_and_goal_are_solved_while_ticking_and_the_new_goal_is_reached(loop, tmp_path):
    checkins = loop.record(topics.CHECKIN)
    actions = loop.listen(topics.ACTION)
    paths = loop.listen(topics.PATH)
    summaries = loop.listen(topics.EPISODE_SUMMARY)
    rover = loop.make_rover(
        map_file=LARGE_MAP, kappa=KAPPA, map_topic='map', policy_file=str(tmp_path / 'policy.npz')
    )
    satellite = loop.make_satellite(map_file=LARGE_MAP, kappa=KAPPA, map_topic='map', seed=3)
    map_pub, goal_pub = loop.publisher(topics.MAP), loop.publisher(topics.GOAL_POSE)
    loop.start()
    loop.spin_until(lambda: paths, 'the plan path of the first check-in')
    first = paths[-1][1]
    assert first.header.frame_id == 'map'
    assert len(first.poses) == KAPPA + 1  # the check-in cell, then one cell per action
    start = first.poses[0].pose.position
    assert (start.x, start.y) == rover.runtime.grid.position_of(rover.runtime.grid.start_state)

    # A live map: the same crater field with one more boulder, east of the start cell.
    occupancy = rover.runtime.grid.occupancy
    values = occupancy.values.copy()
    start_row, start_col = rover.runtime.grid.cells[rover.runtime.grid.start_state]
    k = rover.runtime.grid.geometry.pixels_per_cell
    values[start_row * k + k // 2, (start_col + 1) * k + k // 2] = OCCUPIED
    map_pub.publish(map_server_message(values, occupancy.resolution, occupancy.origin))
    loop.spin_until(lambda: rover.runtime.solver.pending, 'the background solve of the map')
    during_solve, switch_delay = step_until_switched(loop, actions, checkins)
    assert during_solve > 0 and switch_delay <= KAPPA
    assert rover.runtime.executive.dropped[PREVIOUS_WORLD] == 1  # the check-in the switch took
    assert rover.runtime.grid.state_at(start_row, start_col) == rover.runtime.grid.start_state
    blocked = (int(start_row), int(start_col) + 1)
    assert blocked not in {tuple(cell) for cell in rover.runtime.grid.cells}
    loop.step(until=loop.settled)
    assert ModelIdentity.of_world(satellite.runtime.grid) == ModelIdentity.of_world(
        rover.runtime.grid
    )
    assert satellite.runtime.link.rover == rover.runtime.executive.session

    # Refused, changing nothing: a goal in the boulder's cell, one in another frame, a rotated map.
    target = rover.live_map.targets.target
    goal_pub.publish(goal_message(*rover.runtime.grid.geometry.centres([blocked])[0]))
    goal_pub.publish(goal_message(0.0, 0.0, frame_id='odom'))
    rotated = map_server_message(values, occupancy.resolution, occupancy.origin)
    rotated.info.origin.orientation.z, rotated.info.origin.orientation.w = 0.2474, 0.9689
    map_pub.publish(rotated)
    refusals = [node.live_map.inputs.refused for node in (rover, satellite)]
    loop.spin_until(
        lambda: all((refused['goal'], refused['map']) == (2, 1) for refused in refusals),
        'the refusals of both nodes',
    )
    assert rover.live_map.targets.target is target and not rover.runtime.solver.pending
    # A live goal halfway along the current most likely path.
    model, plans = rover.runtime.grid.model, rover.runtime.cached.policy.plans
    path = most_likely_path(model, plans, rover.runtime.grid.start_state, periods=model.num_states)
    goal_state = int(path[len(path) // 2])
    goal_cell = tuple(int(index) for index in rover.runtime.grid.cells[goal_state])
    goal_pub.publish(goal_message(*rover.runtime.grid.position_of(goal_state)))
    loop.spin_until(lambda: rover.runtime.solver.pending, 'the background solve of the goal')
    during_solve, switch_delay = step_until_switched(loop, actions, checkins)
    assert during_solve > 0 and switch_delay <= KAPPA
    assert [tuple(rover.runtime.grid.cells[goal]) for goal in rover.runtime.grid.goal_states] == [
        goal_cell
    ]

    while not satellite.world.goal_reached:
        assert loop.ticks < TICK_LIMIT, 'the new goal was never reached'
        loop.step()
    satellite_goals = [
        tuple(satellite.runtime.grid.cells[goal]) for goal in satellite.runtime.grid.goal_states
    ]
    assert satellite_goals == [goal_cell]
    loop.spin_until(lambda: summaries, 'the episode summary')
    assert conversions.summary_fields(summaries[-1][1])['goal_reached'] == 1.0


def test_published_grids_lie_over_the_occupancy_map_cells(loop, tmp_path):
    """Map file → model → the OccupancyGrid the rover publishes → the same cells (metres)."""
    value_maps = loop.listen(topics.VALUE_MAP)
    rover = loop.make_rover(map_file=CRATER_MAP, kappa=2, policy_file=str(tmp_path / 'policy.npz'))
    loop.spin_until(lambda: value_maps, 'the value map')
    message = value_maps[-1][1]
    info, grid = message.info, rover.runtime.grid
    assert (info.width, info.height) == (grid.num_cols, grid.num_rows)
    assert info.resolution == np.float32(grid.cell_size)
    assert (info.origin.position.x, info.origin.position.y) == grid.occupancy.origin  # no overhang
    data = np.array(message.data).reshape(info.height, info.width)
    centres = np.array([grid.position_of(state) for state in range(grid.model.num_states)])
    columns = np.floor((centres[:, 0] - info.origin.position.x) / info.resolution).astype(int)
    rows = np.floor((centres[:, 1] - info.origin.position.y) / info.resolution).astype(int)
    assert np.all(data[rows, columns] >= 0)  # every state's centre falls in a valued cell
    assert np.count_nonzero(data >= 0) == grid.model.num_states  # and obstacles are −1
    world = LiveWorld(grid).receive_map(
        [0 if value >= 0 else 100 for value in message.data],
        info.width,
        info.height,
        info.resolution,
        (info.origin.position.x, info.origin.position.y, 0.0),
    )
    assert world.rows == grid.rows


def test_a_new_kappa_keeps_the_live_map_on_both_nodes(loop, tmp_path):
    """Both nodes went back to the map file's cells; the latched map never came again."""
    rover = loop.make_rover(
        map_file=CRATER_MAP, kappa=4, map_topic='map', policy_file=str(tmp_path / 'policy.npz')
    )
    satellite = loop.make_satellite(map_file=CRATER_MAP, kappa=4, map_topic='map')
    map_pub = loop.publisher(topics.MAP)
    loop.start()
    grid = rover.runtime.grid
    values = grid.occupancy.values.copy()
    row, col = grid.cells[grid.start_state]
    k = grid.geometry.pixels_per_cell
    values[row * k + k // 2, (col + 1) * k + k // 2] = OCCUPIED  # a boulder east of the start
    map_pub.publish(map_server_message(values, grid.occupancy.resolution, grid.occupancy.origin))
    boulder = (int(row), int(col) + 1)

    def live_everywhere(kappa):
        worlds = [node.live_map.targets.target for node in (rover, satellite)]
        return all(
            boulder not in {tuple(cell) for cell in world.cells} and world.model.kappa == kappa
            for world in worlds
        )

    loop.spin_until(lambda: live_everywhere(4), 'the live map on both nodes')
    for node in (satellite, rover):
        [result] = node.set_parameters([Parameter('kappa', value=5)])
        assert result.successful
    assert live_everywhere(5)
    assert ModelIdentity.of_world(rover.live_map.targets.target) == satellite.runtime.link.identity
    for node in (satellite, rover):  # the same map file again, as ros2 param load sets it
        [result] = node.set_parameters([Parameter('map_file', value=CRATER_MAP)])
        assert result.successful
    assert live_everywhere(5)


class RecordingLogger:
    """A logger that keeps the lines it is given, whatever their level."""

    def __init__(self):
        self.lines = []

    def info(self, text):
        self.lines.append(text)

    warning = error = info


def test_a_flood_of_refused_goals_is_one_short_warning_and_every_one_counted(ros_context):
    """300 goals with a 1 MB frame id each wrote 600 MB of log lines per node in 14 s."""
    node = Node('flooded', context=ros_context)
    logger = RecordingLogger()
    grid = LiveWorld(load_map(MAPS_DIRECTORY / 'rover_4x7.yaml'))
    live = LiveMapInput(
        node, grid, '', 'map', lambda world, what: None, MessageGuard(logger.warning),
        NodeLog(logger, lambda: 60.0),
    )
    try:
        for _ in range(50):
            live._on_goal_message(goal_message(0.5, 0.5, frame_id='x' * 1_000_000))
        assert live.inputs.wait(60.0)
    finally:
        live.close()
        node.destroy_node()
    assert live.refused_counts()['goals refused'] == 50
    [line] = logger.lines
    assert line.startswith("refusing the goal (0.5, 0.5) m: frame 'xxx") and len(line) < 200
    assert '(1000002 characters)' in line
