"""
The satellite between messages, without ROS: its world and link, world switches, its status.

A node hands it check-in requests and commands and publishes what comes back. The check-in
protocol itself is :class:`psomdp_core.execution.checkin_protocol.SatelliteLink`'s. A rover
that asks for a check-in in one of the recent target worlds (:class:`LiveWorld`: the same
live maps and goals reach both nodes) moves the simulated world onto it first, with the rover
where it is (:func:`psomdp_core.maps.live_world.switched_world`). A rover on another model is
refused: a problem (:class:`psomdp_core.execution.status.ProblemLog`) reported once per rover
session and reason, ERROR until a rover on this model is served.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Dict, Optional, Tuple

import numpy as np
from psomdp_core.execution.checkin_protocol import (
    CheckinReport,
    CheckinRequest,
    Command,
    CommandOutcome,
    ModelIdentity,
    ModelMismatchError,
    NO_ROVER,
    SatelliteLink,
)
from psomdp_core.execution.simulation import SimulatedWorld
from psomdp_core.execution.status import ProblemLog, ranked_status, Status
from psomdp_core.maps.gridworld import GridWorld, NoFreeCellError
from psomdp_core.maps.live_world import LiveWorld, switched_world


@dataclass(frozen=True)
class PassFaults:
    """
    Simulated pass faults, as the link takes them.

    Each pass is missed with probability ``miss_probability``, drawn from ``miss_rng``, and a
    check-in is published ``pass_delay`` applied commands after its observation.
    """

    miss_probability: float = 0.0
    pass_delay: int = 0
    miss_rng: Optional[np.random.Generator] = None


@dataclass(frozen=True)
class Refusal:
    """A rover session refused because it runs another model; ``problem`` says how."""

    rover: int
    problem: str

    def __str__(self) -> str:
        return f'rover session {self.rover}: {self.problem}'


@dataclass(frozen=True)
class SatelliteSwitch:
    """
    The simulated world moved onto ``grid``.

    The rover was at ``cell`` (row, col) of the previous world and stayed there (``kept``),
    or starts again at the new world's start cell.
    """

    grid: GridWorld
    cell: Tuple[int, int]
    kept: bool


@dataclass(frozen=True)
class RequestEvent:
    """
    What a check-in request did.

    ``switch`` is set when the world moved onto the rover's target world first. ``report`` is
    the check-in answering the request, serving its rover from now on (``previous`` is the
    rover served before). ``refusal`` is set when the rover runs another model, and
    ``refusal_reported`` is true when that refusal was not reported before (log it now).
    ``refusals_cleared`` is true when a rover on this model is served and the error is over.
    """

    switch: Optional[SatelliteSwitch] = None
    report: Optional[CheckinReport] = None
    previous: int = NO_ROVER
    refusal: Optional[Refusal] = None
    refusal_reported: bool = False
    refusals_cleared: bool = False


class SatelliteRuntime:
    """
    The satellite's map (``grid``), its link over the simulated world, and the target worlds.

    ``targets`` is the live world that the node's maps and goals retarget; ``pass_faults``
    are the link's ``miss_probability``, ``pass_delay`` and ``miss_rng``
    (:class:`~psomdp_core.execution.checkin_protocol.SatelliteLink`), kept across switches.
    ``start_cell`` (row, col) is where every episode starts on every map the world moves onto,
    a map's start S where it is None or no free cell of that map.
    """

    def __init__(
        self,
        grid: GridWorld,
        world: SimulatedWorld,
        targets: LiveWorld,
        session: int,
        pass_faults: PassFaults = PassFaults(),
        start_cell: Optional[Tuple[int, int]] = None,
    ) -> None:
        self.grid = grid
        self.pass_faults = pass_faults
        self.start_cell = start_cell
        self.link = self._link(world, session)
        self.targets = targets
        self.refusals = ProblemLog()
        self.refused_requests = 0

    @property
    def world(self) -> SimulatedWorld:
        return self.link.world

    def cell(self, state: int) -> Tuple[int, int]:
        """Return (row, col) of ``state`` in the current map."""
        return tuple(int(index) for index in self.grid.cells[state])

    def on_request(self, request: CheckinRequest) -> RequestEvent:
        """Move onto the rover's target world if it runs one, then answer or refuse it."""
        previous = self.link.rover
        switch = self._switch_for(request)
        try:
            report = self.link.request(request)
        except ModelMismatchError as error:
            self.refused_requests += 1
            refusal = Refusal(request.rover, str(error))
            return RequestEvent(
                switch=switch, refusal=refusal, refusal_reported=self.refusals.add(refusal)
            )
        return RequestEvent(
            switch=switch,
            report=report,
            previous=previous,
            refusals_cleared=self.refusals.clear(),
        )

    def on_command(self, command: Command) -> CommandOutcome:
        """Apply ``command`` if it is the served rover's (see SatelliteLink.command)."""
        return self.link.command(command)

    def _switch_for(self, request: CheckinRequest) -> Optional[SatelliteSwitch]:
        if request.identity == self.link.identity:
            return None
        target = self.targets.matching(
            lambda world: ModelIdentity.of_world(world) == request.identity
        )
        return None if target is None else self.switch_to(target)

    def switch_to(self, target: GridWorld) -> SatelliteSwitch:
        """
        Move the simulated world onto ``target`` (a new episode), keeping the session.

        The new link serves no rover yet and numbers its check-ins on from the old one's: the
        rover takes its next check-in as news, lets go of its own and asks again. (When the
        numbers restarted, a switch onto the same model — a parameter set to its own value —
        left the rover taking every check-in for a stale copy and the satellite dropping
        every command, for good.)
        """
        cell = self.cell(self.world.state)
        world, kept = switched_world(self.world, self.grid, target, self.start_on(target))
        self.grid = target
        self.link = self._link(world, self.link.session, self.link.next_checkin)
        return SatelliteSwitch(grid=target, cell=cell, kept=kept)

    def runs(self, world: GridWorld) -> bool:
        """Return whether the simulated world is ``world`` already (its identity, cells placed)."""
        return ModelIdentity.of_world(world) == self.link.identity

    def start_on(self, target: GridWorld) -> int:
        """Return the state where episodes start on ``target``: ``start_cell``, else its S."""
        if self.start_cell is None:
            return target.start_state
        try:
            return target.state_at(*self.start_cell)
        except NoFreeCellError:
            return target.start_state

    def _link(
        self, world: SimulatedWorld, session: int, first_checkin: int = 0
    ) -> SatelliteLink:
        faults = self.pass_faults
        return SatelliteLink(
            world,
            session,
            faults.miss_probability,
            faults.pass_delay,
            faults.miss_rng,
            first_checkin,
            ModelIdentity.of_world(self.grid),
        )

    def status(self, rover_alive: bool) -> Status:
        """
        Return ERROR for a refused rover, WARN without a rover or while it is silent, or OK.

        While a rover is served and alive, the refusal of another session is a WARN: the pair
        is in step (one forged request of another model held the satellite at ERROR until its
        own rover asked again, which a rover in step never does).
        """
        served = self.link.rover
        serving = served != NO_ROVER and rover_alive
        errors, others = ProblemLog(), ProblemLog()
        for refusal in self.refusals:
            (others if serving and refusal.rover != served else errors).add(refusal)
        return ranked_status(
            errors,
            [
                (served == NO_ROVER, 'no rover has asked for a check-in'),
                (not rover_alive, 'the rover is silent'),
                (bool(others), f'another rover was refused: {others.summary()}'),
            ],
            f'serving rover session {served}',
        )

    def diagnostic_values(self) -> Dict[str, object]:
        """Return the counters and the model, by name, as /diagnostics lists them."""
        link = self.link
        return {
            'session': link.session,
            'rover session': link.rover,
            'last applied command': link.last_applied,
            'commands applied': self.world.total_ticks,
            'commands lost': link.lost_commands,
            'passes missed': link.missed_passes,
            'passes late': link.late_passes,
            'pass schedule (ticks)': ', '.join(map(str, self.world.schedule)),
            **{
                f'commands dropped: {reason}': count
                for reason, count in sorted(link.dropped.items())
            },
            'requests refused': self.refused_requests,
            'map': self.grid.name,
            'kappa': link.identity.kappa,
            'discount': link.identity.discount,
            'model fingerprint': f'{link.identity.fingerprint:013x}',
        }
