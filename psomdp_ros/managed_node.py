"""
What both nodes share: the lifecycle (rclpy.lifecycle), their common parameters, /diagnostics.

A node declares its parameters in its constructor and does its work in four steps, which the
transitions call (nav2_lifecycle_manager drives them through ``change_state``):

========================  ==================================================================
transition                what the node does
========================  ==================================================================
configure                 ``configure()``: load the map, load or solve the policy, create
                          publishers and subscriptions. A StartupError is logged as one
                          error line and returns FAILURE: the node stays unconfigured, with
                          nothing made (any other exception is logged with its traceback
                          and lets go of what was made too).
activate                  ``activate()``: start ticking or serving; publish latched topics.
deactivate                ``deactivate()``: stop ticking or serving, keep every state.
cleanup, shutdown         ``release()``: let go of what configure made.
========================  ==================================================================

With the parameter ``autostart`` (default true) the constructor configures and activates the
node, as ``ros2 run`` and ``make demo`` expect; a configure that fails there raises
:class:`ConfigureFailed` (already logged). A constructor that raises (that, a bad parameter,
a signal during the start-up solve) destroys the node first, so nothing it made is left to the
garbage collector. Every entity made while configuring is handed to the node's
:class:`psomdp_ros.node_entities.NodeEntities`, so that cleanup destroys it.

Parameters that may change at run time (not read-only) are checked as at declaration — a
refusal's reason is what ``ros2 param set`` prints
(:class:`psomdp_ros.parameter_changes.ParameterChanges`) — and then take effect: the peer lease and
the reporting settings here, a new map, κ or γ through ``switch_map`` (after it loaded), the
node's own ones through ``apply_changes``. /diagnostics is published in every configured
state, with the lifecycle state among its values. Every subscription callback runs under the
node's :class:`psomdp_ros.message_guard.MessageGuard` (a message that makes it raise is one
throttled warning and a count, never a crash).
"""

from __future__ import annotations

from contextlib import ExitStack
import traceback
from typing import Callable, Dict, List, Optional, Tuple

from psomdp_core.execution.status import lifecycle_status, Status
from psomdp_core.maps.gridworld import GridWorld
from psomdp_core.maps.live_world import LiveWorld
from psomdp_ros import topics
from psomdp_ros.diagnostics_publisher import DiagnosticsPublisher
from psomdp_ros.live_map_input import declare_live_map, LiveMapInput
from psomdp_ros.liveliness import LeasedSubscription
from psomdp_ros.log_lines import NodeLog
from psomdp_ros.map_loading import declare_map_parameters
from psomdp_ros.message_guard import MessageGuard
from psomdp_ros.node_entities import NodeEntities
from psomdp_ros.parameter_changes import AppliedChange, ParameterChanges
from psomdp_ros.parameters import (
    declare_autostart,
    declare_frame_id,
    declare_peer_timeout,
    declare_reporting,
    StartupError,
)
from psomdp_ros.protocol_reader import ProtocolReader
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.time_source import CLOCK_TOPIC

# The shared parameters that take effect at once: set on the node as they change.
LIVE_SETTINGS = ('peer_timeout', 'log_throttle', 'diagnostics_period')


class ConfigureFailed(StartupError):
    """The start-up configure failed; its one error line (the message) has been logged."""


class ManagedNode(LifecycleNode):
    """
    A LifecycleNode with the parameters, diagnostics and peer watch both psomdp nodes have.

    Its subclass implements declare_own, configure, activate, deactivate, release,
    ``diagnostics`` and ``switch_map``; ``peer`` names the other node (in parameter
    descriptions). What configure makes goes to ``entities``
    (:class:`psomdp_ros.node_entities.NodeEntities`); what the node logs of its events goes
    through ``node_log`` (:class:`psomdp_ros.log_lines.NodeLog`).
    """

    IDLE = 'inactive'  # what an inactive node does not do, in its WARN status

    def __init__(self, node_name: str, peer: str, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self._refuse_unavailable_transitions()
        self.entities = NodeEntities(self)
        with ExitStack() as on_failure:  # a constructor that raises destroys the node
            on_failure.callback(self.destroy_node)
            self.autostart = declare_autostart(self)
            declare_map_parameters(self)
            self.frame_id = declare_frame_id(self)
            self.peer_timeout = declare_peer_timeout(self, peer)
            self.log_throttle, self.diagnostics_period = declare_reporting(self)
            self.map_topic, self.free_thresh = declare_live_map(self)
            self.guard = MessageGuard(self.get_logger().warning)
            self._guard_clock()
            self.node_log = NodeLog(self.get_logger(), lambda: self.log_throttle)
            self.active = self.configured = False
            self.reader = ProtocolReader(self.node_log, lambda: self.active)
            self._live_map: Optional[LiveMapInput] = None
            self._peer: Optional[LeasedSubscription] = None
            self._changes = ParameterChanges(self, lambda: self.configured, self.check_map)
            self._configure_error = ''
            self._diagnostics: Optional[DiagnosticsPublisher] = None
            self.declare_own()
            self._start()
            on_failure.pop_all()

    def _start(self) -> None:
        """Accept parameter changes, then configure and activate if ``autostart``."""
        self.add_on_set_parameters_callback(self._changes.check)
        self.add_post_set_parameters_callback(self._apply_parameters)
        if not self.autostart:
            return
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise ConfigureFailed(self._configure_error)
        self.trigger_activate()

    def _guard_clock(self) -> None:
        """
        Run rclpy's own /clock callback (use_sim_time) under the guard, now and when resubscribed.

        rclpy raised ValueError out of the spin for a /clock message with negative seconds, which
        ended the node; it is refused like any message a callback cannot take, and the clock
        keeps its last time.
        """
        time_source = self._time_source
        time_source.clock_callback = self.guard.wrap(CLOCK_TOPIC, time_source.clock_callback)
        if time_source._clock_sub is not None:  # use_sim_time given at start-up
            time_source._clock_sub.callback = time_source.clock_callback

    def _refuse_unavailable_transitions(self) -> None:
        """
        Answer ``change_state`` for a transition by id not available now with success false.

        Jazzy's rclpy lets such a request raise RCLError out of the executor's spin, which
        ended the node (``ros2 lifecycle set`` of activate while unconfigured;
        ros2/rclpy#1209, mended upstream by ros2/rclpy#1319): it is refused here with one
        error line, as rclcpp's nodes refuse it, and the node stays where it is. A request
        by label is checked by rclpy itself.
        """
        service = self._service_change_state
        change_state = service.callback

        def guarded(request, response):
            transition = request.transition
            available = {entry[0]: entry[1] for entry in self._state_machine.available_transitions}
            if not transition.label and transition.id not in available:
                offered = ', '.join(f'{label} ({key})' for key, label in available.items())
                self.get_logger().error(
                    f'refused transition {transition.id}: not available from state '
                    f'{self.lifecycle_state} (available: {offered or "none"})'
                )
                response.success = False
                return response
            return change_state(request, response)

        service.callback = guarded

    @property
    def lifecycle_state(self) -> str:
        """Return the label of the current lifecycle state (e.g. 'active')."""
        return self._state_machine.current_state[1]

    def make_live_map(
        self, grid: GridWorld, on_target: Callable[[GridWorld, str], None]
    ) -> LiveMapInput:
        """Return the live map input over ``grid``'s target worlds (closed by cleanup)."""
        targets = LiveWorld(grid, self.free_thresh)
        self._live_map = self.entities.made(
            LiveMapInput(
                self, targets, self.map_topic, self.frame_id, on_target, self.guard, self.node_log
            )
        )
        return self._live_map

    def subscribe(self, topic: str, callback: Callable) -> None:
        """Subscribe to ``topic`` (its type and QoS) under the guard; destroyed by cleanup."""
        guarded = self.guard.wrap(topic, callback)
        self.entities.made(topics.subscription(self, topic, guarded))

    def subscribe_peer(self, topic: str, callback: Callable, **event_callbacks) -> None:
        """Subscribe to the peer's ``topic``, its lease ``peer_timeout`` (renewed on a change)."""
        guarded = self.guard.wrap(topic, callback)
        self._peer = LeasedSubscription(self, self.entities, topic, guarded, event_callbacks)
        self._peer.renew(self.peer_timeout)

    def diagnose(self) -> None:
        """Publish the node's status on /diagnostics (WARN while inactive, unless ERROR)."""
        status, values = self.diagnostics()
        values.update(self._live_map.refused_counts() if self._live_map is not None else {})
        values.update(self.guard.diagnostic_values())
        status = lifecycle_status(status, self.active, self.lifecycle_state, self.IDLE)
        values['lifecycle state'] = self.lifecycle_state
        self._diagnostics.publish(status, values)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._diagnostics = DiagnosticsPublisher(self, self.entities)
        try:
            self.configure()
        except StartupError as error:
            self._configure_error = str(error)
            self.get_logger().error(self._configure_error)
            self._release_all()
            return TransitionCallbackReturn.FAILURE
        except Exception:  # noqa: B902 rclpy makes it an ERROR transition without a word
            self._configure_error = f'configure failed:\n{traceback.format_exc()}'
            self.get_logger().error(self._configure_error)
            self._release_all()
            raise
        self.configured = True
        self._diagnostics.every(self.diagnostics_period, self.diagnose)
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)  # enables the lifecycle publishers first
        self.active = True
        self.activate()
        self.diagnose()
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.deactivate()
        result = super().on_deactivate(state)
        self.diagnose()
        return result

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release_all()
        return super().on_cleanup(state)

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._release_all()
        return super().on_shutdown(state)

    def destroy_node(self) -> None:
        """
        Let go of what configure made, destroy the node, then its lifecycle state machine.

        rclpy's LifecycleNode leaves the state machine, which holds the rcl node (and, for the
        context's last node, the DDS participant), to the garbage collector.
        """
        self._release_all()
        super().destroy_node()
        self._state_machine.destroy_when_not_in_use()

    def _release_all(self) -> None:
        self.active = self.configured = False
        # The entities first: the live map's worker, stopped, calls back no runtime released.
        self.entities.release_all()
        self.release()
        self._live_map = self._peer = self._diagnostics = None

    def _apply_parameters(self, parameters: List[Parameter]) -> None:
        change = self._changes.applied(parameters)
        for name in LIVE_SETTINGS:
            setattr(self, name, change.values.get(name, getattr(self, name)))
        self.apply_changes(change.values)
        if not self.configured:
            return
        if 'peer_timeout' in change.values:
            self._peer.renew(self.peer_timeout)
        if 'diagnostics_period' in change.values:
            self._diagnostics.every(self.diagnostics_period, self.diagnose)
        if change.grid is not None:
            self.switch_map(self._changed_targets(change), change.reason)

    def _changed_targets(self, change: AppliedChange) -> LiveWorld:
        """
        Return the target worlds after a parameter change that loaded a map.

        A new κ, γ or schedule, or the same map file again (``ros2 param load``), keeps the
        live map and goal received, which both nodes apply again alike; a map file of other
        cells starts over (:meth:`~psomdp_core.maps.live_world.LiveWorld.rebased`).
        """
        return self._live_map.targets.rebased(change.grid)

    def declare_own(self) -> None:
        """Declare the node's own parameters (after the shared ones, before the start-up)."""
        raise NotImplementedError

    def configure(self) -> None:
        """Check the parameters and make everything; StartupError with one line if it cannot."""
        raise NotImplementedError

    def activate(self) -> None:
        """Start acting (ticking, serving) and publish the latched topics."""
        raise NotImplementedError

    def deactivate(self) -> None:
        """Stop acting; keep every state."""
        raise NotImplementedError

    def release(self) -> None:
        """Let go of what configure made besides its entities (e.g. a solver thread)."""
        raise NotImplementedError

    def diagnostics(self) -> Tuple[Status, Dict[str, object]]:
        """Return the node's status and its values for /diagnostics."""
        raise NotImplementedError

    def check_map(self, grid: GridWorld) -> None:
        """Raise StartupError if a parameter change's map ``grid`` does not suit the node."""

    def switch_map(self, targets: LiveWorld, reason: str) -> None:
        """Take a new map, κ or γ (a parameter change): the target worlds ``targets``."""
        raise NotImplementedError

    def apply_changes(self, values: Dict[str, object]) -> None:
        """Put the node's own changed parameters (by name, new values) in effect."""
