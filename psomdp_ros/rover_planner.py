"""
rover_planner: commits to π(cell) at each satellite check-in and issues one command per tick.

The planning itself is psomdp_core's: the policy comes from the cache or a branch-and-bound
solve (psomdp_core.files.policy_cache), the check-in protocol, plan execution and belief from
psomdp_core.execution.executive.RoverExecutive.
A live map (map_topic) or goal (goal_pose) retargets
the world (psomdp_core.maps.live_world) and is solved in the background
(psomdp_core.execution.replanning.BackgroundSolver) while the rover keeps ticking with the plan it
has; the new plan takes over at the next check-in after the solve, when the rover asks the
satellite for a check-in in the new world. This node converts messages, grids and time.
"""

from __future__ import annotations

import os
from pathlib import Path
import sys

from diagnostic_msgs.msg import DiagnosticStatus
from psomdp_core.execution.checkin_protocol import MISMATCH, PREVIOUS_WORLD
from psomdp_core.execution.executive import Reception, RoverExecutive
from psomdp_core.execution.replanning import BackgroundSolver
from psomdp_core.files.policy_cache import CACHE, load_or_solve, SOLVED
from psomdp_core.files.policy_io import PolicyMismatchError
from psomdp_core.maps.gridworld import GridWorld
from psomdp_core.progress import per_round
from psomdp_core.solvers.sequences import format_sequence
from psomdp_core.tools.plan_path import most_likely_path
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
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from std_msgs.msg import Float64MultiArray, UInt32

NODE_NAME = 'rover_planner'
LOG_SECONDS = 5.0  # at most one warning of a kind per this many seconds
DIAGNOSTICS_SECONDS = 1.0
PROGRESS_SECONDS = 5.0  # wall seconds between progress lines of a background solve


def default_policy_file(map_name: str, kappa: int) -> Path:
    """$ROS_HOME/psomdp/<map>_kappa<κ>.npz (ROS_HOME defaults to ~/.ros)."""
    ros_home = Path(os.environ.get('ROS_HOME') or Path.home() / '.ros')
    return ros_home / 'psomdp' / f'{map_name}_kappa{kappa}.npz'


class RoverPlanner(Node):
    """Plan lookup at check-ins, one command per tick, belief and value map for RViz."""

    def __init__(self, **kwargs):
        super().__init__(NODE_NAME, **kwargs)
        self.grid = declare_map(self)
        self.frame_id = declare_frame_id(self)
        tick_period = declare(
            self,
            'tick_period',
            0.5,
            'Seconds per tick: one action is published per tick',
            float_range=(1e-4, 3600.0),
        )
        peer_timeout = declare_peer_timeout(self, 'satellite')
        # Every parameter is checked before the start-up solve, which may take long.
        self.live = LiveMapInput(self, self.grid, self.frame_id, self._on_target)
        self.cached = self._policy(*self._declare_policy_file())
        self.executive = self._executive()
        self.ticks = 0  # timer ticks handled
        self.satellite_watch = topics.PeerWatch(
            self, 'satellite', topics.CHECKIN, self._publish_diagnostics
        )
        self._problems_logged = set()
        self.malformed_checkins = 0
        self._create_publishers()
        self._publish_values()
        self.solver = BackgroundSolver(progress=per_round(self.get_logger().info))
        self._announced_ready = False
        topics.steady_timer(self, PROGRESS_SECONDS, self._log_progress)
        self._dilatory_pub.publish(UInt32(data=0))
        satellite_events = SubscriptionEventCallbacks(
            liveliness=self.satellite_watch.on_liveliness
        )
        topics.subscription(
            self,
            topics.CHECKIN,
            self._on_checkin,
            topics.watched(topics.CHECKIN, peer_timeout),
            event_callbacks=satellite_events,
        )
        self.tick_period = tick_period
        self.create_timer(tick_period, self._on_tick)
        self._heartbeat = topics.Heartbeat(self, [self._action_pub])
        topics.steady_timer(self, DIAGNOSTICS_SECONDS, self._publish_diagnostics)
        self.get_logger().info(
            f'session {self.executive.session}; ticking every {tick_period} s; '
            f'waiting for a check-in of its own on {topics.CHECKIN}'
        )

    def _executive(self) -> RoverExecutive:
        """Return a new executive (a new session) for the current world and policy."""
        policy = self.cached.policy
        return RoverExecutive(
            self.grid.model, policy.phase_plans, policy.phase_values, new_session()
        )

    def _declare_policy_file(self) -> tuple:
        policy_file = declare(
            self,
            'policy_file',
            '',
            'Policy cache (.npz); empty: $ROS_HOME/psomdp/<map>_kappa<kappa>.npz',
        )
        resolve_on_mismatch = declare(
            self,
            'resolve_on_mismatch',
            True,
            'A policy_file solved for another map, kappa or discount, or not a valid policy: '
            're-solve and overwrite it (true) or refuse to start (false)',
        )
        if policy_file:
            return Path(policy_file).expanduser(), resolve_on_mismatch
        return default_policy_file(self.grid.name, self.grid.model.kappa), resolve_on_mismatch

    def _create_publishers(self) -> None:
        self._action_pub = topics.publisher(self, topics.ACTION)
        request_events = PublisherEventCallbacks(matched=self._on_request_matched)
        self._request_pub = topics.publisher(
            self, topics.CHECKIN_REQUEST, event_callbacks=request_events
        )
        self._plan_pub = topics.publisher(self, topics.PLAN)
        self._belief_pub = topics.publisher(self, topics.BELIEF)
        self._probabilities_pub = topics.publisher(self, topics.BELIEF_PROBABILITIES)
        self._dilatory_pub = topics.publisher(self, topics.DILATORY_TICKS)
        self._value_map_pub = topics.publisher(self, topics.VALUE_MAP)
        self._path_pub = topics.publisher(self, topics.PATH)
        self._values_pub = topics.publisher(self, topics.VALUES)
        self._diagnostics_pub = topics.publisher(self, topics.DIAGNOSTICS)

    def _policy(self, path: Path, resolve_on_mismatch: bool):
        try:
            progress = per_round(self.get_logger().info)  # one log line per policy-iteration round
            cached = load_or_solve(
                self.grid.model, path, self.grid.cells, resolve_on_mismatch, progress=progress
            )
        except PolicyMismatchError as error:
            raise StartupError(
                f'policy_file: {error} (set resolve_on_mismatch:=true to re-solve)'
            ) from None
        except OSError as error:
            reason = error.strerror or error
            raise StartupError(f'policy_file {str(path)!r} cannot be read: {reason}') from None
        except ValueError as error:  # the solver's size check refused the solve
            raise StartupError(f'cannot solve the policy: {error}') from None
        except MemoryError:
            raise StartupError(
                'cannot solve the policy: out of memory (a smaller map or kappa)'
            ) from None
        logger = self.get_logger()
        if cached.rejected:
            logger.warning(f'policy cache rejected, re-solving: {cached.rejected}')
        if cached.source == CACHE:
            logger.info(f'policy loaded from cache {path}')
        else:
            logger.info(f'policy solved by branch and bound in {cached.seconds:.2f} s')
        if cached.write_error:
            logger.warning(f'policy not cached: {cached.write_error}')
        elif cached.source == SOLVED:
            logger.info(f'policy cached in {path}')
        start = self.grid.start_state
        logger.info(f'U*(start) = {cached.policy.values[start]:.6f} at state {start}')
        return cached

    def destroy_node(self) -> None:
        self.solver.close()
        super().destroy_node()

    def _publish_values(self) -> None:
        values = self.cached.policy.values
        low, high = values.min(), values.max()
        fractions = (values - low) / (high - low) if high > low else values * 0.0
        stamp = self.get_clock().now().to_msg()
        self._value_map_pub.publish(
            topics.occupancy_grid(self.grid, fractions, self.frame_id, stamp)
        )
        self._values_pub.publish(topics.state_vector_message(values))

    def _request_checkin(self) -> None:
        self._request_pub.publish(topics.request_message(self.executive.request()))

    def _on_request_matched(self, info) -> None:
        if info.current_count_change > 0 and not self.executive.started:
            self._request_checkin()

    def _on_target(self, world: GridWorld, reason: str) -> None:
        self.solver.request(world, reason)
        self._announced_ready = False
        self.get_logger().info(
            f'{reason}: solving {world.model.num_states} states in the background; '
            'ticks go on with the current plan'
        )

    def _log_progress(self) -> None:
        progress = self.solver.progress()
        if progress is not None:
            self.get_logger().info(
                f'{progress.reason}: still solving, {progress.seconds:.0f} s so far'
            )
        elif self.solver.ready and not self._announced_ready:
            self._announced_ready = True
            if self.solver.failed:
                self._switch_if_solved()  # takes the failure now: logged, the current plan kept
            else:
                self.get_logger().info(
                    'background solve done: the new plan starts at the next check-in'
                )

    def _switch_if_solved(self) -> bool:
        """
        Take a finished background solve, if there is one; return whether the rover switched.

        The rover takes the solve's world and policy and a new executive, then asks the
        satellite for a check-in in that world.
        """
        try:
            solved = self.solver.take()
        except (ValueError, OSError, MemoryError, RuntimeError) as error:
            self.get_logger().error(f'background solve failed, keeping the current plan: {error}')
            return False
        if solved is None:
            return False
        self.grid, self.cached = solved.world, solved.cached
        self.executive = self._executive()
        self._publish_values()
        start = self.grid.start_state
        self.get_logger().info(
            f'switched to the plan for the {solved.reason}: {self.grid.model.num_states} states, '
            f'solved in {solved.cached.seconds:.2f} s ({solved.cached.source}), '
            f'U*(start) = {self.cached.policy.values[start]:.6f}; session {self.executive.session}'
        )
        self._request_checkin()
        return True

    def _on_checkin(self, message: Float64MultiArray) -> None:
        if self._switch_if_solved():
            # The check-in is of the previous world; the satellite answers the new request.
            self.executive.drop(PREVIOUS_WORLD)
            return
        try:
            report = topics.checkin_of(message, self.grid)
        except ValueError as error:
            self.malformed_checkins += 1
            self.get_logger().warning(
                f'ignoring a malformed check-in: {error}', throttle_duration_sec=LOG_SECONDS
            )
            return
        reception = self.executive.receive(report)
        if reception.accepted is not None:
            self._on_accepted(reception)
        else:
            self._on_dropped(reception, report)
        if reception.request:
            self._request_checkin()

    def _on_accepted(self, reception: Reception) -> None:
        checkin = reception.accepted
        self._plan_pub.publish(topics.plan_message(checkin.plan))
        self._publish_belief()
        phase, plans = self.executive.phase, self.executive.phase_plans
        following = plans[phase:] + plans[:phase]  # this check-in's phase first
        path = most_likely_path(self.grid.model, following, checkin.report.state)
        stamp = self.get_clock().now().to_msg()
        self._path_pub.publish(topics.path_message(self.grid, path, self.frame_id, stamp))
        row, col = self.grid.cells[checkin.report.state]
        late = f', {checkin.lateness} commands late' if checkin.lateness else ''
        self.get_logger().info(
            f'check-in #{self.executive.checkins} at cell ({row}, {col}) after command '
            f'{checkin.report.follows}{late}: '
            f'plan {format_sequence(checkin.plan, self.grid.model.action_names)}'
        )
        if self._problems_logged:
            self._problems_logged.clear()
            self._publish_diagnostics()

    def _on_dropped(self, reception: Reception, report) -> None:
        if reception.dropped == MISMATCH:
            if reception.problem not in self._problems_logged:
                self._problems_logged.add(reception.problem)
                self.get_logger().error(
                    f'refusing the check-ins of satellite session {report.satellite}: '
                    f'it runs another model ({reception.problem})'
                )
                self._publish_diagnostics()
            return
        text = (
            f'dropped a check-in ({reception.dropped}): satellite session {report.satellite}, '
            f'check-in {report.index}, for rover session {report.rover}; dropped so far: '
            f'{dict(self.executive.dropped)}'
        )
        if reception.request:  # not yet (or no longer) served: expected, the rover asks now
            self.get_logger().info(
                f'{text}; asking for a check-in of its own', throttle_duration_sec=LOG_SECONDS
            )
        else:
            self.get_logger().warning(text, throttle_duration_sec=LOG_SECONDS)

    @property
    def ready(self) -> bool:
        """
        Whether the rover acts: it has a check-in of its own and its commands have a subscriber.

        Commands are volatile, so the first one waits until the satellite's subscription has
        matched; from then on one command is issued per tick, heard or not.
        """
        return self.executive.started and (
            self.executive.next_sequence > 0 or self._action_pub.get_subscription_count() > 0
        )

    def _on_tick(self) -> None:
        self.ticks += 1
        if not self.executive.started:
            if not self._switch_if_solved():
                self._request_checkin()
            return
        if not self.ready:
            return
        issued = self.executive.next_action()
        self._action_pub.publish(topics.command_message(issued.command))
        self._publish_belief()
        if issued.dilatory:
            self._dilatory_pub.publish(UInt32(data=self.executive.dilatory_ticks))
            self.get_logger().warning(
                f'command {issued.command.sequence}: plan ran out before the check-in, '
                f'waiting (no-op); dilatory ticks so far: {self.executive.dilatory_ticks}',
                throttle_duration_sec=LOG_SECONDS,
            )

    def _publish_belief(self) -> None:
        belief = self.executive.belief
        stamp = self.get_clock().now().to_msg()
        self._belief_pub.publish(topics.occupancy_grid(self.grid, belief, self.frame_id, stamp))
        self._probabilities_pub.publish(topics.state_vector_message(belief))

    def _publish_diagnostics(self) -> None:
        executive, policy = self.executive, self.cached.policy
        if self._problems_logged:
            level, summary = DiagnosticStatus.ERROR, '; '.join(sorted(self._problems_logged))
        elif not executive.started:
            level, summary = DiagnosticStatus.WARN, 'waiting for a check-in of its own'
        elif not self.satellite_watch.alive:
            level, summary = DiagnosticStatus.WARN, 'the satellite is silent'
        else:
            level, summary = DiagnosticStatus.OK, 'in step with the satellite'
        values = {
            'session': executive.session,
            'satellite session': executive.anchor.satellite if executive.started else 'none',
            'commands issued': executive.next_sequence,
            'check-ins received': executive.received,
            'check-ins accepted': executive.checkins,
            'check-in lateness (commands)': executive.lateness,
            'dilatory ticks': executive.dilatory_ticks,
            'check-ins lost': executive.lost_checkins,
            'check-ins malformed': self.malformed_checkins,
            'commands lost (reported by the satellite)': executive.lost_commands,
            'satellites gone silent': self.satellite_watch.gone_silent,
            **{
                f'check-ins dropped: {reason}': count
                for reason, count in sorted(executive.dropped.items())
            },
            'policy source': self.cached.source,
            'error bound': f'{policy.error_bound:.3g}',
            'map': self.grid.name,
            'kappa': executive.identity.kappa,
            'discount': executive.identity.discount,
            'model fingerprint': f'{executive.identity.fingerprint:013x}',
        }
        self._diagnostics_pub.publish(topics.diagnostics_message(self, level, summary, values))


def main(args=None) -> int:
    return run(RoverPlanner, NODE_NAME, args)


if __name__ == '__main__':
    sys.exit(main())
