"""
rover_planner: commits to π(cell) at each satellite check-in and issues one command per tick.

The planning is psomdp_core's: the policy comes from the cache or a branch-and-bound solve
(psomdp_ros.policy_loading), check-ins, ticks, background solves of a live map or goal and
the switch onto them from psomdp_core.execution.rover_runtime.RoverRuntime. This node converts
messages, grids and time.
"""

from __future__ import annotations

import sys
from typing import Dict, List, Optional

from psomdp_core.execution.checkin_protocol import (
    CheckinReport,
    MalformedMessageError,
    MISMATCH,
)
from psomdp_core.execution.executive import AcceptedCheckin, Reception, TickAction
from psomdp_core.execution.replanning import BackgroundSolver
from psomdp_core.execution.rover_runtime import CheckinEvent, RoverRuntime, WorldSwitch
from psomdp_core.execution.status import Level, Status
from psomdp_core.maps.gridworld import GridWorld
from psomdp_core.maps.live_world import LiveWorld
from psomdp_core.progress import per_round
from psomdp_core.solvers.sequences import format_sequence
from psomdp_core.tools.plan_path import most_likely_path
from psomdp_ros import conversions, topics
from psomdp_ros.live_map_input import declare_live_map, LiveMapInput
from psomdp_ros.liveliness import Heartbeat, PeerWatch, steady_timer, watched
from psomdp_ros.managed_node import ManagedNode
from psomdp_ros.map_loading import (
    changed_map,
    declare_map_parameters,
    map_from_parameters,
    MAP_PARAMETERS,
)
from psomdp_ros.node_runner import run
from psomdp_ros.parameters import (
    declare,
    declare_frame_id,
    declare_peer_timeout,
    declare_reporting,
)
from psomdp_ros.policy_loading import declare_policy_file, load_policy_logged, policy_path
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray, UInt32

NODE_NAME = 'rover_planner'
PROGRESS_SECONDS = 5.0  # wall seconds between progress lines of a background solve


# Published by the rover while active: every topic but the check-in request (which has an
# event callback) and /diagnostics (which says the lifecycle state in every state).
PUBLISHED = (
    topics.ACTION,
    topics.PLAN,
    topics.BELIEF,
    topics.BELIEF_PROBABILITIES,
    topics.DILATORY_TICKS,
    topics.VALUE_MAP,
    topics.PATH,
    topics.VALUES,
)


class RoverPlanner(ManagedNode):
    """Plan lookup at check-ins, one command per tick, belief and value map for RViz."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        declare_map_parameters(self)
        self.frame_id = declare_frame_id(self)
        self.tick_period = declare(
            self, 'tick_period', 0.5, 'Seconds per tick: one action is published per tick',
            float_range=(1e-4, 3600.0), dynamic=True,
        )
        self.peer_timeout = declare_peer_timeout(self, 'satellite')
        self.log_throttle, self.diagnostics_period = declare_reporting(self)
        self.map_topic, self.free_thresh = declare_live_map(self)
        self.policy_file, self.resolve_on_mismatch = declare_policy_file(self)
        self.runtime: Optional[RoverRuntime] = None
        self.malformed_checkins = 0
        self._tick_timer = self._checkin_subscription = self._diagnostics_timer = None
        self._changed_grid: Optional[GridWorld] = None
        self.accept_changes()
        self.start()

    def configure(self) -> None:
        """Load the map and the policy (every parameter is checked first), make the entities."""
        grid = map_from_parameters(self)
        path = policy_path(self.policy_file, grid)
        cached = load_policy_logged(self, grid, path, self.resolve_on_mismatch)
        solver = BackgroundSolver(progress=per_round(self.get_logger().info))
        self.runtime = RoverRuntime(grid, cached, solver)
        self.satellite_watch = PeerWatch(self, 'satellite', topics.CHECKIN, self._diagnose)
        self._out = {
            topic: self.made(publisher)
            for topic, publisher in topics.lifecycle_publishers(self, PUBLISHED).items()
        }
        self._request_pub = self.made(
            topics.lifecycle_publisher(
                self, topics.CHECKIN_REQUEST,
                event_callbacks=PublisherEventCallbacks(matched=self._on_request_matched),
            )
        )
        self._diagnostics_pub = self.made(topics.publisher(self, topics.DIAGNOSTICS))
        targets = LiveWorld(grid, self.free_thresh)
        self.live_map = LiveMapInput(self, targets, self.map_topic, self.frame_id, self._on_target)
        for subscription in self.live_map.subscriptions:
            self.made(subscription)
        self._subscribe_checkins()
        self.made(steady_timer(self, PROGRESS_SECONDS, self._on_progress_timer))
        self.made(Heartbeat(self, [self._out[topics.ACTION]]).timer)
        self._restart_diagnostics()
        self.get_logger().info(f'session {self.runtime.executive.session}; configured')

    def activate(self) -> None:
        """Publish the value map, forget any earlier check-in and start ticking."""
        self._publish_values()
        dilatory_ticks = UInt32(data=self.runtime.executive.dilatory_ticks)
        self._out[topics.DILATORY_TICKS].publish(dilatory_ticks)
        self.runtime.executive.await_checkin()  # a plan from before a pause may be stale
        self._request_checkin()  # heard now if the satellite has matched, else once it does
        self._restart_ticks()
        self.get_logger().info(
            f'ticking every {self.tick_period} s; '
            f'waiting for a check-in of its own on {topics.CHECKIN}'
        )
        self._diagnose()

    def deactivate(self) -> None:
        """Stop ticking: no command and no request until activated again."""
        self._tick_timer = self.replaced(self._tick_timer, None)
        self._diagnose()

    def release(self) -> None:
        if self.runtime is not None:
            self.runtime.solver.close()
        self.runtime = self._tick_timer = self._checkin_subscription = None
        self._diagnostics_timer = None

    def check_changes(self, parameters: List[Parameter]) -> None:
        """Refuse a new map, κ or γ that does not load; keep it to be solved."""
        if self.runtime is not None:
            self._changed_grid = changed_map(self, parameters)

    def apply_changes(self, values: Dict[str, object]) -> None:
        """Ticks, lease and reporting at once; a new map, κ or γ solved in the background."""
        for name in ('tick_period', 'peer_timeout', 'log_throttle', 'diagnostics_period'):
            setattr(self, name, values.get(name, getattr(self, name)))
        if self.runtime is None:
            return
        if 'tick_period' in values and self._tick_timer is not None:
            self._restart_ticks()
        if 'peer_timeout' in values:
            self._subscribe_checkins()
        if 'diagnostics_period' in values:
            self._restart_diagnostics()
        if self._changed_grid is not None:
            grid, self._changed_grid = self._changed_grid, None
            self.live_map.targets = LiveWorld(grid, self.free_thresh)
            changed = ', '.join(sorted(set(values) & set(MAP_PARAMETERS)))
            self._on_target(grid, f'parameters {changed}')

    def _restart_ticks(self) -> None:
        timer = self.create_timer(self.tick_period, self._on_tick)
        self._tick_timer = self.replaced(self._tick_timer, timer)

    def _restart_diagnostics(self) -> None:
        timer = steady_timer(self, self.diagnostics_period, self._diagnose)
        self._diagnostics_timer = self.replaced(self._diagnostics_timer, timer)

    def _subscribe_checkins(self) -> None:
        watch = SubscriptionEventCallbacks(liveliness=self.satellite_watch.on_liveliness)
        subscription = topics.subscription(
            self, topics.CHECKIN, self._on_checkin, watched(topics.CHECKIN, self.peer_timeout),
            event_callbacks=watch,
        )
        self._checkin_subscription = self.replaced(self._checkin_subscription, subscription)

    @property
    def ready(self) -> bool:
        """Whether the rover acts (psomdp_core.execution.rover_runtime.RoverRuntime.ready)."""
        return self.active and self.runtime.ready(self._commands_heard())

    def _commands_heard(self) -> bool:
        return self._out[topics.ACTION].get_subscription_count() > 0

    def _on_request_matched(self, info) -> None:
        if self.active and info.current_count_change > 0 and not self.runtime.executive.started:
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
        if not self.active:
            return
        try:
            report = conversions.checkin_of(message, self.runtime.grid)
        except MalformedMessageError as error:
            self.malformed_checkins += 1
            self.get_logger().warning(
                f'ignoring a malformed check-in: {error}', throttle_duration_sec=self.log_throttle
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
        self._out[topics.ACTION].publish(conversions.command_message(issued.command))
        self._publish_belief()
        if issued.dilatory:
            dilatory_ticks = self.runtime.executive.dilatory_ticks
            self._out[topics.DILATORY_TICKS].publish(UInt32(data=dilatory_ticks))
            self.get_logger().warning(
                f'command {issued.command.sequence}: plan ran out before the check-in, '
                f'waiting (no-op); dilatory ticks so far: {dilatory_ticks}',
                throttle_duration_sec=self.log_throttle,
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
                f'{text}; asking for a check-in of its own',
                throttle_duration_sec=self.log_throttle,
            )
        else:
            self.get_logger().warning(text, throttle_duration_sec=self.log_throttle)

    def _publish_accepted(self, checkin: AcceptedCheckin) -> None:
        grid, executive = self.runtime.grid, self.runtime.executive
        self._out[topics.PLAN].publish(conversions.plan_message(checkin.plan))
        self._publish_belief()
        path = most_likely_path(grid.model, executive.plans, checkin.report.state)
        stamp = self.get_clock().now().to_msg()
        self._out[topics.PATH].publish(
            conversions.path_message(grid, path, self.frame_id, stamp)
        )
        row, col = grid.cells[checkin.report.state]
        late = f', {checkin.lateness} commands late' if checkin.lateness else ''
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
            'satellites gone silent': self.satellite_watch.gone_silent,
            'lifecycle state': self.lifecycle_state,
        }
        status = self.runtime.status(self.satellite_watch.alive)
        if not self.active and status.level != Level.ERROR:
            status = Status(Level.WARN, f'{self.lifecycle_state}: not ticking')
        message = conversions.diagnostics_message(self, status, values)
        self._diagnostics_pub.publish(message)


def main(args=None) -> int:
    return run(RoverPlanner, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
