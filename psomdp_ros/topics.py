"""
Topic names, QoS profiles and message conversions shared by the psomdp_ros nodes.

Names are relative, so both nodes follow a namespace remap (``--ros-args -r __ns:=/rover1``),
except ``/diagnostics``, the ROS convention. Commands, check-in requests and check-ins are
reliable; map-like state (grids, value and belief vectors, the goal flag, the dilatory
count) is transient-local so late subscribers such as RViz get the latest message, and so
are the last 100 episode summaries. The check-in is transient-local with depth 1 as well.

The protocol messages (:mod:`psomdp_core.execution.checkin_protocol`) are numeric arrays with one
layout dimension whose label lists their fields. Commands and check-ins are published
with liveliness ``MANUAL_BY_TOPIC`` asserted by a steady-clock heartbeat
(:class:`Heartbeat`): a subscriber that requests a lease (:func:`watched`) hears of a
dead or stalled peer when the lease runs out.
"""

from __future__ import annotations

import math
from typing import Callable, Dict, Sequence

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Path
import numpy as np
from psomdp_core.execution.checkin_protocol import (
    CheckinReport,
    CheckinRequest,
    Command,
    ModelIdentity,
)
from psomdp_core.execution.simulation import EpisodeResult
from psomdp_core.maps.gridworld import GridWorld
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSLivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from std_msgs.msg import (
    Bool,
    Float64,
    Float64MultiArray,
    Int32MultiArray,
    Int64MultiArray,
    MultiArrayDimension,
    UInt32,
)

ACTION = 'rover/action'
CHECKIN_REQUEST = 'rover/checkin_request'
PLAN = 'rover/plan'
BELIEF = 'rover/belief'
BELIEF_PROBABILITIES = 'rover/belief_probabilities'
VALUE_MAP = 'rover/value_map'
VALUES = 'rover/values'
DILATORY_TICKS = 'rover/dilatory_ticks'
CHECKIN = 'satellite/checkin'
CHECKIN_POSE = 'satellite/checkin_pose'
DIAGNOSTICS = '/diagnostics'
DISCOUNTED_RETURN = 'satellite/discounted_return'
GOAL_REACHED = 'satellite/goal_reached'
EPISODE_SUMMARY = 'satellite/episode_summary'
PATH = 'rover/path'
GOAL_POSE = 'goal_pose'  # what RViz's "2D Goal Pose" tool publishes
MAP = 'map'  # a live map's topic is a parameter (map_topic); map_server publishes on map


def reliable_qos(depth: int, durability: DurabilityPolicy) -> QoSProfile:
    """Reliable, keep last ``depth``, with the given durability."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=durability,
    )


OFFERED_LEASE_SECONDS = 0.25  # lease the heartbeat keeps; a watcher may request a longer one
HEARTBEAT_SECONDS = OFFERED_LEASE_SECONDS / 5


def alive_qos(qos: QoSProfile, lease_seconds: float) -> QoSProfile:
    """``qos`` with liveliness asserted by the publisher (MANUAL_BY_TOPIC) and this lease."""
    return QoSProfile(
        history=qos.history,
        depth=qos.depth,
        reliability=qos.reliability,
        durability=qos.durability,
        liveliness=QoSLivelinessPolicy.MANUAL_BY_TOPIC,
        liveliness_lease_duration=Duration(seconds=lease_seconds),
    )


COMMAND_QOS = alive_qos(reliable_qos(100, DurabilityPolicy.VOLATILE), OFFERED_LEASE_SECONDS)
REQUEST_QOS = reliable_qos(10, DurabilityPolicy.VOLATILE)
STREAM_QOS = reliable_qos(100, DurabilityPolicy.VOLATILE)
CHECKIN_QOS = alive_qos(reliable_qos(1, DurabilityPolicy.TRANSIENT_LOCAL), OFFERED_LEASE_SECONDS)
LATCHED_QOS = reliable_qos(1, DurabilityPolicy.TRANSIENT_LOCAL)
SUMMARY_QOS = reliable_qos(100, DurabilityPolicy.TRANSIENT_LOCAL)
DIAGNOSTICS_QOS = reliable_qos(10, DurabilityPolicy.VOLATILE)

# Message type and QoS of every topic: publishers and subscribers take both from here.
SPECS = {
    ACTION: (Int64MultiArray, COMMAND_QOS),
    CHECKIN_REQUEST: (Float64MultiArray, REQUEST_QOS),
    PLAN: (Int32MultiArray, STREAM_QOS),
    BELIEF: (OccupancyGrid, LATCHED_QOS),
    BELIEF_PROBABILITIES: (Float64MultiArray, LATCHED_QOS),
    VALUE_MAP: (OccupancyGrid, LATCHED_QOS),
    VALUES: (Float64MultiArray, LATCHED_QOS),
    DILATORY_TICKS: (UInt32, LATCHED_QOS),
    CHECKIN: (Float64MultiArray, CHECKIN_QOS),
    CHECKIN_POSE: (PoseStamped, LATCHED_QOS),
    DIAGNOSTICS: (DiagnosticArray, DIAGNOSTICS_QOS),
    DISCOUNTED_RETURN: (Float64, STREAM_QOS),
    GOAL_REACHED: (Bool, LATCHED_QOS),
    EPISODE_SUMMARY: (Float64MultiArray, SUMMARY_QOS),
    PATH: (Path, LATCHED_QOS),
    GOAL_POSE: (PoseStamped, reliable_qos(10, DurabilityPolicy.VOLATILE)),
    MAP: (OccupancyGrid, LATCHED_QOS),  # as map_server publishes it
}


def publisher(node: Node, topic: str, **kwargs):
    """Return a publisher with the topic's type and QoS."""
    message_type, qos = SPECS[topic]
    return node.create_publisher(message_type, topic, qos, **kwargs)


def subscription(node: Node, topic: str, callback: Callable, qos: QoSProfile = None, **kwargs):
    """
    Return a subscription with the topic's type and QoS.

    Or ``qos``, which must be compatible.
    """
    message_type, default_qos = SPECS[topic]
    return node.create_subscription(message_type, topic, callback, qos or default_qos, **kwargs)


def map_subscription(node: Node, name: str, callback: Callable):
    """
    Return a subscription to a live OccupancyGrid on topic ``name``.

    Reliable, transient local.
    """
    message_type, qos = SPECS[MAP]
    return node.create_subscription(message_type, name, callback, qos)


def watched(topic: str, timeout_seconds: float) -> QoSProfile:
    """
    Return the topic's QoS for a subscriber that is told of a silent publisher.

    The subscriber is told once the publisher has been silent for ``timeout_seconds``.
    """
    if not timeout_seconds >= OFFERED_LEASE_SECONDS:
        raise ValueError(
            'a liveliness timeout must be at least '
            f'{OFFERED_LEASE_SECONDS} s, got {timeout_seconds}'
        )
    return alive_qos(SPECS[topic][1], timeout_seconds)


class Heartbeat:
    """
    Asserts the liveliness of ``publishers`` every HEARTBEAT_SECONDS of steady (wall) time.

    Liveliness leases are wall-clock in DDS, also under simulated time; a node whose
    executor stops (a crash, a stall) stops asserting, and its watchers hear of it.
    """

    def __init__(self, node: Node, publishers: Sequence) -> None:
        self._publishers = list(publishers)
        self.timer = steady_timer(node, HEARTBEAT_SECONDS, self.beat)
        self.beat()

    def beat(self) -> None:
        for publisher in self._publishers:
            publisher.assert_liveliness()


class PeerWatch:
    """
    The liveliness of the ``peer`` publishing ``topic``, from a watched subscription's events.

    ``alive`` says whether a publisher is alive, ``gone_silent`` counts those whose lease ran
    out; each change is logged and ``on_change`` called.
    """

    def __init__(self, node: Node, peer: str, topic: str, on_change: Callable[[], None]) -> None:
        self._logger = node.get_logger()
        self._peer = peer
        self._topic = topic
        self._on_change = on_change
        self.alive = False
        self.gone_silent = 0

    def on_liveliness(self, info) -> None:
        """Serve as the ``liveliness`` callback of SubscriptionEventCallbacks."""
        self.alive = info.alive_count > 0
        if info.not_alive_count_change > 0:
            self.gone_silent += info.not_alive_count_change
            self._logger.warning(
                f'a {self._peer} went silent on {self._topic} (no liveliness within '
                f'peer_timeout); {info.alive_count} still alive'
            )
        elif info.alive_count_change > 0:
            self._logger.info(f'a {self._peer} is alive on {self._topic}')
        self._on_change()


def steady_timer(node: Node, seconds: float, callback: Callable):
    """Return a timer on the steady clock (wall time, also under use_sim_time)."""
    return node.create_timer(seconds, callback, clock=Clock(clock_type=ClockType.STEADY_TIME))


PLAN_LABEL = 'step'
STATE_LABEL = 'state'
SUMMARY_FIELDS = (
    'episode',
    'start_state',
    'ticks',
    'checkins',
    'goal_reached',
    'discounted_return',
)
SUMMARY_LABEL = ','.join(SUMMARY_FIELDS)


def _layout_dimension(label: str, size: int) -> MultiArrayDimension:
    return MultiArrayDimension(label=label, size=size, stride=size)


def plan_message(plan: Sequence[int]) -> Int32MultiArray:
    """Return a κ-step plan: one dimension labelled ``step``, action indices as data."""
    message = Int32MultiArray(data=[int(action) for action in plan])
    message.layout.dim.append(_layout_dimension(PLAN_LABEL, len(message.data)))
    return message


def state_vector_message(values: np.ndarray) -> Float64MultiArray:
    """One float per state (belief probabilities or values), dimension labelled ``state``."""
    message = Float64MultiArray(data=np.asarray(values, dtype=np.float64).tolist())
    message.layout.dim.append(_layout_dimension(STATE_LABEL, len(message.data)))
    return message


def summary_message(episode: int, start_state: int, result: EpisodeResult) -> Float64MultiArray:
    """Return an episode's outcome as the fields of SUMMARY_FIELDS, in that order."""
    data = [
        episode,
        start_state,
        result.ticks,
        result.checkins,
        float(result.reached),
        result.discounted_return,
    ]
    message = Float64MultiArray(data=[float(value) for value in data])
    message.layout.dim.append(_layout_dimension(SUMMARY_LABEL, len(data)))
    return message


def summary_fields(message: Float64MultiArray) -> Dict[str, float]:
    """Return the fields of an episode summary by name."""
    return dict(zip(SUMMARY_FIELDS, message.data))


COMMAND_FIELDS = ('rover', 'sequence', 'action')
IDENTITY_FIELDS = ('kappa', 'discount', 'fingerprint')
REQUEST_FIELDS = ('rover', 'next_sequence', *IDENTITY_FIELDS)
CHECKIN_FIELDS = (
    'satellite',
    'checkin',
    'rover',
    'follows',
    'lost_commands',
    'row',
    'col',
    *IDENTITY_FIELDS,
)


def _record_message(message_type, fields: Sequence[str], values: Sequence):
    message = message_type(data=list(values))
    message.layout.dim.append(_layout_dimension(','.join(fields), len(fields)))
    return message


def _record_fields(message, fields: Sequence[str]) -> Dict[str, float]:
    """
    Return a protocol message's fields by name.

    ValueError unless its layout lists exactly ``fields``.
    """
    label = ','.join(fields)
    labels = [dim.label for dim in message.layout.dim]
    if labels != [label] or len(message.data) != len(fields):
        raise ValueError(
            f'expected {len(fields)} values labelled {label!r}, '
            f'got {len(message.data)} labelled {labels}'
        )
    values = dict(zip(fields, message.data))
    if not all(np.isfinite(value) for value in values.values()):
        raise ValueError('non-finite field')
    return values


def _integer(value: float, name: str) -> int:
    if value != int(value):
        raise ValueError(f'{name} must be an integer, got {value}')
    return int(value)


def command_message(command: Command) -> Int64MultiArray:
    values = [command.rover, command.sequence, command.action]
    return _record_message(Int64MultiArray, COMMAND_FIELDS, values)


def command_of(message: Int64MultiArray) -> Command:
    """Return the command a message carries; ValueError for a malformed one."""
    fields = _record_fields(message, COMMAND_FIELDS)
    return Command(**{name: int(value) for name, value in fields.items()})


def _identity_values(identity: ModelIdentity) -> list:
    return [float(identity.kappa), identity.discount, float(identity.fingerprint)]


def _identity_of(fields: dict) -> ModelIdentity:
    return ModelIdentity(
        kappa=_integer(fields['kappa'], 'kappa'),
        discount=fields['discount'],
        fingerprint=_integer(fields['fingerprint'], 'fingerprint'),
    )


def request_message(request: CheckinRequest) -> Float64MultiArray:
    values = [
        float(request.rover),
        float(request.next_sequence),
        *_identity_values(request.identity),
    ]
    return _record_message(Float64MultiArray, REQUEST_FIELDS, values)


def request_of(message: Float64MultiArray) -> CheckinRequest:
    """Return the check-in request a message carries; ValueError for a malformed one."""
    fields = _record_fields(message, REQUEST_FIELDS)
    return CheckinRequest(
        rover=_integer(fields['rover'], 'rover'),
        next_sequence=_integer(fields['next_sequence'], 'next_sequence'),
        identity=_identity_of(fields),
    )


def checkin_message(grid: GridWorld, report: CheckinReport) -> Float64MultiArray:
    """
    Return a check-in.

    The protocol fields and the observed cell (row, col) of ``report.state``.
    """
    row, col = (float(index) for index in grid.cells[report.state])
    values = [
        report.satellite,
        report.index,
        report.rover,
        report.follows,
        report.lost_commands,
        row,
        col,
    ]
    values = [*map(float, values), *_identity_values(report.identity)]
    return _record_message(Float64MultiArray, CHECKIN_FIELDS, values)


def checkin_of(message: Float64MultiArray, grid: GridWorld) -> CheckinReport:
    """
    Return the check-in a message carries, its cell mapped to a state of ``grid``.

    None if it is none.

    ValueError for a malformed message.
    """
    fields = _record_fields(message, CHECKIN_FIELDS)
    integers = {name: _integer(fields[name], name) for name in CHECKIN_FIELDS[:7]}
    try:
        state = grid.state_at(integers['row'], integers['col'])
    except ValueError:
        state = None
    return CheckinReport(
        satellite=integers['satellite'],
        index=integers['checkin'],
        rover=integers['rover'],
        follows=integers['follows'],
        lost_commands=integers['lost_commands'],
        identity=_identity_of(fields),
        state=state,
    )


def diagnostics_message(
    node: Node, level: bytes, message: str, values: Dict[str, object]
) -> DiagnosticArray:
    """
    Return the node's status for /diagnostics (what rqt_robot_monitor shows).

    One DiagnosticStatus.
    """
    status = DiagnosticStatus(
        level=level,
        name=f'psomdp: {node.get_name()}',
        message=message,
        hardware_id=node.get_fully_qualified_name(),
        values=[KeyValue(key=key, value=str(value)) for key, value in values.items()],
    )
    array = DiagnosticArray(status=[status])
    array.header.stamp = node.get_clock().now().to_msg()
    return array


def occupancy_grid(grid: GridWorld, fractions: np.ndarray, frame_id: str, stamp) -> OccupancyGrid:
    """
    Return a per-state quantity in [0, 1] as an RViz-ready grid: 0–100 per cell, -1 on obstacles.

    Cells, origin and resolution are the map's cell geometry
    (psomdp_core.maps.cell_geometry.CellGeometry.layer):
    the grid lies exactly over the map's cells,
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


def pose_message(grid: GridWorld, state: int, frame_id: str, stamp) -> PoseStamped:
    """Return the pose of ``state``'s cell centre in metres."""
    message = PoseStamped()
    message.header.frame_id = frame_id
    message.header.stamp = stamp
    message.pose.position.x, message.pose.position.y = grid.position_of(state)
    message.pose.orientation.w = 1.0
    return message


def path_message(grid: GridWorld, states: Sequence[int], frame_id: str, stamp) -> Path:
    """Return the cell centres of ``states`` as a path (a most likely plan path, for RViz)."""
    message = Path()
    message.header.frame_id = frame_id
    message.header.stamp = stamp
    for x, y in grid.geometry.centres(grid.cells[np.asarray(states, dtype=np.int64)]):
        pose = PoseStamped()
        pose.header = message.header
        pose.pose.position.x, pose.pose.position.y = float(x), float(y)
        pose.pose.orientation.w = 1.0
        message.poses.append(pose)
    return message


def occupancy_fields(message: OccupancyGrid) -> tuple:
    """
    Return (data, width, height, resolution, (x, y, yaw)) of a map message.

    These are the arguments of psomdp_core.maps.live_world.LiveWorld.on_map;
    yaw comes from the origin's
    quaternion.
    """
    info = message.info
    rotation = info.origin.orientation
    yaw = math.atan2(
        2.0 * (rotation.w * rotation.z + rotation.x * rotation.y),
        1.0 - 2.0 * (rotation.y**2 + rotation.z**2),
    )
    origin = (info.origin.position.x, info.origin.position.y, yaw)
    data = np.asarray(message.data, dtype=np.int64)
    return data, info.width, info.height, info.resolution, origin
