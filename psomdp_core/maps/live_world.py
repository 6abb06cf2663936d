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

A node applies them off its executor thread (:class:`LiveInputs`): its subscription
callback only hands a message over, and a worker thread converts it and builds the world,
in arrival order, so a large grid (a million pixels takes seconds to build into a world)
never holds up the node's ticks.
"""

from __future__ import annotations

from collections import Counter, deque
from contextlib import suppress
import threading
from typing import Callable, Deque, Optional, Sequence, Tuple

from psomdp_core.execution.simulation import SimulatedWorld
from psomdp_core.maps.gridworld import GridWorld, NoFreeCellError
from psomdp_core.maps.occupancy import DEFAULT_FREE_THRESH, occupancy_grid_map, OccupancyMap

RECENT_TARGETS = 8  # target worlds remembered for a peer that switches late
MAX_PENDING_INPUTS = 16
"""The most changes of one kind (maps: each holds its grid) that wait for the worker; the goals
may be ``GOAL_PENDING_FACTOR`` times as many (a point each)."""
GOAL_PENDING_FACTOR = 256


class UnusableTargetError(ValueError):
    """Raised for a live map or goal that gives no world to plan for; the message says why."""


class LiveWorld:
    """The latest target world from the template world and the maps and goals received."""

    def __init__(self, template: GridWorld, free_thresh: float = DEFAULT_FREE_THRESH) -> None:
        self.template = template
        self.free_thresh = free_thresh
        self.target = template
        self._goal: Optional[Tuple[float, float]] = None  # the latest goal point received
        self._occupancy: Optional[OccupancyMap] = None  # the latest map received
        self._recent = deque([template], maxlen=RECENT_TARGETS)
        self._lock = threading.Lock()  # matching() may run beside a worker that retargets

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

        Raise UnusableTargetError when the map gives no usable world.
        """
        try:
            occupancy = occupancy_grid_map(
                data, width, height, resolution, origin, self.free_thresh
            )
        except ValueError as error:  # the grid's checks name the unusable value
            raise UnusableTargetError(str(error)) from None
        return self._take_map(occupancy)

    def receive_goal(self, x: float, y: float) -> GridWorld:
        """
        Return the target world with its goal at the map-frame point (x, y).

        Raise UnusableTargetError when the point gives no usable world.
        """
        point = (float(x), float(y))
        world = self._retarget(lambda: self.target.with_goal(point))
        self._goal = point
        return world

    def rebased(self, template: GridWorld) -> 'LiveWorld':
        """
        Return the live world of ``template`` with the latest map and goal received taken again.

        ``template`` is the map file's world after a change of κ, γ or the schedule, or the same
        map file again: those changes dropped the live map and goal for the file's, which a
        latched map never sent again. A template of other cells (another map file) starts
        over from itself, and a map or goal that gives no usable world on ``template`` is
        dropped.
        """
        live = LiveWorld(template, self.free_thresh)
        if template.placement() != self.template.placement():
            return live
        live._goal = self._goal  # the map is built around the live goal, as it was received
        if self._occupancy is not None:
            with suppress(UnusableTargetError):
                live._take_map(self._occupancy)
                return live
        live._goal = None
        if self._goal is not None:
            with suppress(UnusableTargetError):
                live.receive_goal(*self._goal)
        return live

    def matching(self, same: Callable[[GridWorld], bool]) -> Optional[GridWorld]:
        """
        Return the most recent target world that satisfies ``same``, or None.

        ``same`` is, e.g., a check of the world against the identity a peer announced.
        """
        with self._lock:
            recent = list(self._recent)
        return next((world for world in reversed(recent) if same(world)), None)

    def _take_map(self, occupancy: OccupancyMap) -> GridWorld:
        world = self._retarget(lambda: self._on_occupancy(occupancy))
        self._occupancy = occupancy
        return world

    def _on_occupancy(self, occupancy: OccupancyMap) -> GridWorld:
        goals = None if self._goal is None else [self._goal]
        start = self.template.position_of(self.template.start_state)
        return self.template.with_map(occupancy, start=start, goals=goals)

    def _retarget(self, build: Callable[[], GridWorld]) -> GridWorld:
        try:
            target = build()
        except ValueError as error:  # the map and goal checks name the unusable value
            raise UnusableTargetError(str(error)) from None
        with self._lock:
            self.target = target
            self._recent.append(target)
        return target


Change = Callable[[LiveWorld], GridWorld]


class LiveInputs:
    """
    Maps and goals applied to a :class:`LiveWorld` in arrival order, on a worker thread.

    :meth:`submit` only queues a change (e.g. ``lambda live: live.receive_goal(x, y)``) and returns
    at once. The worker runs each change: the world it returns goes to
    ``on_target(world, what)``; anything it raises — a ValueError naming the bad value, or
    whatever else a hostile message makes the conversion raise — goes to
    ``on_refused(kind, what, error)`` and changes nothing. Both run on the worker thread (a refusal
    made before a change runs, by :meth:`refuse` or a full queue, on the caller's).
    ``refused`` counts the refusals per kind (as :meth:`submit` names it).

    Every change is applied, one by one in order, so the two nodes, which receive the same
    messages, go through the same target worlds. At most :data:`MAX_PENDING_INPUTS` maps
    wait (each holds its grid), and ``GOAL_PENDING_FACTOR`` times as many goals (a point
    each): one more is refused at once. (With 16 for both, each node's queue refused another
    part of a 400-goal burst, and the pair split for good.) The worker is a daemon thread.
    """

    def __init__(
        self,
        live: LiveWorld,
        on_target: Callable[[GridWorld, str], None],
        on_refused: Callable[[str, str, Exception], None],
    ) -> None:
        self.live = live
        self.refused: Counter = Counter()
        self._on_target, self._on_refused = on_target, on_refused
        self._condition = threading.Condition()
        self._queue: Deque[Tuple[str, Change, str]] = deque()
        self._waiting: Counter = Counter()  # the queued changes per kind
        self._running = False
        self._closed = False
        self._thread = threading.Thread(target=self._work, name='psomdp-live-world', daemon=True)
        self._thread.start()

    def submit(self, kind: str, change: Change, what: str) -> None:
        """Queue ``change`` of ``kind`` (e.g. ``'map'``), described by ``what`` in messages."""
        limit = MAX_PENDING_INPUTS * (GOAL_PENDING_FACTOR if kind == 'goal' else 1)
        with self._condition:
            if self._closed:
                return
            if self._waiting[kind] < limit:
                self._waiting[kind] += 1
                self._queue.append((kind, change, what))
                self._condition.notify_all()
                return
        self.refuse(kind, what, ValueError(f'{limit} {kind}s wait already'))

    @property
    def waiting(self) -> int:
        """Return how many submitted changes wait for the worker (the running one not counted)."""
        with self._condition:
            return len(self._queue)

    @property
    def pending(self) -> bool:
        """Return whether a submitted change has not been applied (or refused) yet."""
        with self._condition:
            return bool(self._queue) or self._running

    def wait(self, timeout: float) -> bool:
        """Wait until nothing is pending or ``timeout`` seconds pass; return whether nothing is."""
        with self._condition:
            return self._condition.wait_for(
                lambda: not (self._queue or self._running) or self._closed, timeout
            ) and not (self._queue or self._running)

    def close(self) -> None:
        """
        Drop the waiting changes and stop after the running one, whose world is dropped.

        Once it returns, ``on_target`` is not called again (a world built after it is not
        handed over: a goal that raced a node's cleanup called back the runtime released).
        """
        with self._condition:
            self._closed = True
            self._queue.clear()
            self._waiting.clear()
            self._condition.notify_all()

    def _work(self) -> None:
        while True:
            with self._condition:
                self._condition.wait_for(lambda: self._queue or self._closed)
                if self._closed:
                    return
                kind, change, what = self._queue.popleft()
                self._waiting[kind] -= 1
                self._running = True
            try:
                world = change(self.live)
            except Exception as error:  # a bad message never ends the worker
                self.refuse(kind, what, error)
            else:
                with self._condition:  # close() returns once no world is being handed over
                    if not self._closed:
                        self._on_target(world, what)
            with self._condition:
                self._running = False
                self._condition.notify_all()

    def refuse(self, kind: str, what: str, error: Exception) -> None:
        """Count a change of ``kind`` refused for ``error`` and report it (also one never run)."""
        self.refused[kind] += 1
        self._on_refused(kind, what, error)


def switched_world(
    simulated: SimulatedWorld,
    current: GridWorld,
    target: GridWorld,
    start_state: Optional[int] = None,
) -> Tuple[SimulatedWorld, bool]:
    """
    Return the satellite's simulated world moved onto ``target``, and whether the rover stayed.

    The rover stays where it is (the ``target`` cell holding its cell centre in ``current``),
    or, when that is no free cell of ``target``, starts again at the start. The switch
    starts a new episode there, numbered on from the current one's; later episodes start at
    ``start_state`` (default: ``target``'s start), with the same random generator, tick limit
    and episode count.
    """
    moved = SimulatedWorld(
        target.model,
        target.start_state if start_state is None else start_state,
        target.goal_states,
        simulated.rng,
        max_ticks=simulated.max_ticks,
        episodes=simulated.episodes,
        first_episode=simulated.episode_index + 1,
    )
    try:
        moved.state = target.state_at_position(*current.position_of(simulated.state))
    except NoFreeCellError:
        return moved, False
    return moved, True
