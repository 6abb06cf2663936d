"""rover_planner: commits to π(cell) at each satellite check-in and issues one action per tick.

The planning itself is psomdp_core's: the policy comes from the cache or a branch-and-bound
solve (psomdp_core.policy_cache), the plan execution and belief from
psomdp_core.closed_loop.RoverExecutive. This node converts poses, grids and time.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from std_msgs.msg import Int32, UInt32

from psomdp_core.closed_loop import RoverExecutive
from psomdp_core.policy_cache import CACHE, SOLVED, load_or_solve
from psomdp_core.policy_io import PolicyMismatchError
from psomdp_core.progress import per_round
from psomdp_core.sequences import format_sequence
from psomdp_ros import topics
from psomdp_ros.node_support import StartupError, declare, declare_frame_id, declare_map, run

NODE_NAME = "rover_planner"
DILATORY_LOG_SECONDS = 5.0  # at most one dilatory warning per this many seconds


def default_policy_file(map_name: str, kappa: int) -> Path:
    """$ROS_HOME/psomdp/<map>_kappa<κ>.npz (ROS_HOME defaults to ~/.ros)."""
    ros_home = Path(os.environ.get("ROS_HOME") or Path.home() / ".ros")
    return ros_home / "psomdp" / f"{map_name}_kappa{kappa}.npz"


class RoverPlanner(Node):
    """Plan lookup at check-ins, one action per tick, belief and value map for RViz."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.grid = declare_map(self)
        model = self.grid.model
        self.frame_id = declare_frame_id(self)
        tick_period = declare(
            self, "tick_period", 0.5, "Seconds per tick: one action is published per tick", float_range=(1e-4, 3600.0)
        )
        policy_file = declare(
            self,
            "policy_file",
            "",
            "Policy cache (.npz); empty: $ROS_HOME/psomdp/<map>_kappa<kappa>.npz",
        )
        resolve_on_mismatch = declare(
            self,
            "resolve_on_mismatch",
            True,
            "A policy_file solved for another map, kappa or discount: re-solve and overwrite it "
            "(true) or refuse to start (false)",
        )
        path = Path(policy_file).expanduser() if policy_file else default_policy_file(self.grid.name, model.kappa)
        self.cached = self._policy(path, resolve_on_mismatch)
        self.executive = RoverExecutive(model, self.cached.policy.plans, noop=self.grid.noop_action)

        self._action_pub = topics.publisher(self, topics.ACTION)
        self._plan_pub = topics.publisher(self, topics.PLAN)
        self._belief_pub = topics.publisher(self, topics.BELIEF)
        self._probabilities_pub = topics.publisher(self, topics.BELIEF_PROBABILITIES)
        self._dilatory_pub = topics.publisher(self, topics.DILATORY_TICKS)
        self._value_map_pub = topics.publisher(self, topics.VALUE_MAP)
        self._values_pub = topics.publisher(self, topics.VALUES)
        self._publish_values()
        self._dilatory_pub.publish(UInt32(data=0))
        topics.subscription(self, topics.CHECKIN, self._on_checkin)
        self.create_timer(tick_period, self._on_tick)
        self.get_logger().info(f"ticking every {tick_period} s; waiting for the first check-in on {topics.CHECKIN}")

    def _policy(self, path: Path, resolve_on_mismatch: bool):
        try:
            progress = per_round(self.get_logger().info)  # one log line per policy-iteration round
            cached = load_or_solve(
                self.grid.model, path, self.grid.cells, resolve_on_mismatch, progress=progress
            )
        except PolicyMismatchError as error:
            raise StartupError(f"policy_file: {error} (set resolve_on_mismatch:=true to re-solve)") from None
        except OSError as error:
            raise StartupError(f"policy_file {str(path)!r} cannot be read: {error.strerror or error}") from None
        logger = self.get_logger()
        if cached.rejected:
            logger.warning(f"policy cache rejected, re-solving: {cached.rejected}")
        if cached.source == CACHE:
            logger.info(f"policy loaded from cache {path}")
        else:
            logger.info(f"policy solved by branch and bound in {cached.seconds:.2f} s")
        if cached.write_error:
            logger.warning(f"policy not cached: {cached.write_error}")
        elif cached.source == SOLVED:
            logger.info(f"policy cached in {path}")
        start = self.grid.start_state
        logger.info(f"U*(start) = {cached.policy.values[start]:.6f} at state {start}")
        return cached

    def _publish_values(self) -> None:
        values = self.cached.policy.values
        low, high = values.min(), values.max()
        fractions = (values - low) / (high - low) if high > low else values * 0.0
        stamp = self.get_clock().now().to_msg()
        self._value_map_pub.publish(topics.occupancy_grid(self.grid, fractions, self.frame_id, stamp))
        self._values_pub.publish(topics.state_vector_message(values))

    def _on_checkin(self, message: PoseStamped) -> None:
        if message.header.frame_id != self.frame_id:
            self.get_logger().warning(
                f"ignoring check-in in frame {message.header.frame_id!r}, expected {self.frame_id!r}"
            )
            return
        try:
            state = self.grid.state_at_position(message.pose.position.x, message.pose.position.y)
        except ValueError as error:
            self.get_logger().warning(f"ignoring check-in: {error}")
            return
        checkin = self.executive.check_in(state)
        if checkin is None:
            return
        self._plan_pub.publish(topics.plan_message(checkin.plan))
        self._publish_belief()
        row, col = self.grid.cells[state]
        late = f", {checkin.lateness} ticks late" if checkin.lateness else ""
        self.get_logger().info(
            f"check-in #{self.executive.checkins} at cell ({row}, {col}) for tick {checkin.tick}{late}: "
            f"plan {format_sequence(checkin.plan, self.grid.model.action_names)}"
        )

    @property
    def ready(self) -> bool:
        """Whether the rover acts: it has a first check-in and its commands have a subscriber.

        Commands are volatile, so the first one waits until the satellite's subscription has
        matched; from then on one action is issued per tick, heard or not.
        """
        return self.executive.started and (self.executive.ticks > 0 or self._action_pub.get_subscription_count() > 0)

    def _on_tick(self) -> None:
        if not self.ready:
            return
        issued = self.executive.next_action()
        self._action_pub.publish(Int32(data=issued.action))
        self._publish_belief()
        if issued.dilatory:
            self._dilatory_pub.publish(UInt32(data=self.executive.dilatory_ticks))
            self.get_logger().warning(
                f"tick {issued.tick}: plan ran out before the check-in, waiting (no-op); "
                f"dilatory ticks so far: {self.executive.dilatory_ticks}",
                throttle_duration_sec=DILATORY_LOG_SECONDS,
            )

    def _publish_belief(self) -> None:
        belief = self.executive.belief
        self._belief_pub.publish(
            topics.occupancy_grid(self.grid, belief, self.frame_id, self.get_clock().now().to_msg())
        )
        self._probabilities_pub.publish(topics.state_vector_message(belief))


def main(args=None) -> int:
    return run(RoverPlanner, NODE_NAME, args)


if __name__ == "__main__":
    sys.exit(main())
