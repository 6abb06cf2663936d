"""
A node's parameter changes: checked as at declaration, then handed over with the map they load.

``ros2 param set`` prints a refusal's reason. A change of a map parameter (map file, κ, γ …)
of a configured node loads the map as part of the check, so a map that does not load refuses
the change; the loaded map comes with the applied values (:class:`AppliedChange`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict, List, Optional

from psomdp_core.maps.gridworld import GridWorld
from psomdp_ros.map_loading import changed_map, MAP_PARAMETERS
from psomdp_ros.parameters import checked_value, StartupError
from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter


@dataclass(frozen=True)
class AppliedChange:
    """The new values by name; ``grid``: the map they load (None if no map parameter changed)."""

    values: Dict[str, object]
    grid: Optional[GridWorld] = None

    @property
    def reason(self) -> str:
        """Return why the map switches: the map parameters changed (e.g. 'parameters kappa')."""
        return 'parameters ' + ', '.join(sorted(set(self.values) & set(MAP_PARAMETERS)))


class ParameterChanges:
    """
    The parameter changes of ``node``; ``configured()`` says whether a new map loads now.

    ``check_map(grid)`` raises StartupError if the node cannot take a changed map ``grid``
    with its other parameters (the rover's checkin_grace against a new schedule), as its
    configure would.
    """

    def __init__(
        self,
        node: Node,
        configured: Callable[[], bool],
        check_map: Callable[[GridWorld], None],
    ) -> None:
        self._node = node
        self._configured = configured
        self._check_map = check_map
        self._changed_grid: Optional[GridWorld] = None

    def check(self, parameters: List[Parameter]) -> SetParametersResult:
        """Accept ``parameters`` if each is valid (and a changed map loads), else say why not."""
        try:
            for parameter in parameters:
                if parameter.type_ == Parameter.Type.NOT_SET:
                    # rclpy undeclares a dynamically typed parameter set to NOT_SET: one request
                    # from any peer disabled discount, tick_period and the like for good.
                    raise StartupError(
                        f'parameter {parameter.name}: cannot be unset at run time'
                    )
                checked_value(self._node, parameter)
            if self._configured():  # unconfigured, configure checks the map
                self._changed_grid = changed_map(self._node, parameters)
                if self._changed_grid is not None:
                    self._check_map(self._changed_grid)
        except StartupError as error:
            return SetParametersResult(successful=False, reason=str(error))
        return SetParametersResult(successful=True)

    def applied(self, parameters: List[Parameter]) -> AppliedChange:
        """Return the values of the accepted ``parameters`` and the map their check loaded."""
        values = {parameter.name: checked_value(self._node, parameter) for parameter in parameters}
        grid, self._changed_grid = self._changed_grid, None
        return AppliedChange(values, grid)
