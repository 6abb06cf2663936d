"""Topic names, QoS profiles and message conversions shared by the psomdp_ros nodes.

Names are relative, so both nodes follow a namespace remap (``--ros-args -r __ns:=/rover1``).
Commands and check-ins are reliable; map-like state (grids, value and belief vectors, the
goal flag, the dilatory count) is transient-local so late subscribers such as RViz get the
latest message, and so are the last 100 episode summaries. The check-in is transient-local
with depth 1 as well: a rover that starts after the satellite still receives the check-in
it has to start from.
"""

from __future__ import annotations

from typing import Callable, Dict, Sequence

import numpy as np
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Bool, Float64, Float64MultiArray, Int32, Int32MultiArray, MultiArrayDimension, UInt32

from psomdp_core.gridworld import GridWorld
from psomdp_core.simulation import EpisodeResult

ACTION = "rover/action"
PLAN = "rover/plan"
BELIEF = "rover/belief"
BELIEF_PROBABILITIES = "rover/belief_probabilities"
VALUE_MAP = "rover/value_map"
VALUES = "rover/values"
DILATORY_TICKS = "rover/dilatory_ticks"
CHECKIN = "satellite/checkin"
DISCOUNTED_RETURN = "satellite/discounted_return"
GOAL_REACHED = "satellite/goal_reached"
EPISODE_SUMMARY = "satellite/episode_summary"


def reliable_qos(depth: int, durability: DurabilityPolicy) -> QoSProfile:
    """Reliable, keep last ``depth``, with the given durability."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=ReliabilityPolicy.RELIABLE, durability=durability
    )


COMMAND_QOS = reliable_qos(100, DurabilityPolicy.VOLATILE)
STREAM_QOS = reliable_qos(100, DurabilityPolicy.VOLATILE)
CHECKIN_QOS = reliable_qos(1, DurabilityPolicy.TRANSIENT_LOCAL)
LATCHED_QOS = reliable_qos(1, DurabilityPolicy.TRANSIENT_LOCAL)
SUMMARY_QOS = reliable_qos(100, DurabilityPolicy.TRANSIENT_LOCAL)

# Message type and QoS of every topic: publishers and subscribers take both from here.
SPECS = {
    ACTION: (Int32, COMMAND_QOS),
    PLAN: (Int32MultiArray, COMMAND_QOS),
    BELIEF: (OccupancyGrid, LATCHED_QOS),
    BELIEF_PROBABILITIES: (Float64MultiArray, LATCHED_QOS),
    VALUE_MAP: (OccupancyGrid, LATCHED_QOS),
    VALUES: (Float64MultiArray, LATCHED_QOS),
    DILATORY_TICKS: (UInt32, LATCHED_QOS),
    CHECKIN: (PoseStamped, CHECKIN_QOS),
    DISCOUNTED_RETURN: (Float64, STREAM_QOS),
    GOAL_REACHED: (Bool, LATCHED_QOS),
    EPISODE_SUMMARY: (Float64MultiArray, SUMMARY_QOS),
}


def publisher(node: Node, topic: str):
    message_type, qos = SPECS[topic]
    return node.create_publisher(message_type, topic, qos)


def subscription(node: Node, topic: str, callback: Callable, qos: QoSProfile = None, **kwargs):
    """A subscription with the topic's type and QoS (or ``qos``, which must be compatible)."""
    message_type, default_qos = SPECS[topic]
    return node.create_subscription(message_type, topic, callback, qos or default_qos, **kwargs)


PLAN_LABEL = "step"
STATE_LABEL = "state"
SUMMARY_FIELDS = ("episode", "start_state", "ticks", "checkins", "goal_reached", "discounted_return")
SUMMARY_LABEL = ",".join(SUMMARY_FIELDS)


def _layout_dimension(label: str, size: int) -> MultiArrayDimension:
    return MultiArrayDimension(label=label, size=size, stride=size)


def plan_message(plan: Sequence[int]) -> Int32MultiArray:
    """A κ-step plan: one dimension labelled ``step``, action indices as data."""
    message = Int32MultiArray(data=[int(action) for action in plan])
    message.layout.dim.append(_layout_dimension(PLAN_LABEL, len(message.data)))
    return message


def state_vector_message(values: np.ndarray) -> Float64MultiArray:
    """One float per state (belief probabilities or values), dimension labelled ``state``."""
    message = Float64MultiArray(data=[float(value) for value in values])
    message.layout.dim.append(_layout_dimension(STATE_LABEL, len(message.data)))
    return message


def summary_message(episode: int, start_state: int, result: EpisodeResult) -> Float64MultiArray:
    """An episode's outcome as the fields of SUMMARY_FIELDS, in that order."""
    data = [episode, start_state, result.ticks, result.checkins, float(result.reached), result.discounted_return]
    message = Float64MultiArray(data=[float(value) for value in data])
    message.layout.dim.append(_layout_dimension(SUMMARY_LABEL, len(data)))
    return message


def summary_fields(message: Float64MultiArray) -> Dict[str, float]:
    """The fields of an episode summary by name."""
    return dict(zip(SUMMARY_FIELDS, message.data))


def occupancy_grid(grid: GridWorld, fractions: np.ndarray, frame_id: str, stamp) -> OccupancyGrid:
    """A per-state quantity in [0, 1] as an RViz-ready grid: 0–100 per cell, -1 on obstacles.

    Cells, origin and resolution are the map's cell geometry
    (psomdp_core.cell_geometry.CellGeometry.layer): the grid lies exactly over the map's cells,
    for an occupancy map over its nav2 map.
    """
    geometry = grid.geometry
    percent = np.rint(100.0 * np.clip(fractions, 0.0, 1.0)).astype(np.int8)
    layer = geometry.layer(grid.cells, percent)
    message = OccupancyGrid()
    message.header.frame_id = frame_id
    message.header.stamp = stamp
    message.info.map_load_time = stamp
    message.info.resolution = float(geometry.cell_size)
    message.info.width = geometry.num_cols
    message.info.height = geometry.num_rows
    message.info.origin.position.x, message.info.origin.position.y = geometry.grid_origin
    message.info.origin.orientation.w = 1.0
    message.data = layer.ravel().tolist()
    return message


def checkin_message(grid: GridWorld, state: int, frame_id: str, stamp) -> PoseStamped:
    """The pose of ``state``'s cell centre in metres."""
    message = PoseStamped()
    message.header.frame_id = frame_id
    message.header.stamp = stamp
    message.pose.position.x, message.pose.position.y = grid.position_of(state)
    message.pose.orientation.w = 1.0
    return message
