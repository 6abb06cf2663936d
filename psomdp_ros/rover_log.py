"""
What rover_planner logs of each event: a check-in, a tick, a background solve, a new target.

:class:`RoverLog` reads the events of :class:`psomdp_core.execution.rover_runtime.RoverRuntime`
after the runtime has handled them and returns the lines to log
(:class:`psomdp_ros.log_lines.LogLine`); the node only emits them.
"""

from __future__ import annotations

from typing import List, Optional

from psomdp_core.execution.checkin_protocol import CheckinReport, MISMATCH
from psomdp_core.execution.executive import AcceptedCheckin, Reception, TickAction
from psomdp_core.execution.replanning import SolvedWorld
from psomdp_core.execution.rover_runtime import (
    CheckinEvent,
    RoverRuntime,
    SolveNews,
    TickEvent,
    WorldSwitch,
)
from psomdp_core.maps.gridworld import GridWorld
from psomdp_core.solvers.sequences import format_sequence
from psomdp_ros.log_lines import error, info, LogLine, warning

# The kinds of the rover's lines that may repeat (each throttled on its own).
DROPPED_ASKING = 'check-in dropped, asking for one'
DROPPED = 'check-in dropped'
MISSED_PASS = 'missed pass'
DILATORY = 'dilatory tick'


class RoverLog:
    """The lines the rover logs of ``runtime``'s events, read after the runtime handled them."""

    def __init__(self, runtime: RoverRuntime) -> None:
        self.runtime = runtime

    def target(self, world: GridWorld, reason: str) -> List[LogLine]:
        """Return the line of a new target ``world`` (for ``reason``), now solving."""
        return [
            info(
                f'{reason}: solving {world.model.num_states} states in the background; '
                'ticks go on with the current plan'
            )
        ]

    def solve_news(self, news: SolveNews) -> List[LogLine]:
        """Return the lines of the progress timer: a solve running or done, a failed one taken."""
        lines = []
        if news.running is not None:
            running = news.running
            lines.append(info(f'{running.reason}: still solving, {running.seconds:.0f} s so far'))
        elif news.finished:
            lines.append(info('background solve done: the new plan starts at the next check-in'))
        return lines + self.switch(news.switch)

    def switch(self, switch: Optional[WorldSwitch]) -> List[LogLine]:
        """Return the line of a finished solve taken: the switch, or why the solve failed."""
        if switch is None:
            return []
        if switch.failure is not None:
            return [error(f'background solve failed, keeping the current plan: {switch.failure}')]
        return [info(self._switched(switch.solved))]

    def checkin(self, event: CheckinEvent) -> List[LogLine]:
        """Return the lines of a check-in: a switch first, then its acceptance or drop."""
        return self.switch(event.switch) + self._reception(event)

    def tick(self, event: TickEvent) -> List[LogLine]:
        """Return the lines of a tick: a switch, a missed pass, a dilatory no-op."""
        lines, issued = self.switch(event.switch), event.issued
        if issued is not None and issued.missed_phase is not None:
            lines.append(warning(self._missed_pass(issued), MISSED_PASS))
        if issued is not None and issued.dilatory:
            lines.append(
                warning(
                    f'command {issued.command.sequence}: plan ran out before the check-in, '
                    'waiting (no-op); dilatory ticks so far: '
                    f'{self.runtime.executive.dilatory_ticks}',
                    DILATORY,
                )
            )
        return lines

    def _reception(self, event: CheckinEvent) -> List[LogLine]:
        reception, report = event.reception, self.runtime.executive.last_received
        if reception is None:
            return []
        if reception.accepted is not None:
            return [info(self._accepted(reception.accepted))]
        if event.problem_reported:
            return [
                error(
                    f'refusing the check-ins of satellite session {report.satellite}: '
                    f'it runs another model ({reception.problem})'
                )
            ]
        if reception.dropped == MISMATCH:  # reported once, when the problem was new
            return []
        text = self._dropped(reception, report)
        if reception.request:  # not yet (or no longer) served: expected, the rover asks now
            return [info(f'{text}; asking for a check-in of its own', DROPPED_ASKING)]
        if report == self.runtime.executive.anchor:  # expected: two requests, two answers
            return [info(f'{text}: the check-in held, again', DROPPED)]
        return [warning(text, DROPPED)]

    def _switched(self, solved: SolvedWorld) -> str:
        grid, cached = self.runtime.grid, solved.cached
        return (
            f'switched to the plan for the {solved.reason}: {grid.model.num_states} states, '
            f'solved in {cached.seconds:.2f} s ({cached.source}), U*(start) = '
            f'{cached.policy.values[grid.start_state]:.6f}; '
            f'session {self.runtime.executive.session}'
        )

    def _accepted(self, checkin: AcceptedCheckin) -> str:
        grid = self.runtime.grid
        row, col = grid.cells[checkin.report.state]
        late = f', {checkin.lateness} commands late' if checkin.lateness else ''
        late += ' (after its deadline)' if checkin.late else ''
        return (
            f'check-in #{self.runtime.executive.checkins} at cell ({row}, {col}) after command '
            f'{checkin.report.follows}{late}: '
            f'plan {format_sequence(checkin.plan, grid.model.action_names)}'
        )

    def _dropped(self, reception: Reception, report: CheckinReport) -> str:
        return (
            f'dropped a check-in ({reception.dropped}): satellite session {report.satellite}, '
            f'check-in {report.index}, for rover session {report.rover}; dropped so far: '
            f'{dict(self.runtime.executive.dropped)}'
        )

    def _missed_pass(self, issued: TickAction) -> str:
        if issued.plan is None:
            what = 'waiting (no-op) for a check-in'
        else:
            actions = format_sequence(issued.plan, self.runtime.grid.model.action_names)
            what = f'plan from the belief {actions}'
        return (
            f'pass of phase {issued.missed_phase} missed before command '
            f'{issued.command.sequence} ({self.runtime.executive.missed_passes} so far): {what}'
        )
