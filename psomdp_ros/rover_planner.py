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

import numpy as np
from psomdp_core.execution.checkin_protocol import CheckinReport, CheckinRequest
from psomdp_core.execution.executive import (
    AcceptedCheckin,
    CONTINUE,
    ON_MISSED_PASS,
    TickAction,
    validated_grace,
    validated_on_missed_pass,
)
from psomdp_core.execution.replanning import BackgroundSolver
from psomdp_core.execution.rover_runtime import RoverRuntime, WorldSwitch
from psomdp_core.execution.status import Status
from psomdp_core.maps.gridworld import GridWorld
from psomdp_core.maps.live_world import LiveWorld
from psomdp_core.progress import per_round
from psomdp_ros import conversions, state_grids, topics
from psomdp_ros.liveliness import Heartbeat, PeerWatch, steady_timer
from psomdp_ros.managed_node import ManagedNode
from psomdp_ros.map_loading import map_from_parameters
from psomdp_ros.node_runner import run
from psomdp_ros.parameters import declare, LARGEST_INTEGER, StartupError
from psomdp_ros.policy_loading import declare_policy_file, load_policy_logged, policy_path
from psomdp_ros.rover_log import RoverLog
from psomdp_ros.state_grids import StateGridPublisher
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
    runtime: Optional[RoverRuntime] = None  # what configure made; None while unconfigured
    _tick_timer = None

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, 'satellite', **kwargs)

    def declare_own(self) -> None:
        """Declare tick_period, the missed-pass and the policy-file parameters."""
        self.tick_period = declare(
            self, 'tick_period', 0.5, 'Seconds per tick: one action is published per tick',
            float_range=(1e-4, 3600.0), dynamic=True,
        )
        self.missed_pass = declare_missed_pass(self)
        self.policy_file, self.resolve_on_mismatch = declare_policy_file(self)

    def configure(self) -> None:
        """Load the map and the policy (every parameter is checked first), make the entities."""
        grid = map_from_parameters(self)
        missed_pass = checked_missed_pass(self.missed_pass, grid)
        path = policy_path(self.policy_file, grid)
        cached = load_policy_logged(self, grid, path, self.resolve_on_mismatch)
        solver = BackgroundSolver(progress=per_round(self.get_logger().info))
        self.runtime = RoverRuntime(grid, cached, solver, **missed_pass)
        self.rover_log = RoverLog(self.runtime)
        self.satellite_watch = PeerWatch(self, 'satellite', topics.CHECKIN, self.diagnose)
        self._make_publishers()
        self.live_map = self.make_live_map(grid, self._on_target)
        checkins = self.reader.reading('check-in', self._checkin_of, self._on_checkin)
        watch = self.satellite_watch
        self.subscribe_peer(
            topics.CHECKIN, checkins, liveliness=watch.on_liveliness, matched=watch.on_matched
        )
        self.entities.made(steady_timer(self, PROGRESS_SECONDS, self._on_progress_timer))
        self.get_logger().info(f'session {self.runtime.executive.session}; configured')

    def _make_publishers(self) -> None:
        published = topics.lifecycle_publishers(self, PUBLISHED)
        self._out = {topic: self.entities.made(pub) for topic, pub in published.items()}
        matched = PublisherEventCallbacks(matched=self._on_request_matched)
        self._request_pub = self.entities.made(
            topics.lifecycle_publisher(self, topics.CHECKIN_REQUEST, event_callbacks=matched)
        )
        self._values = StateGridPublisher(self, self._out, state_grids.VALUE_MAP, self.frame_id)
        self._belief = StateGridPublisher(self, self._out, state_grids.BELIEF, self.frame_id)
        self.entities.made(Heartbeat(self, [self._out[topics.ACTION]]).timer)

    def activate(self) -> None:
        """Publish the value map, ask for a check-in again and start ticking."""
        self._publish_values()
        self._publish_dilatory_ticks()
        self.runtime.executive.await_checkin()  # a plan from before a pause may be stale
        self._request_checkin()  # heard now if the satellite has matched, else once it does
        self._restart_ticks()
        self.get_logger().info(
            f'ticking every {self.tick_period} s; '
            f'waiting for a check-in of its own on {topics.CHECKIN}'
        )

    def deactivate(self) -> None:
        """Stop ticking: no command and no request until activated again."""
        self._tick_timer = self.entities.replaced(self._tick_timer, None)

    def release(self) -> None:
        if self.runtime is not None:
            self.runtime.solver.close()
        self.runtime = self._tick_timer = None

    def check_map(self, grid: GridWorld) -> None:
        """Refuse a new κ or schedule that checkin_grace does not fit, as configure does."""
        checked_missed_pass(self.missed_pass, grid)

    def switch_map(self, targets: LiveWorld, reason: str) -> None:
        """
        Solve the new map, κ or γ in the background, like a live map.

        The world it runs already, with no other solve pending, is no news (a parameter set
        to its own value solved it again).
        """
        if self.runtime.runs(targets.target):
            return
        self.live_map.replace_targets(targets)
        self._on_target(targets.target, reason)

    def apply_changes(self, values: Dict[str, object]) -> None:
        """Rebuild the tick timer at once for a new tick_period."""
        self.tick_period = values.get('tick_period', self.tick_period)
        if 'tick_period' in values and self._tick_timer is not None:
            self._restart_ticks()

    def _restart_ticks(self) -> None:
        timer = self.create_timer(self.tick_period, self._on_tick)
        self._tick_timer = self.entities.replaced(self._tick_timer, timer)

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
        self.node_log.emit(*self.rover_log.target(world, reason))

    def _on_progress_timer(self) -> None:
        news = self.runtime.solve_news()
        self._publish_switch(news.switch)
        self.node_log.emit(*self.rover_log.solve_news(news))

    def _checkin_of(self, message: Float64MultiArray) -> CheckinReport:
        return conversions.checkin_of(message, self.runtime.grid)

    def _on_checkin(self, report: CheckinReport) -> None:
        event = self.runtime.on_checkin(report)
        self._publish_switch(event.switch)
        if event.reception is not None and event.reception.accepted is not None:
            self._publish_accepted(event.reception.accepted)
        self.node_log.emit(*self.rover_log.checkin(event))
        if event.problem_reported or event.problems_cleared:
            self.diagnose()
        if event.request:
            self._request_checkin()

    def _on_tick(self) -> None:
        event = self.runtime.on_tick(self._commands_heard())
        self._publish_switch(event.switch)
        if event.request is not None:
            self._publish_request(event.request)
        if event.issued is not None:
            self._publish_command(event.issued)
        self.node_log.emit(*self.rover_log.tick(event))

    def _publish_command(self, issued: TickAction) -> None:
        if issued.plan is not None:  # planned from the belief at a missed pass
            self._out[topics.PLAN].publish(conversions.plan_message(issued.plan))
            self._publish_path(issued.plan[1:])  # its first action is the one just issued
        self._out[topics.ACTION].publish(conversions.command_message(issued.command))
        self._belief.publish(self.runtime.grid, self.runtime.executive.belief)
        if issued.dilatory:
            self._publish_dilatory_ticks()

    def _publish_switch(self, switch: Optional[WorldSwitch]) -> None:
        if switch is not None and switch.solved is not None:
            self._publish_values()

    def _publish_accepted(self, checkin: AcceptedCheckin) -> None:
        self._out[topics.PLAN].publish(conversions.plan_message(checkin.plan))
        self._belief.publish(self.runtime.grid, self.runtime.executive.belief)
        self._publish_path(checkin.plan)

    def _publish_path(self, plan: np.ndarray) -> None:
        """Publish the most likely path of ``plan`` from the rover's likeliest state now."""
        path = self.runtime.expected_path(plan)
        stamp = self.get_clock().now().to_msg()
        message = conversions.path_message(self.runtime.grid, path, self.frame_id, stamp)
        self._out[topics.PATH].publish(message)

    def _publish_values(self) -> None:
        self._values.publish(self.runtime.grid, self.runtime.cached.policy.values)

    def _publish_dilatory_ticks(self) -> None:
        dilatory_ticks = UInt32(data=self.runtime.executive.dilatory_ticks)
        self._out[topics.DILATORY_TICKS].publish(dilatory_ticks)

    def _request_checkin(self) -> None:
        self._publish_request(self.runtime.executive.request())

    def _publish_request(self, request: CheckinRequest) -> None:
        self._request_pub.publish(conversions.request_message(request))

    def diagnostics(self) -> Tuple[Status, Dict[str, object]]:
        values = {
            **self.runtime.diagnostic_values(),
            'check-ins malformed': self.reader.malformed,
            'satellites gone silent': self.satellite_watch.gone_silent,
        }
        return self.runtime.status(self.satellite_watch.alive), values


def main(args=None) -> int:
    return run(RoverPlanner, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
