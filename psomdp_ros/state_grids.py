"""
Per-state vectors published twice: as an OccupancyGrid for RViz and as the vector itself.

The rover publishes its value map (U* scaled to 0–100 on ``rover/value_map``, and
``rover/values``) and its belief (probabilities as 0–100 on ``rover/belief``, and
``rover/belief_probabilities``) this way: :data:`VALUE_MAP` and :data:`BELIEF` name each
pair's topics and grid conversion, a :class:`StateGridPublisher` publishes one pair.
"""

from __future__ import annotations

from typing import Callable, Mapping, NamedTuple

import numpy as np
from psomdp_core.maps.gridworld import GridWorld
from psomdp_ros import conversions, topics
from rclpy.node import Node
from rclpy.publisher import Publisher


class StateGrid(NamedTuple):
    """The grid topic, the vector topic and the grid conversion of one per-state vector."""

    grid_topic: str
    vector_topic: str
    to_grid: Callable[..., object]  # (grid, per-state values, frame_id, stamp) -> OccupancyGrid


VALUE_MAP = StateGrid(topics.VALUE_MAP, topics.VALUES, conversions.value_map)
BELIEF = StateGrid(topics.BELIEF, topics.BELIEF_PROBABILITIES, conversions.occupancy_grid)


class StateGridPublisher:
    """
    Publishes a per-state vector as ``state_grid`` says, on ``publishers`` (by topic).

    ``node`` stamps the grids with its clock; ``frame_id`` is their frame.
    """

    def __init__(
        self,
        node: Node,
        publishers: Mapping[str, Publisher],
        state_grid: StateGrid,
        frame_id: str,
    ) -> None:
        self._node = node
        self._grid_publisher = publishers[state_grid.grid_topic]
        self._vector_publisher = publishers[state_grid.vector_topic]
        self._to_grid = state_grid.to_grid
        self._frame_id = frame_id

    def publish(self, grid: GridWorld, values: np.ndarray) -> None:
        """Publish ``values`` (one per state of ``grid``) as a grid and as a vector."""
        stamp = self._node.get_clock().now().to_msg()
        self._grid_publisher.publish(self._to_grid(grid, values, self._frame_id, stamp))
        self._vector_publisher.publish(conversions.state_vector_message(values))
