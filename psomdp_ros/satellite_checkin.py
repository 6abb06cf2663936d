"""
satellite_checkin: the simulated world, and the satellite that checks the rover in at its passes.

Each command applied from rover/action is one tick of the world
(psomdp_core.execution.simulation.SimulatedWorld); the check-in protocol — which rover is served,
which commands are applied, lost or dropped, when to check in — is
psomdp_core.execution.checkin_protocol.SatelliteLink's, and the world switches, refusals and
status are psomdp_core.execution.satellite_runtime.SatelliteRuntime's. The first check-in is
published at start-up; a rover asks for one of its own on rover/checkin_request and gets it at
once. Live maps (map_topic) and goals (goal_pose) give the same target worlds as the rover's;
the satellite moves its world onto one when a rover asks for a check-in in it. Passes follow
the map's schedule (every κ ticks, or checkin_schedule); miss_probability and pass_delay
simulate lost and slow passes.
"""

from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass
import sys
from typing import Dict, Optional, Tuple

import numpy as np
from psomdp_core.execution.checkin_protocol import (
    CheckinReport,
    CheckinRequest,
    Command,
    CommandOutcome,
    miss_generator,
    new_session,
)
from psomdp_core.execution.satellite_runtime import PassFaults, SatelliteRuntime
from psomdp_core.execution.simulation import SimulatedWorld
from psomdp_core.execution.status import Status
from psomdp_core.maps.gridworld import GridWorld, NoFreeCellError
from psomdp_core.maps.live_world import LiveWorld
from psomdp_ros import conversions, topics
from psomdp_ros.liveliness import Heartbeat, PeerWatch
from psomdp_ros.managed_node import ManagedNode
from psomdp_ros.map_loading import map_from_parameters
from psomdp_ros.node_runner import run
from psomdp_ros.parameters import declare, StartupError
from psomdp_ros.satellite_log import SatelliteLog
from rclpy.node import Node
from std_msgs.msg import Bool, Float64

NODE_NAME = 'satellite_checkin'
MAX_INDEX = 10**6  # largest start_row / start_col accepted
MAX_COUNT = 10**9  # largest max_ticks / episodes accepted
OBSERVATIONS_KEPT = 64  # the recent check-ins whose observation stamps are kept, and the held-back
# Published while active (/diagnostics, which says the lifecycle state, in every state).
PUBLISHED = (
    topics.CHECKIN,
    topics.CHECKIN_POSE,
    topics.DISCOUNTED_RETURN,
    topics.GOAL_REACHED,
    topics.EPISODE_SUMMARY,
)


@dataclass(frozen=True)
class Simulation:
    """The simulated world's parameters: start cell, seed, tick limit, episodes, pass faults."""

    start_row: int
    start_col: int
    seed: int
    max_ticks: int
    episodes: int
    miss_probability: float
    pass_delay: int

    @property
    def start_cell(self) -> Optional[Tuple[int, int]]:
        """Return the (row, col) of the true start cell, None for each map's start S."""
        if (self.start_row, self.start_col) == (-1, -1):
            return None
        return (self.start_row, self.start_col)

    def faults(self) -> PassFaults:
        """Return the simulated pass faults: missed passes (seeded by ``seed``), late check-ins."""
        return PassFaults(self.miss_probability, self.pass_delay, miss_generator(self.seed))

    def world(self, grid: GridWorld) -> SimulatedWorld:
        """Return the simulated world on ``grid`` (StartupError for a bad start cell)."""
        return SimulatedWorld(
            grid.model,
            start_state(grid, self.start_row, self.start_col),
            grid.goal_states,
            np.random.default_rng(self.seed),
            max_ticks=self.max_ticks,
            episodes=self.episodes,
        )


def declare_simulation(node: Node) -> Simulation:
    """Declare start_row, start_col, seed, max_ticks, episodes, miss_probability, pass_delay."""
    index = {'integer_range': (-1, MAX_INDEX)}
    return Simulation(
        start_row=declare(
            node, 'start_row', -1, "Row of the true start cell; -1: the map's start S", **index
        ),
        start_col=declare(
            node, 'start_col', -1, "Column of the true start cell; -1: the map's start S", **index
        ),
        seed=declare(
            node, 'seed', 0, 'Seed of the simulated dynamics', integer_range=(0, 2**31 - 1)
        ),
        max_ticks=declare(
            node, 'max_ticks', 1000, 'Tick limit of an episode', integer_range=(1, MAX_COUNT)
        ),
        episodes=declare(
            node,
            'episodes',
            1,
            'Episodes to run; each after the first starts at a check-in back at the start cell. '
            '0: no limit',
            integer_range=(0, MAX_COUNT),
        ),
        miss_probability=declare(
            node,
            'miss_probability',
            0.0,
            'Probability that a pass is missed (no check-in published), per pass, seeded by seed',
            float_range=(0.0, 1.0),
        ),
        pass_delay=declare(
            node,
            'pass_delay',
            0,
            "Applied commands between a pass's observation and its check-in message",
            integer_range=(0, MAX_COUNT),
        ),
    )


def start_state(grid: GridWorld, row: int, col: int) -> int:
    """Return the state of the start cell (row, col), or of the map's S for (-1, -1)."""
    if (row, col) == (-1, -1):
        return grid.start_state
    if -1 in (row, col):
        raise StartupError(
            "parameters start_row and start_col: set both, or neither for the map's start"
        )
    try:
        return grid.state_at(row, col)
    except NoFreeCellError as error:
        raise StartupError(f'parameters start_row, start_col: {error}') from None


class SatelliteCheckin(ManagedNode):
    """Applies the served rover's commands to the true state and checks it in every κ ticks."""

    IDLE = 'not serving'
    runtime: Optional[SatelliteRuntime] = None  # what configure made; None while unconfigured

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, 'rover', **kwargs)

    def declare_own(self) -> None:
        """Declare the simulation's parameters."""
        self.checkins_published = 0
        # When each recent check-in was observed: its pose is stamped then, not when published.
        self._observed_at: 'OrderedDict[CheckinReport, object]' = OrderedDict()
        self.simulation = declare_simulation(self)

    def configure(self) -> None:
        """Load the map and the simulated world, make the entities."""
        grid = map_from_parameters(self)
        world = self.simulation.world(grid)
        self.live_map = self.make_live_map(grid, self._on_target)
        faults = self.simulation.faults()
        self.runtime = SatelliteRuntime(
            grid, world, self.live_map.targets, new_session(), faults, self.simulation.start_cell
        )
        # The latched goal flag: False at the start of the first episode; published while
        # active, and at activation when the latched publisher has not had its value.
        self._goal_reached, self._goal_sent = False, None
        self.satellite_log = SatelliteLog(self.runtime)
        self._observation_stamp(self.runtime.link.checkin)  # observed now, published at activation
        self.rover_watch = PeerWatch(self, 'rover', topics.ACTION, self.diagnose)
        self._make_publishers()
        self._subscribe()
        self.node_log.emit(*self.satellite_log.configured(self.simulation.seed, faults))

    def _make_publishers(self) -> None:
        published = topics.lifecycle_publishers(self, PUBLISHED)
        out = {topic: self.entities.made(pub) for topic, pub in published.items()}
        self._checkin_pub, self._pose_pub = out[topics.CHECKIN], out[topics.CHECKIN_POSE]
        self._return_pub, self._goal_pub = out[topics.DISCOUNTED_RETURN], out[topics.GOAL_REACHED]
        self._summary_pub = out[topics.EPISODE_SUMMARY]
        self.entities.made(Heartbeat(self, [self._checkin_pub]).timer)

    def _subscribe(self) -> None:
        read = self.reader.reading
        self.subscribe_peer(
            topics.ACTION, read('command', conversions.command_of, self._on_command),
            matched=self._on_rover_matched, liveliness=self.rover_watch.on_liveliness,
        )
        requests = read('check-in request', conversions.request_of, self._on_request)
        self.subscribe(topics.CHECKIN_REQUEST, requests)

    def activate(self) -> None:
        """Serve: publish the goal flag if it changed (or is new) and the latest check-in."""
        if self._goal_sent != self._goal_reached:  # latched: kept through pauses
            self._publish_goal(self._goal_reached)
        self._publish_checkin(self.runtime.link.checkin)

    def deactivate(self) -> None:
        """Stop serving: commands and requests are ignored until activated again."""

    def release(self) -> None:
        self.runtime = None

    def check_map(self, grid: GridWorld) -> None:
        """Refuse a new map without a free cell at start_row, start_col, as configure does."""
        start_state(grid, self.simulation.start_row, self.simulation.start_col)

    def switch_map(self, targets: LiveWorld, reason: str) -> None:
        """
        Move onto the new map, κ or γ at once; the next check-in tells the rover.

        The world it runs already is no news (``ros2 param load`` of the shipped parameter
        file, its map_file unchanged, started a new episode on the same world).
        """
        if self.runtime.runs(targets.target):
            return
        self.runtime.targets = targets
        self.live_map.replace_targets(targets)
        switch = self.runtime.switch_to(targets.target)
        self._publish_goal(False)  # the switch starts an episode
        self.node_log.emit(*self.satellite_log.switch(switch, reason))
        self._publish_checkin(self.runtime.link.checkin)

    @property
    def world(self) -> SimulatedWorld:
        return self.runtime.world

    def _on_request(self, request: CheckinRequest) -> None:
        event = self.runtime.on_request(request)
        if event.switch is not None:
            self._publish_goal(False)  # the switch starts an episode
        self.node_log.emit(*self.satellite_log.request(event, request))
        if event.report is not None:
            self._publish_checkin(event.report)
        elif event.refusal_reported and self.runtime.link.checkin is not None:
            # Its model is named in the check-in: the refused rover says why, not only waits.
            self._publish_checkin(self.runtime.link.checkin)
        if event.refusal_reported or event.refusals_cleared:  # an error begins or is over
            self.diagnose()

    def _on_target(self, world: GridWorld, reason: str) -> None:
        self.node_log.emit(*self.satellite_log.target(reason))

    def _on_command(self, command: Command) -> None:
        outcome = self.runtime.on_command(command)
        if outcome.observed is not None:
            self._observation_stamp(outcome.observed)
        if outcome.step is not None:
            self._publish_step(outcome)
        self.node_log.emit(*self.satellite_log.command(command, outcome))
        if outcome.step is not None and outcome.checkin is not None:
            self._publish_checkin(outcome.checkin)

    def _publish_step(self, outcome: CommandOutcome) -> None:
        step, world = outcome.step, self.world
        self._return_pub.publish(Float64(data=world.discounted_return))
        if step.finished is not None:
            summary = conversions.summary_message(step.episode, world.start_state, step.finished)
            self._summary_pub.publish(summary)
            self._publish_goal(step.finished.reached)
        if step.new_episode:
            self._publish_goal(False)

    def _on_rover_matched(self, info) -> None:
        self.rover_watch.on_matched(info)
        self.node_log.emit(*self.satellite_log.rover_publishers(info.current_count, topics.ACTION))

    def _publish_goal(self, reached: bool) -> None:
        """Set the goal flag; publish it while active (activation publishes it otherwise)."""
        self._goal_reached = reached
        if self.active:
            self._goal_pub.publish(Bool(data=reached))
            self._goal_sent = reached

    def _publish_checkin(self, report: CheckinReport) -> None:
        """Publish ``report`` and its pose while active (activation publishes the latest)."""
        if not self.active:
            return
        grid, stamp = self.runtime.grid, self._observation_stamp(report)
        self._checkin_pub.publish(conversions.checkin_message(grid, report))
        self._pose_pub.publish(conversions.pose_message(grid, report.state, self.frame_id, stamp))
        self.checkins_published += 1

    def _observation_stamp(self, report: CheckinReport):
        """
        Return when ``report`` was observed: now, the first time it is seen (a pass, an answer).

        A check-in held back ``pass_delay`` ticks, or published again (an activation, a
        repeated request), keeps the stamp of its observation: its pose was stamped when
        published, ``pass_delay`` ticks late.
        """
        if report not in self._observed_at:
            self._observed_at[report] = self.get_clock().now().to_msg()
            # Held back, up to one check-in per tick of pass_delay waits to be published.
            while len(self._observed_at) > OBSERVATIONS_KEPT + self.simulation.pass_delay:
                self._observed_at.popitem(last=False)
        return self._observed_at[report]

    def diagnostics(self) -> Tuple[Status, Dict[str, object]]:
        values = {
            **self.runtime.diagnostic_values(),
            'check-ins published': self.checkins_published,
            'messages malformed': self.reader.malformed,
            'rovers gone silent': self.rover_watch.gone_silent,
        }
        return self.runtime.status(self.rover_watch.alive), values


def main(args=None) -> int:
    return run(SatelliteCheckin, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
