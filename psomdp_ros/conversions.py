"""
Message conversions of the psomdp_ros nodes: protocol records, grids, poses, paths, diagnostics.

The protocol messages (:mod:`psomdp_core.execution.checkin_protocol`) are numeric arrays with one
layout dimension whose label lists their fields; a message that does not read as its record
raises MalformedMessageError naming what is wrong.
"""

from __future__ import annotations

import math
from typing import Dict, Optional, Sequence

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Path
import numpy as np
from psomdp_core.execution.checkin_protocol import (
    CheckinReport,
    CheckinRequest,
    Command,
    LARGEST_SESSION,
    MalformedMessageError,
    ModelIdentity,
    NO_COMMAND,
    NO_ROVER,
)
from psomdp_core.execution.simulation import EpisodeResult
from psomdp_core.execution.status import Status
from psomdp_core.maps.gridworld import GridWorld, NoFreeCellError
from psomdp_core.validation import shown
from rclpy.node import Node
from std_msgs.msg import (
    Float64MultiArray,
    Int32MultiArray,
    Int64MultiArray,
    MultiArrayDimension,
)

PLAN_LABEL = 'step'
SESSION_RANGE = (NO_ROVER + 1, LARGEST_SESSION)
CHECKIN_RANGES = {
    'satellite': SESSION_RANGE,
    'checkin': (0, None),
    'rover': (NO_ROVER, LARGEST_SESSION),  # NO_ROVER: the check-in follows no rover
    'follows': (NO_COMMAND, None),
    'lost_commands': (0, None),
}
"""The ranges of a check-in's integer fields (the rest: any integer); a replay with its
satellite session set to −1 was taken as fresh."""
QUATERNION_NORM_TOLERANCE = 1e-3
"""How far from 1 the norm of a map origin's quaternion may be (rounded to float32 and back,
it is within 1e-7)."""
QUATERNION_TILT_TOLERANCE = 1e-6
"""The largest roll or pitch part, ``hypot(x, y)`` of the normalised quaternion, of a map lying
in its plane."""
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
    """Return a κ-step plan as a message: one dimension labelled ``step``, actions as data."""
    message = Int32MultiArray(data=[int(action) for action in plan])
    message.layout.dim.append(_layout_dimension(PLAN_LABEL, len(message.data)))
    return message


def state_vector_message(values: np.ndarray) -> Float64MultiArray:
    """Return one float per state (belief probabilities or values), dimension ``state``."""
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
    'phase',
    *IDENTITY_FIELDS,
)


def _record_message(message_type, fields: Sequence[str], values: Sequence):
    message = message_type(data=list(values))
    message.layout.dim.append(_layout_dimension(','.join(fields), len(fields)))
    return message


def _record_fields(message, fields: Sequence[str]) -> Dict[str, float]:
    """
    Return a protocol message's fields by name.

    Raise MalformedMessageError unless its layout lists exactly ``fields``, all finite.
    """
    label = ','.join(fields)
    labels = [dim.label for dim in message.layout.dim]
    if labels != [label] or len(message.data) != len(fields):
        raise MalformedMessageError(
            f'expected {len(fields)} values labelled {label!r}, '
            f'got {len(message.data)} labelled {labels}'
        )
    values = dict(zip(fields, message.data))
    if not all(np.isfinite(value) for value in values.values()):
        raise MalformedMessageError('non-finite field')
    return values


def _integer(
    value: float, name: str, lowest: Optional[int] = None, highest: Optional[int] = None
) -> int:
    """Return a field as an integer; MalformedMessageError unless one in [lowest, highest]."""
    if value != int(value):
        raise MalformedMessageError(f'{name} must be an integer, got {shown(value)}')
    integer = int(value)
    if (lowest is not None and integer < lowest) or (highest is not None and integer > highest):
        bounds = f'[{"" if lowest is None else lowest}, {"" if highest is None else highest}]'
        raise MalformedMessageError(f'{name} must lie in {bounds}, got {shown(integer)}')
    return integer


def _session(value: float, name: str) -> int:
    """Return a session field, 1 … LARGEST_SESSION (a forged one may be anything)."""
    return _integer(value, name, *SESSION_RANGE)


def command_message(command: Command) -> Int64MultiArray:
    values = [command.rover, command.sequence, command.action]
    return _record_message(Int64MultiArray, COMMAND_FIELDS, values)


def command_of(message: Int64MultiArray) -> Command:
    """Return the command a message carries; raise MalformedMessageError if it is malformed."""
    fields = _record_fields(message, COMMAND_FIELDS)
    return Command(
        rover=_session(fields['rover'], 'rover'),
        sequence=int(fields['sequence']),
        action=int(fields['action']),
    )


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
    """
    Return the check-in request a message carries.

    Raise MalformedMessageError for a malformed one, and for a negative ``next_sequence``.
    """
    fields = _record_fields(message, REQUEST_FIELDS)
    next_sequence = _integer(fields['next_sequence'], 'next_sequence')
    if next_sequence < 0:
        raise MalformedMessageError(f'next_sequence must be >= 0, got {next_sequence}')
    return CheckinRequest(
        rover=_session(fields['rover'], 'rover'),
        next_sequence=next_sequence,
        identity=_identity_of(fields),
    )


def checkin_message(grid: GridWorld, report: CheckinReport) -> Float64MultiArray:
    """
    Return a check-in message.

    It holds the protocol fields and the observed cell (row, col) of ``report.state``.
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
        report.phase,
    ]
    values = [*map(float, values), *_identity_values(report.identity)]
    return _record_message(Float64MultiArray, CHECKIN_FIELDS, values)


def checkin_of(message: Float64MultiArray, grid: GridWorld) -> CheckinReport:
    """
    Return the check-in a message carries, its cell mapped to a state of ``grid``.

    Its ``state`` is None when the cell is no free cell of ``grid``. Raises
    MalformedMessageError for a malformed message.
    """
    fields = _record_fields(message, CHECKIN_FIELDS)
    integers = {
        name: _integer(fields[name], name, *CHECKIN_RANGES.get(name, (None, None)))
        for name in CHECKIN_FIELDS[:8]
    }
    try:
        state = grid.state_at(integers['row'], integers['col'])
    except NoFreeCellError:
        state = None
    return CheckinReport(
        satellite=integers['satellite'],
        index=integers['checkin'],
        rover=integers['rover'],
        follows=integers['follows'],
        lost_commands=integers['lost_commands'],
        identity=_identity_of(fields),
        state=state,
        phase=integers['phase'],
    )


def diagnostics_message(node: Node, status: Status, values: Dict[str, object]) -> DiagnosticArray:
    """
    Return the node's status for /diagnostics (what rqt_robot_monitor shows).

    It holds one DiagnosticStatus: the level and summary of ``status``, ``values`` as text,
    named by the node's fully qualified name (two rovers in their namespaces were both
    ``psomdp: rover_planner``, one entry to a monitor that keys them by name).
    """
    message = DiagnosticStatus(
        level=bytes([status.level]),
        name=f'psomdp: {node.get_fully_qualified_name()}',
        message=status.summary,
        hardware_id=node.get_fully_qualified_name(),
        values=[KeyValue(key=key, value=str(value)) for key, value in values.items()],
    )
    array = DiagnosticArray(status=[message])
    array.header.stamp = node.get_clock().now().to_msg()
    return array


def occupancy_grid(
    grid: GridWorld, fractions: np.ndarray, frame_id: str, stamp: Time
) -> OccupancyGrid:
    """
    Return a per-state quantity in [0, 1] as an RViz-ready grid: 0–100 per cell, -1 on obstacles.

    Cells, origin and resolution are the map's cell geometry
    (:meth:`psomdp_core.maps.cell_geometry.CellGeometry.layer`), so the grid lies exactly
    over the map's cells, and for an occupancy map over its nav2 map.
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


def value_map(grid: GridWorld, values: np.ndarray, frame_id: str, stamp: Time) -> OccupancyGrid:
    """Return state values as an RViz-ready grid: lowest 0, highest 100 (all 0 when equal)."""
    low, high = values.min(), values.max()
    fractions = (values - low) / (high - low) if high > low else values * 0.0
    return occupancy_grid(grid, fractions, frame_id, stamp)


def pose_message(grid: GridWorld, state: int, frame_id: str, stamp: Time) -> PoseStamped:
    """Return the pose of ``state``'s cell centre in metres."""
    message = PoseStamped()
    message.header.frame_id = frame_id
    message.header.stamp = stamp
    message.pose.position.x, message.pose.position.y = grid.position_of(state)
    message.pose.orientation.w = 1.0
    return message


def path_message(grid: GridWorld, states: Sequence[int], frame_id: str, stamp: Time) -> Path:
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

    These are the arguments of psomdp_core.maps.live_world.LiveWorld.receive_map; yaw comes
    from the origin's quaternion, normalised (the map's checks refuse any but 0). ValueError
    names an orientation that is no unit quaternion (norm off 1 by more than
    ``QUATERNION_NORM_TOLERANCE``), or one that tilts the map out of its plane (roll or pitch):
    (0, 0, 0.1, 0), a half turn about z, read as yaw 0 before, and (1, 0, 0, 0), a mirror.
    ``data`` is the message's own array (not copied: its size is checked before conversion).
    """
    info = message.info
    rotation = info.origin.orientation
    x, y, z, w = rotation.x, rotation.y, rotation.z, rotation.w
    norm = math.hypot(x, y, z, w)  # never OverflowError: a huge component makes inf
    if not abs(norm - 1.0) <= QUATERNION_NORM_TOLERANCE:  # NaN too
        raise ValueError(
            f'the map origin orientation ({x:g}, {y:g}, {z:g}, {w:g}) is not a unit '
            f'quaternion (norm {norm:g})'
        )
    x, y, z, w = (component / norm for component in (x, y, z, w))
    if math.hypot(x, y) > QUATERNION_TILT_TOLERANCE:
        raise ValueError(
            f'the map origin orientation ({rotation.x:g}, {rotation.y:g}, {rotation.z:g}, '
            f'{rotation.w:g}) tilts the map out of its plane (roll or pitch)'
        )
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    origin = (info.origin.position.x, info.origin.position.y, yaw)
    return message.data, info.width, info.height, info.resolution, origin
