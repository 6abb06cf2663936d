"""
The lifecycle both nodes share: managed nodes (rclpy.lifecycle) that also start on their own.

A node declares its parameters in its constructor and does its work in four steps, which the
transitions call (nav2_lifecycle_manager drives them through ``change_state``):

========================  ==================================================================
transition                what the node does
========================  ==================================================================
configure                 ``configure()``: check the parameters, load the map, load or solve
                          the policy, create publishers, subscriptions and the diagnostics
                          timer. A StartupError is logged as one error line and returns
                          FAILURE: the node stays unconfigured, with nothing made.
activate                  ``activate()``: start ticking or serving; publish latched topics.
deactivate                ``deactivate()``: stop ticking or serving, keep every state.
cleanup, shutdown         ``release()``: destroy what configure made.
========================  ==================================================================

With the parameter ``autostart`` (default true) the constructor configures and activates the
node, as ``ros2 run`` and ``make demo`` expect; a configure that fails there raises
:class:`ConfigureFailed` (already logged). Every entity made while configuring is handed to
:meth:`ManagedNode.made` so that ``release`` destroys it.

Parameters that may change at run time (not read-only) are checked as at declaration and by
``check_changes`` — a refusal's reason is what ``ros2 param set`` prints — and then put in
effect by ``apply_changes``.
"""

from __future__ import annotations

import traceback
from typing import Dict, List, Optional, TypeVar

from psomdp_ros.parameters import checked_value, declare, StartupError
from rcl_interfaces.msg import SetParametersResult
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn
from rclpy.parameter import Parameter
from rclpy.publisher import Publisher
from rclpy.subscription import Subscription
from rclpy.timer import Timer

Entity = TypeVar('Entity')


class ConfigureFailed(StartupError):
    """The start-up configure failed; its one error line (the message) has been logged."""


class ManagedNode(LifecycleNode):
    """A LifecycleNode whose subclass implements configure, activate, deactivate and release."""

    def __init__(self, node_name: str, **kwargs) -> None:
        super().__init__(node_name, **kwargs)
        self.autostart = declare(
            self,
            'autostart',
            True,
            'Configure and activate at start-up (false: wait for a lifecycle manager)',
        )
        self.active = False
        self._made: List[object] = []
        self._configure_error = ''

    def start(self) -> None:
        """Configure and activate now if ``autostart``; call at the end of the constructor."""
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
        """Return ``entity`` (a publisher, subscription or timer), destroyed by ``release``."""
        self._made.append(entity)
        return entity

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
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
        return super().on_configure(state)

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        result = super().on_activate(state)  # enables the lifecycle publishers first
        self.active = True
        self.activate()
        return result

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.deactivate()
        return super().on_deactivate(state)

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

    def replaced(self, old: Optional[object], new: Optional[Entity]) -> Optional[Entity]:
        """Destroy ``old`` (made here, or None); return ``new`` (or None), destroyed by release."""
        if old is not None:
            self._made.remove(old)
            self._destroy(old)
        return None if new is None else self.made(new)

    def _release_all(self) -> None:
        self.release()
        for entity in reversed(self._made):
            self._destroy(entity)
        self._made.clear()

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
            self.check_changes(parameters)
        except StartupError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: List[Parameter]) -> None:
        values = {parameter.name: checked_value(self, parameter) for parameter in parameters}
        self.apply_changes(values)

    def accept_changes(self) -> None:
        """Check and apply parameter changes from now on (call after the last declaration)."""
        self.add_on_set_parameters_callback(self._check_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

    def check_changes(self, parameters: List[Parameter]) -> None:
        """Refuse a change of ``parameters`` with StartupError naming why (the reason shown)."""

    def apply_changes(self, values: Dict[str, object]) -> None:
        """Put the new values of the changed parameters in effect."""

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
