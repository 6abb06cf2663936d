"""
Topic names and QoS profiles of the psomdp_ros nodes: publishers and subscribers take both here.

Names are relative, so both nodes follow a namespace remap (``--ros-args -r __ns:=/rover1``),
except ``/diagnostics``, the ROS convention. Commands, check-in requests and check-ins are
reliable; map-like state (grids, value and belief vectors, the goal flag, the dilatory
count) is transient-local so late subscribers such as RViz get the latest message, and so
are the last 100 episode summaries. The check-in is transient-local with depth 1 as well.
Commands and check-ins carry liveliness ``MANUAL_BY_TOPIC`` with a lease of
OFFERED_LEASE_SECONDS (:mod:`psomdp_ros.liveliness` asserts it); the messages themselves are
:mod:`psomdp_ros.conversions`'.
"""

from __future__ import annotations

from typing import Callable, Dict, Optional, Sequence

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Path
from rclpy.duration import Duration
from rclpy.lifecycle import LifecycleNode, LifecyclePublisher
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSLivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.subscription import Subscription
from std_msgs.msg import (
    Bool,
    Float64,
    Float64MultiArray,
    Int32MultiArray,
    Int64MultiArray,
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
    """Return a reliable QoS profile keeping the last ``depth`` messages, with ``durability``."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=durability,
    )


OFFERED_LEASE_SECONDS = 0.25  # lease the heartbeat keeps; a watcher may request a longer one
HEARTBEAT_SECONDS = OFFERED_LEASE_SECONDS / 5


def alive_qos(qos: QoSProfile, lease_seconds: float) -> QoSProfile:
    """
    Return ``qos`` with liveliness asserted by the publisher (MANUAL_BY_TOPIC).

    The lease is ``lease_seconds``.
    """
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


def publisher(node: Node, topic: str, **kwargs: object) -> Publisher:
    """Return a publisher with the topic's type and QoS."""
    message_type, qos = SPECS[topic]
    return node.create_publisher(message_type, topic, qos, **kwargs)


def lifecycle_publishers(
    node: LifecycleNode, names: Sequence[str]
) -> Dict[str, LifecyclePublisher]:
    """
    Return a lifecycle publisher of each topic in ``names``, by topic name.

    A lifecycle publisher publishes only while its node is active.
    """
    return {name: lifecycle_publisher(node, name) for name in names}


def lifecycle_publisher(node: LifecycleNode, topic: str, **kwargs: object) -> LifecyclePublisher:
    """Return a lifecycle publisher with the topic's type and QoS."""
    message_type, qos = SPECS[topic]
    return node.create_lifecycle_publisher(message_type, topic, qos, **kwargs)


def subscription(
    node: Node,
    topic: str,
    callback: Callable,
    qos: Optional[QoSProfile] = None,
    **kwargs: object,
) -> Subscription:
    """
    Return a subscription with the topic's type and QoS.

    A given ``qos`` replaces the topic's; it must be compatible with the topic's publishers.
    """
    message_type, default_qos = SPECS[topic]
    return node.create_subscription(message_type, topic, callback, qos or default_qos, **kwargs)


def map_subscription(node: Node, name: str, callback: Callable) -> Subscription:
    """
    Return a subscription to a live OccupancyGrid on topic ``name``.

    Its QoS is reliable and transient local, as map_server publishes the map.
    """
    message_type, qos = SPECS[MAP]
    return node.create_subscription(message_type, name, callback, qos)
