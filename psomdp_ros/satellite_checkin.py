"""
satellite_checkin: the simulated world, and the satellite that checks the rover in every κ ticks.

Each command applied from rover/action is one tick of the world
(psomdp_core.execution.simulation.SimulatedWorld); the check-in protocol — which rover is served,
which commands are applied, lost or dropped, when to check in — is
psomdp_core.execution.checkin_protocol.SatelliteLink's. The first check-in is published at
start-up; a rover asks for one of its own on rover/checkin_request and gets it at once.
Live maps (map_topic) and goals (goal_pose) give the same target worlds as the rover's
(psomdp_core.maps.live_world); the satellite moves its world onto one when a rover asks for a
check-in in it, with the rover where it is.
"""

from __future__ import annotations

import sys

from diagnostic_msgs.msg import DiagnosticStatus
import numpy as np
from psomdp_core.execution.checkin_protocol import (
    CheckinReport,
    CheckinRequest,
    CommandOutcome,
    ModelIdentity,
    NO_ROVER,
    SatelliteLink,
)
from psomdp_core.execution.simulation import SimulatedWorld
from psomdp_core.maps.gridworld import GridWorld
from psomdp_core.maps.live_world import switched_world
from psomdp_ros import topics
from psomdp_ros.node_support import (
    declare,
    declare_frame_id,
    declare_map,
    declare_peer_timeout,
    LiveMapInput,
    new_session,
    run,
    StartupError,
)
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from std_msgs.msg import Bool, Float64, Float64MultiArray, Int64MultiArray

NODE_NAME = 'satellite_checkin'
MAX_INDEX = 10**6  # largest start_row / start_col accepted
MAX_COUNT = 10**9  # largest max_ticks / episodes accepted
LOG_SECONDS = 5.0  # at most one warning of a kind per this many seconds
DIAGNOSTICS_SECONDS = 1.0


class SatelliteCheckin(Node):
    """Applies the served rover's commands to the true state and checks it in every κ ticks."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.grid = declare_map(self)
        self.frame_id = declare_frame_id(self)
        peer_timeout = declare_peer_timeout(self, 'rover')
        self.link = SatelliteLink(self._declare_world(), new_session())
        self.rover_watch = topics.PeerWatch(
            self, 'rover', topics.ACTION, self._publish_diagnostics
        )
        self.checkins_published = 0
        self._refusals_logged = set()
        self.refused_requests = 0
        self.malformed_messages = 0
        self._checkin_pub = topics.publisher(self, topics.CHECKIN)
        self._pose_pub = topics.publisher(self, topics.CHECKIN_POSE)
        self._return_pub = topics.publisher(self, topics.DISCOUNTED_RETURN)
        self._goal_pub = topics.publisher(self, topics.GOAL_REACHED)
        self._summary_pub = topics.publisher(self, topics.EPISODE_SUMMARY)
        self._diagnostics_pub = topics.publisher(self, topics.DIAGNOSTICS)
        rover_events = SubscriptionEventCallbacks(
            matched=self._on_rover_matched, liveliness=self.rover_watch.on_liveliness
        )
        topics.subscription(
            self,
            topics.ACTION,
            self._on_command,
            topics.watched(topics.ACTION, peer_timeout),
            event_callbacks=rover_events,
        )
        topics.subscription(self, topics.CHECKIN_REQUEST, self._on_request)
        self.live = LiveMapInput(self, self.grid, self.frame_id, self._on_target)
        self._goal_pub.publish(Bool(data=False))
        self._publish_checkin(self.link.checkin)
        self._heartbeat = topics.Heartbeat(self, [self._checkin_pub])
        topics.steady_timer(self, DIAGNOSTICS_SECONDS, self._publish_diagnostics)
        self.get_logger().info(
            f'session {self.link.session}; rover starts at cell {self._cell(self.world.state)}'
        )

    @property
    def world(self) -> SimulatedWorld:
        return self.link.world

    def _declare_world(self) -> SimulatedWorld:
        index = {'integer_range': (-1, MAX_INDEX)}
        start_row = declare(
            self, 'start_row', -1, "Row of the true start cell; -1: the map's start S", **index
        )
        start_col = declare(
            self, 'start_col', -1, "Column of the true start cell; -1: the map's start S", **index
        )
        seed = declare(
            self, 'seed', 0, 'Seed of the simulated dynamics', integer_range=(0, 2**31 - 1)
        )
        max_ticks = declare(
            self, 'max_ticks', 1000, 'Tick limit of an episode', integer_range=(1, MAX_COUNT)
        )
        episodes = declare(
            self,
            'episodes',
            1,
            'Episodes to run; each after the first starts at a check-in back at the start '
            'cell. 0: no limit',
            integer_range=(0, MAX_COUNT),
        )
        self.get_logger().info(f'seed {seed}')
        return SimulatedWorld(
            self.grid.model,
            self._start_state(start_row, start_col),
            self.grid.goal_states,
            np.random.default_rng(seed),
            max_ticks=max_ticks,
            episodes=episodes,
        )

    def _start_state(self, row: int, col: int) -> int:
        if (row, col) == (-1, -1):
            return self.grid.start_state
        if -1 in (row, col):
            raise StartupError(
                "parameters start_row and start_col: set both, or neither for the map's start"
            )
        try:
            return self.grid.state_at(row, col)
        except ValueError as error:
            raise StartupError(f'parameters start_row, start_col: {error}') from None

    def _cell(self, state: int) -> tuple:
        return tuple(int(index) for index in self.grid.cells[state])

    def _on_request(self, message: Float64MultiArray) -> None:
        try:
            request = topics.request_of(message)
        except ValueError as error:
            self.malformed_messages += 1
            self.get_logger().warning(
                f'ignoring a malformed check-in request: {error}',
                throttle_duration_sec=LOG_SECONDS,
            )
            return
        previous = self.link.rover
        self._switch_to(request)
        try:
            report = self.link.request(request)
        except ValueError as error:
            self._refuse(request.rover, str(error))
            return
        if report.rover != previous:
            self.get_logger().info(
                f'serving rover session {report.rover} from its command {report.follows + 1}'
                + (f' (was session {previous})' if previous != NO_ROVER else '')
            )
        self._publish_checkin(report)
        if self._refusals_logged:  # a rover on this model is served: the error is over
            self._refusals_logged.clear()
            self._publish_diagnostics()

    def _on_target(self, world: GridWorld, reason: str) -> None:
        self.get_logger().info(f'{reason}: the world moves onto it when the rover asks for it')

    def _switch_to(self, request: CheckinRequest) -> None:
        """Move the world onto the recent target world that the requesting rover runs, if any."""
        if request.identity == self.link.identity:
            return
        target = self.live.live.matching(lambda model: ModelIdentity.of(model) == request.identity)
        if target is None:
            return
        world, kept = switched_world(self.world, self.grid, target)
        if not kept:
            self.get_logger().warning(
                f"the rover's cell {self._cell(self.world.state)} is no free cell of the new "
                'world: it starts again at the start cell'
            )
        self.grid = target
        self.link = SatelliteLink(world, self.link.session)
        self._goal_pub.publish(Bool(data=False))  # the switch starts an episode
        self.get_logger().info(
            f'world moved onto {target.model.num_states} states for rover session '
            f'{request.rover}; the rover is at cell {self._cell(world.state)}'
        )

    def _refuse(self, rover: int, problem: str) -> None:
        self.refused_requests += 1
        if (rover, problem) not in self._refusals_logged:
            self._refusals_logged.add((rover, problem))
            self.get_logger().error(
                f'refusing rover session {rover}: it runs another model ({problem})'
            )
            self._publish_diagnostics()

    def _on_command(self, message: Int64MultiArray) -> None:
        try:
            command = topics.command_of(message)
        except ValueError as error:
            self.malformed_messages += 1
            self.get_logger().warning(
                f'ignoring a malformed command: {error}', throttle_duration_sec=LOG_SECONDS
            )
            return
        outcome = self.link.command(command)
        if outcome.dropped is not None:
            self.get_logger().warning(
                f'dropped command {command.sequence} of rover session {command.rover} '
                f'({outcome.dropped}); dropped so far: {dict(self.link.dropped)}',
                throttle_duration_sec=LOG_SECONDS,
            )
            return
        if outcome.lost:
            self.get_logger().warning(
                f'{outcome.lost} command(s) of rover session {command.rover} never arrived '
                f'before command {command.sequence}; lost so far: {self.link.lost_commands}',
                throttle_duration_sec=LOG_SECONDS,
            )
        self._publish_step(outcome)

    def _publish_step(self, outcome: CommandOutcome) -> None:
        step = outcome.step
        self._return_pub.publish(Float64(data=self.world.discounted_return))
        if step.finished is not None:
            result = step.finished
            self._summary_pub.publish(
                topics.summary_message(step.episode, self.world.start_state, result)
            )
            self._goal_pub.publish(Bool(data=result.reached))
            ending = 'reached the goal' if result.reached else 'hit the tick limit'
            self.get_logger().info(
                f'episode {step.episode} {ending} '
                f'after {result.ticks} ticks, {result.checkins} check-ins: discounted return '
                f'{result.discounted_return:.6f}'
            )
        if step.new_episode:
            self._goal_pub.publish(Bool(data=False))
        if outcome.checkin is not None:
            self._publish_checkin(outcome.checkin)

    def _on_rover_matched(self, info) -> None:
        if info.current_count > 1:
            self.get_logger().warning(
                f'{info.current_count} publishers on {topics.ACTION}: expected one rover'
            )

    def _publish_checkin(self, report: CheckinReport) -> None:
        stamp = self.get_clock().now().to_msg()
        self._checkin_pub.publish(topics.checkin_message(self.grid, report))
        self._pose_pub.publish(topics.pose_message(self.grid, report.state, self.frame_id, stamp))
        self.checkins_published += 1

    def _publish_diagnostics(self) -> None:
        link = self.link
        if self._refusals_logged:
            level = DiagnosticStatus.ERROR
            summary = '; '.join(
                sorted(
                    f'rover session {rover}: {problem}' for rover, problem in self._refusals_logged
                )
            )
        elif link.rover == NO_ROVER:
            level, summary = DiagnosticStatus.WARN, 'no rover has asked for a check-in'
        elif not self.rover_watch.alive:
            level, summary = DiagnosticStatus.WARN, 'the rover is silent'
        else:
            level, summary = DiagnosticStatus.OK, f'serving rover session {link.rover}'
        values = {
            'session': link.session,
            'rover session': link.rover,
            'last applied command': link.last_applied,
            'commands applied': self.world.total_ticks,
            'commands lost': link.lost_commands,
            **{
                f'commands dropped: {reason}': count
                for reason, count in sorted(link.dropped.items())
            },
            'check-ins published': self.checkins_published,
            'requests refused': self.refused_requests,
            'messages malformed': self.malformed_messages,
            'rovers gone silent': self.rover_watch.gone_silent,
            'map': self.grid.name,
            'kappa': link.identity.kappa,
            'discount': link.identity.discount,
            'model fingerprint': f'{link.identity.fingerprint:013x}',
        }
        self._diagnostics_pub.publish(topics.diagnostics_message(self, level, summary, values))


def main(args=None) -> int:
    return run(SatelliteCheckin, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
