"""
The rover between messages, without ROS: world, policy and executive, new worlds, its status.

A node hands it what arrives — a check-in, a tick, a new target world — and publishes what the
returned event says. A new world (a live map or goal) is solved in the background
(:class:`psomdp_core.execution.replanning.BackgroundSolver`) while the rover acts on the plan it
has. The switch takes the solved world, its policy and a new executive (a new session)
together, at the next check-in — so a new plan starts at a check-in, as every plan does
(Definition 1) — or at the next tick while the rover has no check-in of its own; then the
rover asks for a check-in in the new world. A check-in that arrives as the rover switches is
of the previous world and is dropped unread.

After ``RESYNC_MISSED_PASSES`` passes in a row without a check-in, the rover asks for one at
each further missed pass, acting meanwhile as ``on_missed_pass`` says: a satellite that serves
no rover or another one, or that lost count of the rover's commands, answers at once and serves
it again (one in step with the rover's commands takes the request for a repeated one).

A satellite on another model is a problem (:class:`psomdp_core.execution.status.ProblemLog`):
reported once, ERROR until a check-in is accepted.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Dict, Optional

import numpy as np
from psomdp_core.execution.checkin_protocol import (
    CheckinReport,
    CheckinRequest,
    MISMATCH,
    ModelIdentity,
    new_session,
    PREVIOUS_WORLD,
)
from psomdp_core.execution.executive import (
    CONTINUE,
    Reception,
    RoverExecutive,
    TickAction,
    WAIT,
)
from psomdp_core.execution.replanning import (
    BackgroundSolver,
    SOLVE_ERRORS,
    SolvedWorld,
    SolveProgress,
)
from psomdp_core.execution.status import ProblemLog, ranked_status, Status
from psomdp_core.files.policy_cache import CachedPolicy
from psomdp_core.maps.gridworld import GridWorld
from psomdp_core.tools.plan_path import most_likely_run


RESYNC_MISSED_PASSES = 4
"""The passes missed in a row after which the rover asks for a check-in (at each one from then
on). Without it, a satellite that had stopped applying the rover's commands — it switched
worlds while the rover missed the check-in that said so, or a forged command numbered 2^62
made every real one look old — left the rover planning blind for good; three misses in a row
still plan from the belief, as a relay that loses passes needs."""


@dataclass(frozen=True)
class WorldSwitch:
    """A finished background solve, taken: the world switched onto, or why the solve failed."""

    solved: Optional[SolvedWorld] = None
    failure: Optional[str] = None


@dataclass(frozen=True)
class CheckinEvent:
    """
    What a check-in did.

    ``switch`` is a background solve taken first; when the rover switched, the check-in was
    of the previous world and ``reception`` is None. ``problem_reported`` is true when the
    check-in came from a satellite on another model and that was not reported before (log it
    now); ``problems_cleared`` is true when that error is over. ``request`` is true when the
    rover must ask for a check-in of its own.
    """

    switch: Optional[WorldSwitch] = None
    reception: Optional[Reception] = None
    problem_reported: bool = False
    problems_cleared: bool = False
    request: bool = False


@dataclass(frozen=True)
class TickEvent:
    """
    What a tick did: a background solve taken, a check-in to ask for, a command issued.

    ``request`` is the request to send (before the command, if there is one), None for none.
    """

    switch: Optional[WorldSwitch] = None
    request: Optional[CheckinRequest] = None
    issued: Optional[TickAction] = None


@dataclass(frozen=True)
class SolveNews:
    """
    What to say about the background solve now.

    ``running`` is the solve still running, if any; ``finished`` is true when one finished and
    its plan starts at the next check-in (said once per solve); ``switch`` is a failed solve,
    taken now.
    """

    running: Optional[SolveProgress] = None
    finished: bool = False
    switch: Optional[WorldSwitch] = None


class RoverRuntime:
    """
    The rover's world (``grid``), policy (``cached``) and executive, and its background solves.

    ``sessions`` draws the session of each executive (the first one's, then one per switch);
    ``on_missed_pass`` and ``checkin_grace`` are the executive's
    (:mod:`psomdp_core.execution.executive`).
    """

    def __init__(
        self,
        grid: GridWorld,
        cached: CachedPolicy,
        solver: BackgroundSolver,
        sessions: Callable[[], int] = new_session,
        on_missed_pass: str = CONTINUE,
        checkin_grace: int = 0,
    ) -> None:
        self.grid = grid
        self.cached = cached
        self.solver = solver
        self._sessions = sessions
        self._missed_pass = (on_missed_pass, checkin_grace)
        self.executive = self._new_executive()
        self.problems = ProblemLog()
        self.ticks = 0  # ticks handled
        self._announced = True  # the finished solve, if any, has been announced

    def retarget(self, world: GridWorld, reason: str) -> None:
        """
        Solve ``world`` in the background (superseding any earlier one); switch when done.

        The world the rover runs already, with nothing else pending, is no news: every
        republished map started a solve and a new session.
        """
        if self.runs(world):
            return
        self.solver.request(world, reason)
        self._announced = False

    def runs(self, world: GridWorld) -> bool:
        """Return whether the rover runs ``world`` already, no other solve pending or waiting."""
        if self.solver.pending or self.solver.ready:  # else the other one would be switched to
            return False
        return ModelIdentity.of_world(world) == self.executive.identity

    def on_checkin(self, report: CheckinReport) -> CheckinEvent:
        """Take a finished solve, else receive ``report`` (read in the current ``grid``)."""
        switch = self._take_solved()
        if switch is not None and switch.solved is not None:
            self.executive.drop(PREVIOUS_WORLD)
            return CheckinEvent(switch=switch, request=True)
        reception = self.executive.receive(report)
        reported = cleared = False
        if reception.accepted is not None:
            cleared = self.problems.clear()
        elif reception.dropped == MISMATCH:
            reported = self.problems.add(reception.problem)
        return CheckinEvent(
            switch=switch,
            reception=reception,
            problem_reported=reported,
            problems_cleared=cleared,
            request=reception.request,
        )

    def ready(self, commands_heard: bool) -> bool:
        """
        Return whether the rover acts: it has a check-in of its own and its commands are heard.

        Commands are volatile, so the first one waits until ``commands_heard`` (a subscriber
        has matched); from then on one command is issued per tick, heard or not.
        """
        executive = self.executive
        return executive.started and (executive.next_sequence > 0 or commands_heard)

    def on_tick(self, commands_heard: bool) -> TickEvent:
        """
        Issue this tick's command, or ask for a check-in while the rover has none.

        Without a check-in of its own the rover takes a finished solve first, so that it asks
        in the newest world. A tick that counts the ``RESYNC_MISSED_PASSES``-th missed pass in
        a row (or a later one) asks as well as issues: the request names this tick's command as
        the next, so a satellite that gets the command first takes the request for an old one
        (:meth:`~psomdp_core.execution.checkin_protocol.SatelliteLink.request`), and one that
        gets the request first applies the command after it.
        """
        self.ticks += 1
        executive = self.executive
        if not executive.started:
            switch = self._take_solved()
            return TickEvent(switch=switch, request=self.executive.request())
        if not self.ready(commands_heard):
            return TickEvent()
        request = executive.request()  # before the command: it names it as the next
        issued = executive.next_action()
        resync = (
            issued.missed_phase is not None
            and executive.passes_missed_in_a_row >= RESYNC_MISSED_PASSES
        )
        return TickEvent(issued=issued, request=request if resync else None)

    def expected_path(self, plan: np.ndarray) -> np.ndarray:
        """
        Return the most likely states of ``plan`` run from now, the likeliest state now first.

        ``plan`` is what the rover runs until its next pass, as the executive chose it: after a
        check-in, its accepted plan (on time, the checked-in state's plan; late, what it runs
        from the belief brought up to date), and at a missed pass in ``continue`` mode the gap's
        plan from the belief (what ``rover/path`` shows). Ties for the likeliest state go to the
        lowest index. A late check-in's path started at the stale cell with the whole plan.
        """
        state = int(np.argmax(self.executive.belief))
        return most_likely_run(self.grid.model, state, plan)

    def solve_news(self) -> SolveNews:
        """Return what to say about the background solve now (a failed one is taken here)."""
        progress = self.solver.progress()
        if progress is not None:
            return SolveNews(running=progress)
        if not self.solver.ready or self._announced:
            return SolveNews()
        self._announced = True
        if self.solver.failed:
            return SolveNews(switch=self._take_solved())
        return SolveNews(finished=True)

    def _take_solved(self) -> Optional[WorldSwitch]:
        try:
            solved = self.solver.take()
        except SOLVE_ERRORS as error:
            return WorldSwitch(failure=str(error))
        if solved is None:
            return None
        self.grid, self.cached = solved.world, solved.cached
        self.executive = self._new_executive()
        return WorldSwitch(solved=solved)

    def _new_executive(self) -> RoverExecutive:
        """Return an executive of a new session for the current world and policy."""
        policy = self.cached.policy
        return RoverExecutive(
            self.grid.model,
            policy.phase_plans,
            policy.phase_values,
            self._sessions(),
            *self._missed_pass,
            identity=ModelIdentity.of_world(self.grid),
        )

    def status(self, satellite_alive: bool) -> Status:
        """
        Return ERROR for a satellite on another model, WARN without check-in or peer, or OK.

        WARN too from ``RESYNC_MISSED_PASSES`` passes missed in a row (a satellite that is up
        but publishes nothing, e.g. paused by its lifecycle manager, was OK "in step").
        """
        missed = self.executive.passes_missed_in_a_row
        meanwhile = (
            'waiting with the no-op for a check-in' if self.executive.on_missed_pass == WAIT
            else 'planning from the belief'
        )
        return ranked_status(
            self.problems,
            [
                (not self.executive.started, 'waiting for a check-in of its own'),
                (not satellite_alive, 'the satellite is silent'),
                (
                    missed >= RESYNC_MISSED_PASSES,
                    f'{missed} passes missed in a row: {meanwhile}',
                ),
            ],
            'in step with the satellite',
        )

    def diagnostic_values(self) -> Dict[str, object]:
        """Return the counters and the model, by name, as /diagnostics lists them."""
        executive, policy = self.executive, self.cached.policy
        return {
            'session': executive.session,
            'satellite session': executive.anchor.satellite if executive.started else 'none',
            'commands issued': executive.next_sequence,
            'check-ins received': executive.received,
            'check-ins accepted': executive.checkins,
            'check-in lateness (commands)': executive.lateness,
            'dilatory ticks': executive.dilatory_ticks,
            'passes missed': executive.missed_passes,
            'passes late': executive.late_passes,
            'plans from the belief': executive.belief_plans,
            'check-ins lost': executive.lost_checkins,
            'commands lost (reported by the satellite)': executive.lost_commands,
            **{
                f'check-ins dropped: {reason}': count
                for reason, count in sorted(executive.dropped.items())
            },
            'policy source': self.cached.source,
            'error bound': f'{policy.error_bound:.3g}',
            'map': self.grid.name,
            'kappa': executive.identity.kappa,
            'pass schedule (ticks)': ', '.join(map(str, executive.schedule)),
            'on missed pass': executive.on_missed_pass,
            'discount': executive.identity.discount,
            'model fingerprint': f'{executive.identity.fingerprint:013x}',
        }
