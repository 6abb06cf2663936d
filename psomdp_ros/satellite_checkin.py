"""satellite_checkin: the simulated world and the satellite that reports the rover's cell every κ ticks.

Each action received on rover/action is one tick of the world
(psomdp_core.closed_loop.SimulatedWorld): the true state moves with the map's stochastic
dynamics, and after every κ-th action the satellite publishes the rover's pose. The first
check-in is published at start-up; it is transient-local, so a rover started later still
receives it.
"""

from __future__ import annotations

import sys

import numpy as np
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from std_msgs.msg import Bool, Float64, Int32

from psomdp_core.closed_loop import SimulatedWorld
from psomdp_ros import topics
from psomdp_ros.node_support import StartupError, declare, declare_frame_id, declare_map, run

NODE_NAME = "satellite_checkin"
MAX_INDEX = 10**6  # largest start_row / start_col accepted
MAX_COUNT = 10**9  # largest max_ticks / episodes accepted


class SatelliteCheckin(Node):
    """Applies the rover's commands to the true state and checks the rover in every κ ticks."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.grid = declare_map(self)
        self.frame_id = declare_frame_id(self)
        start_row = declare(
            self, "start_row", -1, "Row of the true start cell; -1: the map's start S", integer_range=(-1, MAX_INDEX)
        )
        start_col = declare(
            self, "start_col", -1, "Column of the true start cell; -1: the map's start S", integer_range=(-1, MAX_INDEX)
        )
        seed = declare(self, "seed", 0, "Seed of the simulated dynamics", integer_range=(0, 2**31 - 1))
        max_ticks = declare(self, "max_ticks", 1000, "Tick limit of an episode", integer_range=(1, MAX_COUNT))
        episodes = declare(
            self,
            "episodes",
            1,
            "Episodes to run; each after the first starts at a check-in back at the start cell. 0: no limit",
            integer_range=(0, MAX_COUNT),
        )
        self.world = SimulatedWorld(
            self.grid.model,
            self._start_state(start_row, start_col),
            self.grid.goal_states,
            np.random.default_rng(seed),
            max_ticks=max_ticks,
            episodes=episodes,
        )
        self._checkin_pub = topics.publisher(self, topics.CHECKIN)
        self._return_pub = topics.publisher(self, topics.DISCOUNTED_RETURN)
        self._goal_pub = topics.publisher(self, topics.GOAL_REACHED)
        self._summary_pub = topics.publisher(self, topics.EPISODE_SUMMARY)
        rover_events = SubscriptionEventCallbacks(matched=self._on_rover_matched)
        topics.subscription(self, topics.ACTION, self._on_action, event_callbacks=rover_events)
        self._goal_pub.publish(Bool(data=False))
        self._publish_checkin(self.world.state)
        self.get_logger().info(f"seed {seed}; rover starts at cell {self._cell(self.world.state)}")

    def _start_state(self, row: int, col: int) -> int:
        if (row, col) == (-1, -1):
            return self.grid.start_state
        if -1 in (row, col):
            raise StartupError("parameters start_row and start_col: set both, or neither for the map's start")
        try:
            return self.grid.state_at(row, col)
        except ValueError as error:
            raise StartupError(f"parameters start_row, start_col: {error}") from None

    def _cell(self, state: int) -> tuple:
        return tuple(int(index) for index in self.grid.cells[state])

    def _on_action(self, message: Int32) -> None:
        try:
            step = self.world.apply(message.data)
        except ValueError as error:
            self.get_logger().warning(f"ignoring command: {error}")
            return
        self._return_pub.publish(Float64(data=self.world.discounted_return))
        if step.finished is not None:
            result = step.finished
            self._summary_pub.publish(topics.summary_message(step.episode, self.world.start_state, result))
            self._goal_pub.publish(Bool(data=result.reached))
            self.get_logger().info(
                f"episode {step.episode} {'reached the goal' if result.reached else 'hit the tick limit'} "
                f"after {result.ticks} ticks, {result.checkins} check-ins: discounted return "
                f"{result.discounted_return:.6f}"
            )
        if step.new_episode:
            self._goal_pub.publish(Bool(data=False))
        if step.checkin_state is not None:
            self._publish_checkin(step.checkin_state)

    def _on_rover_matched(self, info) -> None:
        if info.current_count > 1:
            self.get_logger().warning(f"{info.current_count} publishers on {topics.ACTION}: expected one rover")
        if info.current_count == 0 and info.current_count_change < 0 and self.world.phase:
            self.get_logger().warning("the rover left mid-interval: checking in now for the next rover")
            self._publish_checkin(self.world.reanchor())

    def _publish_checkin(self, state: int) -> None:
        self._checkin_pub.publish(
            topics.checkin_message(self.grid, state, self.frame_id, self.get_clock().now().to_msg())
        )


def main(args=None) -> int:
    return run(SatelliteCheckin, NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
