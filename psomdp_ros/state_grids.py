"""
Per-state vectors published twice: as an OccupancyGrid for RViz and as the vector itself.

The rover publishes its value map (U*, scaled to 0–100 on ``rover/value_map`` and as
``rover/values``) and its belief (probabilities as 0–100 on ``rover/belief`` and as
``rover/belief_probabilities``) this way; a :class:`StateGridPublisher` is one such pair.
"""

from __future__ import annotations

from typing import Callable, Mapping

import numpy as np
from psomdp_core.maps.gridworld import GridWorld
from psomdp_ros import conversions, topics
from rclpy.node import Node
from rclpy.publisher import Publisher

# A grid conversion of psomdp_ros.conversions: (grid, per-state values, frame_id, stamp).
GridConversion = Callable[..., object]


class StateGridPublisher:
    """
    Publishes a per-state vector on ``grid_publisher`` (through ``to_grid``) and as a vector.

    ``node`` stamps the grids with its clock; ``frame_id`` is their frame.
    """

    def __init__(
        self,
        node: Node,
        grid_publisher: Publisher,
        vector_publisher: Publisher,
        to_grid: GridConversion,
        frame_id: str,
    ) -> None:
        self._node = node
        self._grid_publisher = grid_publisher
        self._vector_publisher = vector_publisher
        self._to_grid = to_grid
        self._frame_id = frame_id

    def publish(self, grid: GridWorld, values: np.ndarray) -> None:
        """Publish ``values`` (one per state of ``grid``) as a grid and as a vector."""
        stamp = self._node.get_clock().now().to_msg()
        self._grid_publisher.publish(self._to_grid(grid, values, self._frame_id, stamp))
        self._vector_publisher.publish(conversions.state_vector_message(values))


def value_map_publisher(
    node: Node, publishers: Mapping[str, Publisher], frame_id: str
) -> StateGridPublisher:
    """Return the publisher of U* on rover/value_map (scaled to 0–100) and rover/values."""
    return StateGridPublisher(
        node,
        publishers[topics.VALUE_MAP],
        publishers[topics.VALUES],
        conversions.value_map,
        frame_id,
    )


def belief_publisher(
    node: Node, publishers: Mapping[str, Publisher], frame_id: str
) -> StateGridPublisher:
    """Return the publisher of the belief on rover/belief and rover/belief_probabilities."""
    return StateGridPublisher(
        node,
        publishers[topics.BELIEF],
        publishers[topics.BELIEF_PROBABILITIES],
        conversions.occupancy_grid,
        frame_id,
    )
