"""
psomdp_ros.topics: the topic table, the helpers on real nodes, the message conversions.

Every topic's type and QoS are checked against the topic table of docs/ros.md; the publisher and
subscription helpers and the liveliness heartbeat run on real nodes in a fresh Context.
"""

from __future__ import annotations

import functools
import math
import re

from builtin_interfaces.msg import Time
from common import REPO_ROOT
from diagnostic_msgs.msg import DiagnosticStatus
from nav_msgs.msg import OccupancyGrid
import numpy as np
from psomdp_core.execution.checkin_protocol import (
    CheckinReport,
    CheckinRequest,
    Command,
    MalformedMessageError,
    ModelIdentity,
)
from psomdp_core.execution.simulation import EpisodeResult
from psomdp_core.execution.status import Level, Status
from psomdp_core.maps.gridworld import build_grid_world, GridRewards, MotionNoise
from psomdp_ros import conversions, liveliness, topics
import pytest
from rclpy.clock import ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSLivelinessPolicy,
    ReliabilityPolicy,
)
from rclpy.task import Future
from std_msgs.msg import Int64MultiArray, UInt32

SPIN_SECONDS = 10.0  # wall seconds to wait for DDS to deliver
IDENTITY = ModelIdentity(kappa=3, discount=0.95, fingerprint=0x123456789ABCD)
# Two rows, three columns, one obstacle: states 0 (0,0), 1 (0,2), 2 (1,0), 3 (1,1), 4 (1,2).
GRID = build_grid_world(
    ['S#.', '..G'],
    MotionNoise(0.1, 0.05, 0.05),
    GridRewards(100.0, -1.0, -10.0),
    kappa=3,
    discount=0.95,
    cell_size=2.0,
)
GRID_STAMP = Time(sec=12, nanosec=5)
ROS_PAGE = REPO_ROOT / 'docs' / 'ros.md'


def documented_topic_table() -> dict:
    """Return {topic: (type, QoS)} of the table under docs/ros.md's "## Topics"."""
    text = ROS_PAGE.read_text(encoding='utf-8')
    section = text.split('## Topics', 1)[1]
    rows = re.findall(r'^\| `([^`]+)` \| `([^`]+)` \| ([^|]+) \|', section, re.M)
    return {topic: (message_type, qos.strip()) for topic, message_type, qos in rows}


def documented_lease_and_heartbeat() -> tuple:
    """Return the lease (s) and heartbeat rate (Hz) of docs/ros.md's definition of "Alive"."""
    text = ROS_PAGE.read_text(encoding='utf-8')
    found = re.search(r'with a ([0-9.]+) s lease, asserted by a ([0-9.]+) Hz', text)
    return float(found.group(1)), float(found.group(2))


def type_name(message_type) -> str:
    return f'{message_type.__module__.split(".")[0]}/{message_type.__name__}'


def assert_qos_reads(qos, description: str, lease_seconds: float) -> None:
    """
    Assert that ``qos`` is what the documented QoS column says.

    'latched' is reliable, transient local, keep last 1; 'alive' is MANUAL_BY_TOPIC
    liveliness with the documented lease.
    """
    words = description.replace('latched', 'reliable, transient local, keep last 1')
    parts = [part.strip() for part in words.split(',')]
    depth = int(next(part for part in parts if part.startswith('keep last ')).split()[-1])
    assert (qos.history, qos.depth) == (HistoryPolicy.KEEP_LAST, depth)
    assert qos.reliability == ReliabilityPolicy.RELIABLE and 'reliable' in parts
    durability = {
        'volatile': DurabilityPolicy.VOLATILE,
        'transient local': DurabilityPolicy.TRANSIENT_LOCAL,
    }
    assert [durability[part] for part in parts if part in durability] == [qos.durability]
    if 'alive' in parts:
        assert qos.liveliness == QoSLivelinessPolicy.MANUAL_BY_TOPIC
        assert qos.liveliness_lease_duration.nanoseconds == round(lease_seconds * 1e9)
    else:
        assert qos.liveliness != QoSLivelinessPolicy.MANUAL_BY_TOPIC


def test_every_topic_has_the_documented_type_and_qos():
    table = documented_topic_table()
    lease_seconds, _ = documented_lease_and_heartbeat()
    assert sorted(table) == sorted(topics.SPECS)
    for topic, (message_type, qos) in topics.SPECS.items():
        documented_type, documented_qos = table[topic]
        assert type_name(message_type) == documented_type, topic
        assert_qos_reads(qos, documented_qos, lease_seconds)


def test_the_lease_and_heartbeat_are_the_documented_ones():
    lease_seconds, heartbeat_hz = documented_lease_and_heartbeat()
    assert topics.OFFERED_LEASE_SECONDS == lease_seconds
    assert 1.0 / topics.HEARTBEAT_SECONDS == pytest.approx(heartbeat_hz)


def test_names_are_relative_except_diagnostics():
    assert [topic for topic in topics.SPECS if topic.startswith('/')] == ['/diagnostics']


@pytest.mark.parametrize('topic', [topics.ACTION, topics.CHECKIN, topics.VALUES])
def test_a_watched_topic_keeps_its_qos_with_the_requested_lease(topic):
    qos, watched = topics.SPECS[topic][1], liveliness.watched(topic, 1.5)
    assert watched.liveliness == QoSLivelinessPolicy.MANUAL_BY_TOPIC
    assert watched.liveliness_lease_duration.nanoseconds == 1_500_000_000
    assert (watched.history, watched.depth, watched.reliability, watched.durability) == (
        qos.history,
        qos.depth,
        qos.reliability,
        qos.durability,
    )


@pytest.mark.parametrize('timeout', [0.1, 0.0, -1.0, math.nan])
def test_a_lease_shorter_than_the_offered_one_is_refused_naming_both(timeout):
    message = f'a liveliness timeout must be at least 0.25 s, got {timeout}'
    with pytest.raises(ValueError, match=f'^{re.escape(message)}$'):
        liveliness.watched(topics.CHECKIN, timeout)


# ----------------------------------------------------------------------------------------
# The helpers on real nodes (a fresh Context per test, see conftest.py)


def spin_until_done(context, nodes, future: Future) -> None:
    executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    executor.spin_until_future_complete(future, timeout_sec=SPIN_SECONDS)
    executor.shutdown()
    assert future.done(), f'nothing after {SPIN_SECONDS} s'


@pytest.mark.parametrize('topic', list(topics.SPECS))
def test_publisher_and_subscription_take_the_topics_type_and_qos(make_node, topic):
    node = make_node(functools.partial(Node, 'topics_test', namespace='/rover1'))
    publisher = topics.publisher(node, topic)
    subscription = topics.subscription(node, topic, lambda message: None)
    message_type, qos = topics.SPECS[topic]
    expected_name = topic if topic.startswith('/') else f'/rover1/{topic}'
    assert publisher.topic_name == subscription.topic_name == expected_name
    assert publisher.msg_type is subscription.msg_type is message_type
    [offered] = node.get_publishers_info_by_topic(expected_name)
    [requested] = node.get_subscriptions_info_by_topic(expected_name)
    for endpoint in (offered, requested):
        profile = endpoint.qos_profile
        assert endpoint.topic_type == type_name(message_type).replace('/', '/msg/')
        assert (profile.reliability, profile.durability) == (qos.reliability, qos.durability)
        if qos.liveliness == QoSLivelinessPolicy.MANUAL_BY_TOPIC:
            assert profile.liveliness == QoSLivelinessPolicy.MANUAL_BY_TOPIC
            assert profile.liveliness_lease_duration == qos.liveliness_lease_duration


def test_a_subscription_with_its_own_compatible_qos_hears_a_latched_message(
    make_node, ros_context
):
    publishing = make_node(functools.partial(Node, 'publishing'))
    publisher = topics.publisher(publishing, topics.DILATORY_TICKS)
    publisher.publish(UInt32(data=7))
    heard = Future()
    listening = make_node(functools.partial(Node, 'listening'))
    deep = topics.reliable_qos(50, DurabilityPolicy.TRANSIENT_LOCAL)
    subscription = topics.subscription(
        listening, topics.DILATORY_TICKS, lambda message: heard.set_result(message.data), deep
    )
    assert subscription.qos_profile.depth == 50
    spin_until_done(ros_context, [publishing, listening], heard)
    assert heard.result() == 7


def test_the_heartbeat_keeps_a_watched_publisher_alive_until_it_stops(make_node, ros_context):
    satellite = make_node(functools.partial(Node, 'satellite'))
    heartbeat = liveliness.Heartbeat(satellite, [topics.publisher(satellite, topics.CHECKIN)])
    assert heartbeat.timer.clock.clock_type == ClockType.STEADY_TIME
    assert heartbeat.timer.timer_period_ns == round(topics.HEARTBEAT_SECONDS * 1e9)
    rover = make_node(functools.partial(Node, 'rover'))
    changed = [Future()]
    watch = liveliness.PeerWatch(
        rover,
        'satellite',
        topics.CHECKIN,
        lambda: changed[-1].done() or changed[-1].set_result(watch.alive),
    )
    topics.subscription(
        rover,
        topics.CHECKIN,
        lambda message: None,
        liveliness.watched(topics.CHECKIN, 0.5),
        event_callbacks=SubscriptionEventCallbacks(liveliness=watch.on_liveliness),
    )
    spin_until_done(ros_context, [satellite, rover], changed[-1])
    assert changed[-1].result() is True and watch.gone_silent == 0
    changed.append(Future())
    heartbeat.timer.cancel()
    spin_until_done(ros_context, [satellite, rover], changed[-1])
    assert changed[-1].result() is False and watch.gone_silent == 1


def test_a_steady_timer_runs_on_wall_time_also_under_sim_time(make_node):
    node = make_node(functools.partial(Node, 'timed'), use_sim_time=True)
    timer = liveliness.steady_timer(node, 0.5, lambda: None)
    assert timer.clock.clock_type == ClockType.STEADY_TIME
    assert timer.timer_period_ns == 500_000_000
    assert node.get_clock().clock_type == ClockType.ROS_TIME


def test_diagnostics_name_the_node_and_carry_its_values_as_text(make_node):
    node = make_node(functools.partial(Node, 'rover_planner', namespace='/rover1'))
    array = conversions.diagnostics_message(
        node, Status(Level.WARN, 'waiting'), {'checkins': 3, 'error_bound': 1e-9}
    )
    [status] = array.status
    assert (status.level, status.name, status.message) == (
        DiagnosticStatus.WARN,
        'psomdp: /rover1/rover_planner',
        'waiting',
    )
    assert status.hardware_id == '/rover1/rover_planner'
    assert [(value.key, value.value) for value in status.values] == [
        ('checkins', '3'),
        ('error_bound', '1e-09'),
    ]
    assert array.header.stamp.sec > 0


# ----------------------------------------------------------------------------------------
# Message conversions


def labels(message) -> list:
    return [(dim.label, dim.size, dim.stride) for dim in message.layout.dim]


def test_plans_and_state_vectors_carry_one_labelled_dimension():
    plan = conversions.plan_message(np.array([4, 0, 1]))
    assert list(plan.data) == [4, 0, 1] and labels(plan) == [('step', 3, 3)]
    vector = conversions.state_vector_message(np.array([0.25, 0.75]))
    assert list(vector.data) == [0.25, 0.75] and labels(vector) == [('state', 2, 2)]


def test_an_episode_summary_reads_back_by_field_name():
    result = EpisodeResult(ticks=17, checkins=6, discounted_return=-3.5, reached=True)
    message = conversions.summary_message(4, 2, result)
    assert labels(message) == [(','.join(conversions.SUMMARY_FIELDS), 6, 6)]
    assert conversions.summary_fields(message) == {
        'episode': 4.0,
        'start_state': 2.0,
        'ticks': 17.0,
        'checkins': 6.0,
        'goal_reached': 1.0,
        'discounted_return': -3.5,
    }


def test_protocol_messages_read_back_as_they_were_written():
    command = Command(rover=11, sequence=2**40, action=4)
    assert conversions.command_of(conversions.command_message(command)) == command
    request = CheckinRequest(rover=11, next_sequence=9, identity=IDENTITY)
    assert conversions.request_of(conversions.request_message(request)) == request
    report = CheckinReport(
        satellite=5, index=3, rover=11, follows=8, lost_commands=1, identity=IDENTITY, state=3
    )
    message = conversions.checkin_message(GRID, report)
    assert labels(message)[0][0] == ','.join(conversions.CHECKIN_FIELDS)
    assert list(message.data)[5:7] == [1.0, 1.0]  # state 3 is cell (1, 1)
    assert conversions.checkin_of(message, GRID) == report


def test_a_checkin_of_a_cell_outside_the_receivers_map_has_no_state():
    report = CheckinReport(5, 3, 11, 8, 0, IDENTITY, state=1)
    message = conversions.checkin_message(GRID, report)
    message.data[5], message.data[6] = 0.0, 1.0  # the obstacle
    assert conversions.checkin_of(message, GRID).state is None
    message.data[5], message.data[6] = 7.0, 0.0  # beyond the last row
    assert conversions.checkin_of(message, GRID).state is None


def test_malformed_protocol_messages_say_what_is_wrong():
    command = conversions.command_message(Command(1, 2, 3))
    short = Int64MultiArray(data=[1, 2])
    with pytest.raises(
        MalformedMessageError,
        match=re.escape("expected 3 values labelled 'rover,sequence,action', got 2 labelled []"),
    ):
        conversions.command_of(short)
    command.layout.dim[0].label = 'rover,action,sequence'
    with pytest.raises(
        MalformedMessageError, match="got 3 labelled \\['rover,action,sequence'\\]"
    ):
        conversions.command_of(command)
    request = conversions.request_message(CheckinRequest(1, 2, IDENTITY))
    request.data[1] = 2.5
    with pytest.raises(MalformedMessageError, match='^next_sequence must be an integer, got 2.5$'):
        conversions.request_of(request)
    request.data[1] = math.inf
    with pytest.raises(MalformedMessageError, match='^non-finite field$'):
        conversions.request_of(request)
    checkin = conversions.checkin_message(GRID, CheckinReport(5, 3, 11, 8, 0, IDENTITY, state=0))
    checkin.data[7] = 3.5
    with pytest.raises(MalformedMessageError, match='^phase must be an integer, got 3.5$'):
        conversions.checkin_of(checkin, GRID)
    checkin.data[7], checkin.data[8] = 0.0, 3.5
    with pytest.raises(MalformedMessageError, match='^kappa must be an integer, got 3.5$'):
        conversions.checkin_of(checkin, GRID)
    request = conversions.request_message(CheckinRequest(1, -1, IDENTITY))
    with pytest.raises(MalformedMessageError, match='^next_sequence must be >= 0, got -1$'):
        conversions.request_of(request)


def test_an_occupancy_grid_shows_percent_per_cell_with_the_map_text_upside_down():
    fractions = np.array([0.0, 0.5, 1.0, 0.123, 2.0])
    message = conversions.occupancy_grid(GRID, fractions, 'map', GRID_STAMP)
    assert (message.info.width, message.info.height, message.info.resolution) == (3, 2, 2.0)
    assert message.header.frame_id == 'map' and message.info.origin.orientation.w == 1.0
    assert message.header.stamp == message.info.map_load_time == GRID_STAMP
    # Grid row 0 is the bottom map row '..G' (states 2, 3, 4), row 1 the top one 'S#.'.
    assert list(message.data) == [100, 12, 100, 0, -1, 50]


def test_a_pose_is_the_centre_of_the_states_cell_in_metres():
    message = conversions.pose_message(GRID, 1, 'map', GRID_STAMP)
    position = message.pose.position
    assert (position.x, position.y) == (5.0, 3.0)  # cell (0, 2), 2 m cells, top of two rows
    assert message.pose.orientation.w == 1.0 and message.header.frame_id == 'map'
    assert message.header.stamp == GRID_STAMP


@pytest.mark.parametrize(
    'orientation, reason',
    [
        ((0.0, 0.0, 0.1, 0.0), 'is not a unit quaternion (norm 0.1)'),  # read as yaw 0 before
        ((0.0, 0.0, 0.0, 0.0), 'is not a unit quaternion (norm 0)'),
        ((1e200, 0.0, 0.0, 1.0), 'is not a unit quaternion (norm 1e+200)'),
        ((math.nan, 0.0, 0.0, 1.0), 'is not a unit quaternion (norm nan)'),
        ((1.0, 0.0, 0.0, 0.0), 'tilts the map out of its plane'),  # a mirror, read as yaw 0
        ((0.0, 0.7071068, 0.0, 0.7071068), 'tilts the map out of its plane'),
    ],
)
def test_a_map_origin_that_is_no_rotation_in_the_plane_is_refused_naming_it(orientation, reason):
    message = OccupancyGrid()
    message.info.origin.orientation.x, message.info.origin.orientation.y = orientation[:2]
    message.info.origin.orientation.z, message.info.origin.orientation.w = orientation[2:]
    with pytest.raises(ValueError, match=re.escape(reason)):
        conversions.occupancy_fields(message)


def test_a_map_origin_quaternion_is_normalised_before_its_yaw_is_read():
    message = OccupancyGrid()
    message.info.origin.orientation.z, message.info.origin.orientation.w = 1.0, 0.0005
    assert conversions.occupancy_fields(message)[4][2] == pytest.approx(math.pi, abs=2e-3)
    message.info.origin.orientation.z, message.info.origin.orientation.w = 0.0, 1.0004
    assert conversions.occupancy_fields(message)[4][2] == 0.0


BIG = str(int(1e300))[:60]  # a value's first 60 digits, then its length


@pytest.mark.parametrize(
    'field, value, reason',
    [
        (0, -1.0, 'satellite must lie in [1, 2147483647], got -1'),  # a replay, taken as fresh
        (0, 0.0, 'satellite must lie in [1, 2147483647], got 0'),
        (1, -5.0, 'checkin must lie in [0, ], got -5'),
        (2, 1e300, f'rover must lie in [0, 2147483647], got {BIG}… (301 characters)'),
        (3, -2.0, 'follows must lie in [-1, ], got -2'),
        (4, -1e15, 'lost_commands must lie in [0, ], got -1000000000000000'),
    ],
)
def test_a_checkin_field_out_of_its_range_is_malformed(field, value, reason):
    checkin = conversions.checkin_message(GRID, CheckinReport(5, 3, 11, 8, 0, IDENTITY, state=0))
    checkin.data[field] = value
    with pytest.raises(MalformedMessageError, match=f'^{re.escape(reason)}$'):
        conversions.checkin_of(checkin, GRID)


@pytest.mark.parametrize('rover', [0.0, -1.0, 1e300])
def test_a_request_or_command_of_no_session_is_malformed(rover):
    request = conversions.request_message(CheckinRequest(1, 2, IDENTITY))
    request.data[0] = rover
    with pytest.raises(MalformedMessageError, match='^rover must lie in \\[1, 2147483647\\]'):
        conversions.request_of(request)
    command = conversions.command_message(Command(1, 2, 3))
    command.data[0] = int(max(min(rover, 2**62), -(2**62)))
    with pytest.raises(MalformedMessageError, match='^rover must lie in \\[1, 2147483647\\]'):
        conversions.command_of(command)
