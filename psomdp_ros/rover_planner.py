"""
rover_planner: commits to π(cell) at each satellite check-in and issues one command per tick.

The planning is psomdp_core's: the policy comes from the cache or a branch-and-bound solve
(psomdp_ros.policy_loading), check-ins, ticks, background solves of a live map or goal and
the switch onto them from psomdp_core.execution.rover_runtime.RoverRuntime. This node converts
messages, grids and time.
"""

from __future__ import annotations

import sys
from typing import Optional

from psomdp_core.execution.checkin_protocol import (
    CheckinReport,
    MalformedMessageError,
    MISMATCH,
)
from psomdp_core.execution.executive import (
    AcceptedCheckin,
    CONTINUE,
    ON_MISSED_PASS,
    Reception,
    TickAction,
    validated_grace,
    validated_on_missed_pass,
)
from psomdp_core.execution.replanning import BackgroundSolver
from psomdp_core.execution.rover_runtime import CheckinEvent, RoverRuntime, WorldSwitch
from psomdp_core.maps.gridworld import GridWorld
from psomdp_core.progress import per_round
from psomdp_core.solvers.sequences import format_sequence
from psomdp_core.tools.plan_path import most_likely_path
from psomdp_ros import conversions, topics
from psomdp_ros.live_map_input import declare_live_map, LiveMapInput
from psomdp_ros.liveliness import Heartbeat, PeerWatch, steady_timer, watched
from psomdp_ros.map_loading import declare_map
from psomdp_ros.message_guard import MessageGuard
from psomdp_ros.node_runner import run
from psomdp_ros.parameters import (
    declare,
    declare_frame_id,
    declare_peer_timeout,
    LARGEST_INTEGER,
    StartupError,
)
from psomdp_ros.policy_loading import declare_policy_file, load_policy_logged
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, UInt32

NODE_NAME = 'rover_planner'
LOG_SECONDS = 5.0  # at most one warning of a kind per this many seconds
DIAGNOSTICS_SECONDS = 1.0
PROGRESS_SECONDS = 5.0  # wall seconds between progress lines of a background solve


# Published by the rover: every topic but the check-in request (which has an event callback).
PUBLISHED = (
    topics.ACTION,
    topics.PLAN,
    topics.BELIEF,
    topics.BELIEF_PROBABILITIES,
    topics.DILATORY_TICKS,
    topics.VALUE_MAP,
    topics.PATH,
    topics.VALUES,
    topics.DIAGNOSTICS,
)


def declare_missed_pass(node: Node, grid: GridWorld) -> dict:
    """Declare on_missed_pass and checkin_grace; return them as RoverRuntime's arguments."""
    on_missed_pass = declare(
        node,
        'on_missed_pass',
        CONTINUE,
        'At a missed pass: plan the gap from the belief (continue) or wait with the no-op '
        'for a check-in (wait)',
        constraints=' or '.join(ON_MISSED_PASS),
    )
    grace = declare(
        node,
        'checkin_grace',
        0,
        'Ticks to wait (no-op) for a due check-in before the pass counts as missed',
        integer_range=(0, LARGEST_INTEGER),
    )
    checks = (
        ('on_missed_pass', lambda: validated_on_missed_pass(on_missed_pass)),
        ('checkin_grace', lambda: validated_grace(grace, grid.model.schedule)),
    )
    for name, check in checks:
        try:
            check()
        except ValueError as error:
            raise StartupError(f'parameter {name}: {error}') from None
    return {'on_missed_pass': on_missed_pass, 'checkin_grace': grace}


class RoverPlanner(Node):
    """Plan lookup at check-ins, one command per tick, belief and value map for RViz."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        grid = declare_map(self)
        self.frame_id = declare_frame_id(self)
        self.tick_period = declare(
            self, 'tick_period', 0.5, 'Seconds per tick: one action is published per tick',
            float_range=(1e-4, 3600.0),
        )
        peer_timeout = declare_peer_timeout(self, 'satellite')
        missed_pass = declare_missed_pass(self, grid)
        map_topic, targets = declare_live_map(self, grid)
        policy_file = declare_policy_file(self, grid)
        # Every parameter is checked before the start-up solve, which may take long.
        cached = load_policy_logged(self, grid, *policy_file)
        solver = BackgroundSolver(progress=per_round(self.get_logger().info))
        self.runtime = RoverRuntime(grid, cached, solver, **missed_pass)
        self.malformed_checkins = 0
        self.satellite_watch = PeerWatch(self, 'satellite', topics.CHECKIN, self._diagnose)
        self._out = topics.publishers(self, PUBLISHED)
        self._request_pub = topics.publisher(
            self, topics.CHECKIN_REQUEST,
            event_callbacks=PublisherEventCallbacks(matched=self._on_request_matched),
        )
        self._publish_values()
        self._out[topics.DILATORY_TICKS].publish(UInt32(data=0))
        self.guard = MessageGuard(self.get_logger().warning)
        self.live_map = LiveMapInput(
            self, targets, map_topic, self.frame_id, self._on_target, self.guard
        )
        watch = SubscriptionEventCallbacks(liveliness=self.satellite_watch.on_liveliness)
        checkin_qos = watched(topics.CHECKIN, peer_timeout)
        topics.subscription(
            self,
            topics.CHECKIN,
            self.guard.wrap(topics.CHECKIN, self._on_checkin),
            checkin_qos,
            event_callbacks=watch,
        )
        self.create_timer(self.tick_period, self._on_tick)
        steady_timer(self, PROGRESS_SECONDS, self._on_progress_timer)
        self._heartbeat = Heartbeat(self, [self._out[topics.ACTION]])
        steady_timer(self, DIAGNOSTICS_SECONDS, self._diagnose)
        self.get_logger().info(
            f'session {self.runtime.executive.session}; ticking every {self.tick_period} s; '
            f'waiting for a check-in of its own on {topics.CHECKIN}'
        )

    def destroy_node(self) -> None:
        self.live_map.close()
        self.runtime.solver.close()
        super().destroy_node()

    @property
    def ready(self) -> bool:
        """Whether the rover acts (psomdp_core.execution.rover_runtime.RoverRuntime.ready)."""
        return self.runtime.ready(self._commands_heard())

    def _commands_heard(self) -> bool:
        return self._out[topics.ACTION].get_subscription_count() > 0

    def _on_request_matched(self, info) -> None:
        if info.current_count_change > 0 and not self.runtime.executive.started:
            self._request_checkin()

    def _on_target(self, world: GridWorld, reason: str) -> None:
        self.runtime.retarget(world, reason)
        self.get_logger().info(
            f'{reason}: solving {world.model.num_states} states in the background; '
            'ticks go on with the current plan'
        )

    def _on_progress_timer(self) -> None:
        news, log = self.runtime.solve_news(), self.get_logger()
        if news.running is not None:
            log.info(f'{news.running.reason}: still solving, {news.running.seconds:.0f} s so far')
        elif news.finished:
            log.info('background solve done: the new plan starts at the next check-in')
        self._report_switch(news.switch)

    def _on_checkin(self, message: Float64MultiArray) -> None:
        try:
            report = conversions.checkin_of(message, self.runtime.grid)
        except MalformedMessageError as error:
            self.malformed_checkins += 1
            self.get_logger().warning(
                f'ignoring a malformed check-in: {error}', throttle_duration_sec=LOG_SECONDS
            )
            return
        event = self.runtime.on_checkin(report)
        self._report_switch(event.switch)
        if event.reception is not None:
            self._report_reception(event)
        if event.request:
            self._request_checkin()

    def _on_tick(self) -> None:
        event = self.runtime.on_tick(self._commands_heard())
        self._report_switch(event.switch)
        if event.request:
            self._request_checkin()
        if event.issued is not None:
            self._publish_command(event.issued)

    def _publish_command(self, issued: TickAction) -> None:
        if issued.missed_phase is not None:
            self._report_missed_pass(issued)
        self._out[topics.ACTION].publish(conversions.command_message(issued.command))
        self._publish_belief()
        if issued.dilatory:
            dilatory_ticks = self.runtime.executive.dilatory_ticks
            self._out[topics.DILATORY_TICKS].publish(UInt32(data=dilatory_ticks))
            self.get_logger().warning(
                f'command {issued.command.sequence}: plan ran out before the check-in, '
                f'waiting (no-op); dilatory ticks so far: {dilatory_ticks}',
                throttle_duration_sec=LOG_SECONDS,
            )

    def _report_missed_pass(self, issued: TickAction) -> None:
        """Log a missed pass, and publish the plan from the belief that replaces the check-in's."""
        executive = self.runtime.executive
        if issued.plan is None:
            what = 'waiting (no-op) for a check-in'
        else:
            self._out[topics.PLAN].publish(conversions.plan_message(issued.plan))
            actions = format_sequence(issued.plan, self.runtime.grid.model.action_names)
            what = f'plan from the belief {actions}'
        self.get_logger().warning(
            f'pass of phase {issued.missed_phase} missed before command '
            f'{issued.command.sequence} ({executive.missed_passes} so far): {what}',
            throttle_duration_sec=LOG_SECONDS,
        )

    def _report_switch(self, switch: Optional[WorldSwitch]) -> None:
        if switch is not None and switch.failure is not None:
            self.get_logger().error(
                f'background solve failed, keeping the current plan: {switch.failure}'
            )
        elif switch is not None:
            solved, grid = switch.solved, self.runtime.grid
            self._publish_values()
            self.get_logger().info(
                f'switched to the plan for the {solved.reason}: {grid.model.num_states} states, '
                f'solved in {solved.cached.seconds:.2f} s ({solved.cached.source}), U*(start) = '
                f'{solved.cached.policy.values[grid.start_state]:.6f}; '
                f'session {self.runtime.executive.session}'
            )

    def _report_reception(self, event: CheckinEvent) -> None:
        reception, report = event.reception, self.runtime.executive.last_received
        if reception.accepted is not None:
            self._publish_accepted(reception.accepted)
        elif event.problem_reported:
            self.get_logger().error(
                f'refusing the check-ins of satellite session {report.satellite}: '
                f'it runs another model ({reception.problem})'
            )
        elif reception.dropped != MISMATCH:
            self._report_drop(reception, report)
        if event.problem_reported or event.problems_cleared:
            self._diagnose()

    def _report_drop(self, reception: Reception, report: CheckinReport) -> None:
        text = (
            f'dropped a check-in ({reception.dropped}): satellite session {report.satellite}, '
            f'check-in {report.index}, for rover session {report.rover}; dropped so far: '
            f'{dict(self.runtime.executive.dropped)}'
        )
        if reception.request:  # not yet (or no longer) served: expected, the rover asks now
            self.get_logger().info(
                f'{text}; asking for a check-in of its own', throttle_duration_sec=LOG_SECONDS
            )
        else:
            self.get_logger().warning(text, throttle_duration_sec=LOG_SECONDS)

    def _publish_accepted(self, checkin: AcceptedCheckin) -> None:
        grid, executive = self.runtime.grid, self.runtime.executive
        self._out[topics.PLAN].publish(conversions.plan_message(checkin.plan))
        self._publish_belief()
        phase, plans = executive.phase, executive.phase_plans
        following = plans[phase:] + plans[:phase]  # this check-in's phase first
        path = most_likely_path(grid.model, following, checkin.report.state)
        stamp = self.get_clock().now().to_msg()
        self._out[topics.PATH].publish(
            conversions.path_message(grid, path, self.frame_id, stamp)
        )
        row, col = grid.cells[checkin.report.state]
        late = f', {checkin.lateness} commands late' if checkin.lateness else ''
        late += ' (after its deadline)' if checkin.late else ''
        self.get_logger().info(
            f'check-in #{executive.checkins} at cell ({row}, {col}) after command '
            f'{checkin.report.follows}{late}: '
            f'plan {format_sequence(checkin.plan, grid.model.action_names)}'
        )

    def _request_checkin(self) -> None:
        request = self.runtime.executive.request()
        self._request_pub.publish(conversions.request_message(request))

    def _publish_values(self) -> None:
        values, stamp = self.runtime.cached.policy.values, self.get_clock().now().to_msg()
        self._out[topics.VALUE_MAP].publish(
            conversions.value_map(self.runtime.grid, values, self.frame_id, stamp)
        )
        self._out[topics.VALUES].publish(conversions.state_vector_message(values))

    def _publish_belief(self) -> None:
        belief, grid = self.runtime.executive.belief, self.runtime.grid
        stamp = self.get_clock().now().to_msg()
        grid_message = conversions.occupancy_grid(grid, belief, self.frame_id, stamp)
        self._out[topics.BELIEF].publish(grid_message)
        self._out[topics.BELIEF_PROBABILITIES].publish(conversions.state_vector_message(belief))

    def _diagnose(self) -> None:
        values = {
            **self.runtime.diagnostic_values(),
            'check-ins malformed': self.malformed_checkins,
            **self.live_map.refused_counts(),
            **self.guard.diagnostic_values(),
            'satellites gone silent': self.satellite_watch.gone_silent,
        }
        status = self.runtime.status(self.satellite_watch.alive)
        self._out[topics.DIAGNOSTICS].publish(
            conversions.diagnostics_message(self, status, values)
        )


def main(args=None) -> int:
    return run(RoverPlanner, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
