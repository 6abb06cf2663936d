"""
The world a node plans for while maps and goals arrive live.

A node starts from its map file's world (the *template*: noise, rewards, κ, γ, cell size,
start and goal). Every ``nav_msgs/OccupancyGrid`` received on its map topic and every
``goal_pose`` changes the *target* world, in the order they arrive: a map keeps the latest
goal point, a goal keeps the latest map. Both nodes receive the same messages in the same
order (reliable topics), so the rover and the satellite derive the same target worlds; the
rover solves the newest in the background
(:mod:`psomdp_core.execution.replanning`) and the satellite
switches its simulated world to a target when the rover asks for a check-in in it.
A map or goal that cannot be used (a goal in an obstacle or off the map, a start that the
map makes an obstacle, a cell size that is not whole pixels) raises UnusableTargetError naming
it and changes nothing.
"""

from __future__ import annotations

from collections import deque
from typing import Callable, Optional, Sequence, Tuple

from psomdp_core.execution.simulation import SimulatedWorld
from psomdp_core.maps.gridworld import GridWorld, NoFreeCellError
from psomdp_core.maps.occupancy import DEFAULT_FREE_THRESH, occupancy_grid_map, OccupancyMap
from psomdp_core.model import PSOMDP

RECENT_TARGETS = 8  # target worlds remembered for a peer that switches late


class UnusableTargetError(ValueError):
    """A live map or goal that gives no world to plan for; the message says why."""


class LiveWorld:
    """The latest target world from the template world and the maps and goals received."""

    def __init__(self, template: GridWorld, free_thresh: float = DEFAULT_FREE_THRESH) -> None:
        self.template = template
        self.free_thresh = free_thresh
        self.target = template
        self._goal: Optional[Tuple[float, float]] = None  # the latest goal point received
        self._recent = deque([template], maxlen=RECENT_TARGETS)

    def receive_map(
        self,
        data: Sequence[int],
        width: int,
        height: int,
        resolution: float,
        origin: Sequence[float],
    ) -> GridWorld:
        """
        Return the target world on this OccupancyGrid (fields as in the message).

        UnusableTargetError if it is unusable.
        """
        return self._retarget(
            lambda: self._on_occupancy(
                occupancy_grid_map(data, width, height, resolution, origin, self.free_thresh)
            )
        )

    def receive_goal(self, x: float, y: float) -> GridWorld:
        """
        Return the target world with its goal at the map-frame point (x, y).

        UnusableTargetError if unusable.
        """
        point = (float(x), float(y))
        world = self._retarget(lambda: self.target.with_goal(point))
        self._goal = point
        return world

    def matching(self, same: Callable[[PSOMDP], bool]) -> Optional[GridWorld]:
        """
        Return the most recent target world whose model satisfies ``same``.

        E.g. an identity.
        """
        return next((world for world in reversed(self._recent) if same(world.model)), None)

    def _on_occupancy(self, occupancy: OccupancyMap) -> GridWorld:
        goals = None if self._goal is None else [self._goal]
        start = self.template.position_of(self.template.start_state)
        return self.template.with_map(occupancy, start=start, goals=goals)

    def _retarget(self, build: Callable[[], GridWorld]) -> GridWorld:
        try:
            self.target = build()
        except ValueError as error:  # the map and goal checks name the unusable value
            raise UnusableTargetError(str(error)) from None
        self._recent.append(self.target)
        return self.target


def switched_world(
    simulated: SimulatedWorld, current: GridWorld, target: GridWorld
) -> Tuple[SimulatedWorld, bool]:
    """
    Return the satellite's simulated world moved onto ``target``, and whether the rover stayed.

    The rover stays where it is (the ``target`` cell holding its cell centre in ``current``),
    or, when that is no free cell of ``target``, starts again at ``target``'s start. The switch
    starts a new episode there; later episodes start at ``target``'s start, with the same
    random generator, tick limit and episode count.
    """
    moved = SimulatedWorld(
        target.model,
        target.start_state,
        target.goal_states,
        simulated.rng,
        max_ticks=simulated.max_ticks,
        episodes=simulated.episodes,
    )
    try:
        moved.state = target.state_at_position(*current.position_of(simulated.state))
    except NoFreeCellError:
        return moved, False
    return moved, True
