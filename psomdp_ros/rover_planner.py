"""
rover_planner: commits to π(cell) at each satellite check-in and issues one command per tick.

The planning is psomdp_core's: the policy comes from the cache or a branch-and-bound solve
(psomdp_ros.policy_loading), check-ins, ticks, background solves of a live map or goal and
the switch onto them from psomdp_core.execution.rover_runtime.RoverRuntime. This node converts
messages, grids and time.
"""

from __future__ import annotations

import sys
from typing import Dict, Optional, Tuple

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
from psomdp_core.execution.status import Status
from psomdp_core.maps.gridworld import GridWorld
from psomdp_core.maps.live_world import LiveWorld
from psomdp_core.progress import per_round
from psomdp_ros import conversions, rover_log, topics
from psomdp_ros.liveliness import Heartbeat, PeerWatch, steady_timer
from psomdp_ros.managed_node import ManagedNode
from psomdp_ros.map_loading import map_from_parameters
from psomdp_ros.node_runner import run
from psomdp_ros.parameters import declare, LARGEST_INTEGER, StartupError
from psomdp_ros.policy_loading import declare_policy_file, load_policy_logged, policy_path
from rclpy.event_handler import PublisherEventCallbacks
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


def declare_missed_pass(node: ManagedNode) -> dict:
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
    return {'on_missed_pass': on_missed_pass, 'checkin_grace': grace}


def checked_missed_pass(missed_pass: dict, grid: GridWorld) -> dict:
    """Return ``missed_pass`` checked against ``grid``'s schedule, or StartupError."""
    on_missed_pass, grace = missed_pass['on_missed_pass'], missed_pass['checkin_grace']
    checks = (
        ('on_missed_pass', lambda: validated_on_missed_pass(on_missed_pass)),
        ('checkin_grace', lambda: validated_grace(grace, grid.model.schedule)),
    )
    for name, check in checks:
        try:
            check()
        except ValueError as error:  # the core's validators refuse a value with ValueError
            raise StartupError(f'parameter {name}: {error}') from None
    return missed_pass


class RoverPlanner(ManagedNode):
    """Plan lookup at check-ins, one command per tick, belief and value map for RViz."""

    IDLE = 'not ticking'

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, 'satellite', **kwargs)
        self.tick_period = declare(
            self, 'tick_period', 0.5, 'Seconds per tick: one action is published per tick',
            float_range=(1e-4, 3600.0), dynamic=True,
        )
        self.missed_pass = declare_missed_pass(self)
        self.policy_file, self.resolve_on_mismatch = declare_policy_file(self)
        self.runtime: Optional[RoverRuntime] = None
        self._tick_timer = None
        self.start()

    def configure(self) -> None:
        """Load the map and the policy (every parameter is checked first), make the entities."""
        grid = map_from_parameters(self)
        missed_pass = checked_missed_pass(self.missed_pass, grid)
        path = policy_path(self.policy_file, grid)
        cached = load_policy_logged(self, grid, path, self.resolve_on_mismatch)
        solver = BackgroundSolver(progress=per_round(self.get_logger().info))
        self.runtime = RoverRuntime(grid, cached, solver, **missed_pass)
        self.satellite_watch = PeerWatch(self, 'satellite', topics.CHECKIN, self.diagnose)
        published = topics.lifecycle_publishers(self, PUBLISHED)
        self._out = {topic: self.made(publisher) for topic, publisher in published.items()}
        matched = PublisherEventCallbacks(matched=self._on_request_matched)
        self._request_pub = self.made(
            topics.lifecycle_publisher(self, topics.CHECKIN_REQUEST, event_callbacks=matched)
        )
        self.live_map = self.make_live_map(grid, self._on_target)
        watch = self.satellite_watch.on_liveliness
        self.subscribe_peer(topics.CHECKIN, self._on_checkin, liveliness=watch)
        self.made(steady_timer(self, PROGRESS_SECONDS, self._on_progress_timer))
        self.made(Heartbeat(self, [self._out[topics.ACTION]]).timer)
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

    def deactivate(self) -> None:
        """Stop ticking: no command and no request until activated again."""
        self._tick_timer = self.replaced(self._tick_timer, None)

    def release(self) -> None:
        if self.runtime is not None:
            self.runtime.solver.close()
        self.runtime = self._tick_timer = None

    def switch_map(self, grid: GridWorld, reason: str) -> None:
        """Solve the new map, κ or γ in the background, like a live map."""
        self.live_map.replace_targets(LiveWorld(grid, self.free_thresh))
        self._on_target(grid, reason)

    def apply_changes(self, values: Dict[str, object]) -> None:
        """Rebuild the tick timer at once for a new tick_period."""
        self.tick_period = values.get('tick_period', self.tick_period)
        if 'tick_period' in values and self._tick_timer is not None:
            self._restart_ticks()

    def _restart_ticks(self) -> None:
        timer = self.create_timer(self.tick_period, self._on_tick)
        self._tick_timer = self.replaced(self._tick_timer, timer)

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
            self.ignore_malformed('check-in', error)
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
                throttle_duration_sec=self.log_throttle,
            )

    def _report_missed_pass(self, issued: TickAction) -> None:
        """Log a missed pass, and publish the plan from the belief that replaces the check-in's."""
        if issued.plan is not None:
            self._out[topics.PLAN].publish(conversions.plan_message(issued.plan))
        line = rover_log.missed_pass(issued, self.runtime)
        self.get_logger().warning(line, throttle_duration_sec=self.log_throttle)

    def _report_switch(self, switch: Optional[WorldSwitch]) -> None:
        if switch is not None and switch.failure is not None:
            self.get_logger().error(
                f'background solve failed, keeping the current plan: {switch.failure}'
            )
        elif switch is not None:
            self._publish_values()
            self.get_logger().info(rover_log.switched(switch.solved, self.runtime))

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
            self.diagnose()

    def _report_drop(self, reception: Reception, report: CheckinReport) -> None:
        text = rover_log.dropped(reception, report, self.runtime)
        if reception.request:  # not yet (or no longer) served: expected, the rover asks now
            self.get_logger().info(
                f'{text}; asking for a check-in of its own',
                throttle_duration_sec=self.log_throttle,
            )
        else:
            self.get_logger().warning(text, throttle_duration_sec=self.log_throttle)

    def _publish_accepted(self, checkin: AcceptedCheckin) -> None:
        self._out[topics.PLAN].publish(conversions.plan_message(checkin.plan))
        self._publish_belief()
        path = self.runtime.expected_path(checkin.report.state)
        stamp = self.get_clock().now().to_msg()
        message = conversions.path_message(self.runtime.grid, path, self.frame_id, stamp)
        self._out[topics.PATH].publish(message)
        self.get_logger().info(rover_log.accepted(checkin, self.runtime))

    def _request_checkin(self) -> None:
        request = self.runtime.executive.request()
        self._request_pub.publish(conversions.request_message(request))

    def _publish_values(self) -> None:
        self._publish_grid(topics.VALUE_MAP, topics.VALUES, self.runtime.cached.policy.values)

    def _publish_belief(self) -> None:
        belief = self.runtime.executive.belief
        self._publish_grid(topics.BELIEF, topics.BELIEF_PROBABILITIES, belief, scaled=False)

    def _publish_grid(self, grid_topic: str, vector_topic: str, values, scaled=True) -> None:
        """Publish per-state ``values`` as a grid (``scaled`` to 0–100) and as a vector."""
        grid, stamp = self.runtime.grid, self.get_clock().now().to_msg()
        to_grid = conversions.value_map if scaled else conversions.occupancy_grid
        self._out[grid_topic].publish(to_grid(grid, values, self.frame_id, stamp))
        self._out[vector_topic].publish(conversions.state_vector_message(values))

    def diagnostics(self) -> Tuple[Status, Dict[str, object]]:
        values = {
            **self.runtime.diagnostic_values(),
            'check-ins malformed': self.malformed_messages,
            'satellites gone silent': self.satellite_watch.gone_silent,
        }
        return self.runtime.status(self.satellite_watch.alive), values


def main(args=None) -> int:
    return run(RoverPlanner, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
