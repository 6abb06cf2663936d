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
                          nothing made.
activate                  ``activate()``: start ticking or serving; publish latched topics.
deactivate                ``deactivate()``: stop ticking or serving, keep every state.
cleanup, shutdown         ``release()``: let go of what configure made.
========================  ==================================================================

With the parameter ``autostart`` (default true) the constructor configures and activates the
node, as ``ros2 run`` and ``make demo`` expect; a configure that fails there raises
:class:`ConfigureFailed` (already logged). Every entity made while configuring is handed to
:meth:`ManagedNode.made`, so that cleanup destroys it.

Parameters that may change at run time (not read-only) are checked as at declaration — a
refusal's reason is what ``ros2 param set`` prints — and then take effect: the peer lease and
the reporting settings here, a new map, κ or γ through ``switch_map`` (after it loaded), the
node's own ones through ``apply_changes``. /diagnostics is published in every configured
state, with the lifecycle state among its values. Every subscription callback runs under the
node's :class:`psomdp_ros.message_guard.MessageGuard` (a message that makes it raise is one
throttled warning and a count, never a crash).
"""

from __future__ import annotations

import traceback
from typing import Callable, Dict, List, Optional, Tuple, TypeVar

from psomdp_core.execution.checkin_protocol import MalformedMessageError
from psomdp_core.execution.status import Level, Status
from psomdp_core.maps.gridworld import GridWorld
from psomdp_core.maps.live_world import LiveWorld
from psomdp_ros import conversions, topics
from psomdp_ros.live_map_input import declare_live_map, LiveMapInput
from psomdp_ros.liveliness import steady_timer, watched
from psomdp_ros.log_lines import NodeLog
from psomdp_ros.map_loading import changed_map, declare_map_parameters, MAP_PARAMETERS
from psomdp_ros.message_guard import MessageGuard
from psomdp_ros.parameters import (
    checked_value,
    declare,
    declare_frame_id,
    declare_peer_timeout,
    declare_reporting,
    StartupError,
)
from rcl_interfaces.msg import SetParametersResult
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription
from rclpy.timer import Timer

Entity = TypeVar('Entity')


class ConfigureFailed(StartupError):
    """The start-up configure failed; its one error line (the message) has been logged."""


class ManagedNode(LifecycleNode):
    """
    A LifecycleNode with the parameters, diagnostics and peer watch both psomdp nodes have.

    Its subclass implements configure, activate, deactivate, release, ``diagnostics`` and
    ``switch_map``; ``peer`` names the other node (in parameter descriptions).
    """

    IDLE = 'inactive'  # what an inactive node does not do, in its WARN status

    def __init__(self, node_name: str, peer: str, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self.autostart = declare(
            self,
            'autostart',
            True,
            'Configure and activate at start-up (false: wait for a lifecycle manager)',
        )
        declare_map_parameters(self)
        self.frame_id = declare_frame_id(self)
        self.peer_timeout = declare_peer_timeout(self, peer)
        self.log_throttle, self.diagnostics_period = declare_reporting(self)
        self.map_topic, self.free_thresh = declare_live_map(self)
        self.guard = MessageGuard(self.get_logger().warning)
        self.node_log = NodeLog(self.get_logger(), lambda: self.log_throttle)
        self.active = False
        self.configured = False
        self.malformed_messages = 0
        self._live_map: Optional[LiveMapInput] = None
        self._made: List[object] = []
        self._configure_error = ''
        self._changed_grid: Optional[GridWorld] = None
        self._peer: Optional[Tuple[str, Callable, dict]] = None
        self._peer_subscription = self._diagnostics_timer = None

    def start(self) -> None:
        """Accept parameter changes, then configure and activate if ``autostart``."""
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)
        if not self.autostart:
            return
        if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
            raise ConfigureFailed(self._configure_error)
        self.trigger_activate()

    @property
    def lifecycle_state(self) -> str:
        """Return the label of the current lifecycle state (e.g. 'active')."""
        return self._state_machine.current_state[1]

    def made(self, entity: Entity) -> Entity:
        """Return ``entity`` (a publisher, subscription or timer), destroyed by cleanup."""
        self._made.append(entity)
        return entity

    def replaced(self, old: Optional[object], new: Optional[Entity]) -> Optional[Entity]:
        """Destroy ``old`` (made here, or None); return ``new`` (or None), destroyed by cleanup."""
        if old is not None:
            self._made.remove(old)
            self._destroy(old)
        return None if new is None else self.made(new)

    def make_live_map(
        self, grid: GridWorld, on_target: Callable[[GridWorld, str], None]
    ) -> LiveMapInput:
        """Return the live map input over ``grid``'s target worlds (closed by cleanup)."""
        targets = LiveWorld(grid, self.free_thresh)
        self._live_map = LiveMapInput(
            self, targets, self.map_topic, self.frame_id, on_target, self.guard
        )
        for subscription in self._live_map.subscriptions:
            self.made(subscription)
        return self._live_map

    def subscribe(self, topic: str, callback: Callable) -> None:
        """Subscribe to ``topic`` (its type and QoS) under the guard; destroyed by cleanup."""
        self.made(topics.subscription(self, topic, self.guard.wrap(topic, callback)))

    def subscribe_peer(self, topic: str, callback: Callable, **event_callbacks) -> None:
        """Subscribe to the peer's ``topic``, its lease ``peer_timeout`` (renewed on a change)."""
        self._peer = (topic, callback, event_callbacks)
        self._subscribe_peer()

    def _subscribe_peer(self) -> None:
        topic, callback, event_callbacks = self._peer
        subscription = topics.subscription(
            self,
            topic,
            self.guard.wrap(topic, callback),
            watched(topic, self.peer_timeout),
            event_callbacks=SubscriptionEventCallbacks(**event_callbacks),
        )
        self._peer_subscription = self.replaced(self._peer_subscription, subscription)

    def ignore_malformed(self, what: str, error: MalformedMessageError) -> None:
        """Count and warn of (throttled) a message that cannot be read."""
        self.malformed_messages += 1
        self.get_logger().warning(
            f'ignoring a malformed {what}: {error}', throttle_duration_sec=self.log_throttle
        )

    def diagnose(self) -> None:
        """Publish the node's status on /diagnostics (WARN while inactive, unless ERROR)."""
        status, values = self.diagnostics()
        values.update(self._live_map.refused_counts() if self._live_map is not None else {})
        values.update(self.guard.diagnostic_values())
        if not self.active and status.level != Level.ERROR:
            status = Status(Level.WARN, f'{self.lifecycle_state}: {self.IDLE}')
        values['lifecycle state'] = self.lifecycle_state
        self._diagnostics_pub.publish(conversions.diagnostics_message(self, status, values))

    def _restart_diagnostics(self) -> None:
        timer = steady_timer(self, self.diagnostics_period, self.diagnose)
        self._diagnostics_timer = self.replaced(self._diagnostics_timer, timer)

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._diagnostics_pub = self.made(topics.publisher(self, topics.DIAGNOSTICS))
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
            raise
        self.configured = True
        self._restart_diagnostics()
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
        self.active = False
        self._release_all()
        return super().on_shutdown(state)

    def destroy_node(self) -> None:
        self.active = False
        self._release_all()
        super().destroy_node()

    def _release_all(self) -> None:
        self.release()
        if self._live_map is not None:
            self._live_map.close()
            self._live_map = None
        self.configured = False
        for entity in reversed(self._made):
            self._destroy(entity)
        self._made.clear()
        self._peer_subscription = self._diagnostics_timer = None

    def _destroy(self, entity: object) -> None:
        if isinstance(entity, Timer):
            self.destroy_timer(entity)
        elif isinstance(entity, Subscription):
            self.destroy_subscription(entity)
        elif isinstance(entity, Publisher):
            self.destroy_lifecycle_publisher(entity)

    def _check_parameters(self, parameters: List[Parameter]) -> SetParametersResult:
        try:
            for parameter in parameters:
                checked_value(self, parameter)
            if self.configured:  # unconfigured, configure checks the map
                self._changed_grid = changed_map(self, parameters)
        except StartupError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: List[Parameter]) -> None:
        values = {parameter.name: checked_value(self, parameter) for parameter in parameters}
        for name in ('peer_timeout', 'log_throttle', 'diagnostics_period'):
            setattr(self, name, values.get(name, getattr(self, name)))
        self.apply_changes(values)
        if not self.configured:
            return
        if 'peer_timeout' in values:
            self._subscribe_peer()
        if 'diagnostics_period' in values:
            self._restart_diagnostics()
        if self._changed_grid is not None:
            grid, self._changed_grid = self._changed_grid, None
            changed = ', '.join(sorted(set(values) & set(MAP_PARAMETERS)))
            self.switch_map(grid, f'parameters {changed}')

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

    def switch_map(self, grid: GridWorld, reason: str) -> None:
        """Take a new map, κ or γ (a parameter change) that loaded as ``grid``."""
        raise NotImplementedError

    def apply_changes(self, values: Dict[str, object]) -> None:
        """Put the node's own changed parameters (by name, new values) in effect."""
