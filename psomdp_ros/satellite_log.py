"""
What satellite_checkin logs of each event: a request served or refused, a command, a switch.

:class:`SatelliteLog` reads the events of
:class:`psomdp_core.execution.satellite_runtime.SatelliteRuntime` after the runtime has
handled them and returns the lines to log (:class:`psomdp_ros.log_lines.LogLine`); the node
only emits them.
"""

from __future__ import annotations

from typing import List

from psomdp_core.execution.checkin_protocol import (
    CheckinReport,
    CheckinRequest,
    Command,
    CommandOutcome,
    NO_ROVER,
)
from psomdp_core.execution.satellite_runtime import (
    PassFaults,
    RequestEvent,
    SatelliteRuntime,
    SatelliteSwitch,
)
from psomdp_core.execution.simulation import EpisodeResult
from psomdp_ros.log_lines import error, info, LogLine, warning

# The kinds of the satellite's lines that may repeat (each throttled on its own).
COMMAND_DROPPED = 'command dropped'
COMMANDS_LOST = 'commands lost'
MISSED_PASS = 'missed pass'


class SatelliteLog:
    """The lines the satellite logs of ``runtime``'s events, read after it handled them."""

    def __init__(self, runtime: SatelliteRuntime) -> None:
        self.runtime = runtime

    def configured(self, seed: int, faults: PassFaults) -> List[LogLine]:
        """Return the lines of a configured satellite: its faults, session and rover's cell."""
        return [
            info(
                f'seed {seed}; passes missed with probability {faults.miss_probability:g}, '
                f'check-ins {faults.pass_delay} ticks after their pass'
            ),
            info(
                f'session {self.runtime.link.session}; '
                f'rover starts at cell {self.runtime.cell(self.runtime.world.state)}'
            ),
        ]

    def target(self, reason: str) -> List[LogLine]:
        """Return the line of a new target world (for ``reason``), taken when a rover asks."""
        return [info(f'{reason}: the world moves onto it when the rover asks for it')]

    def switch(self, switch: SatelliteSwitch, why: str) -> List[LogLine]:
        """Return the lines of the world moved onto ``switch.grid`` for ``why``."""
        runtime = self.runtime
        moved = info(
            f'world moved onto {switch.grid.model.num_states} states for {why}; '
            f'the rover is at cell {runtime.cell(runtime.world.state)}'
        )
        if switch.kept:
            return [moved]
        restarted = warning(
            f"the rover's cell {switch.cell} is no free cell of the new world: "
            'it starts again at the start cell'
        )
        return [restarted, moved]

    def request(self, event: RequestEvent, request: CheckinRequest) -> List[LogLine]:
        """Return the lines of a check-in request: a switch, then the rover served or refused."""
        lines = [] if event.switch is None else self.switch(
            event.switch, f'rover session {request.rover}'
        )
        if event.refusal_reported:
            refusal = event.refusal
            text = f'refusing rover session {refusal.rover}: it runs another model'
            lines.append(error(f'{text} ({refusal.problem})'))
        elif event.report is not None and event.report.rover != event.previous:
            lines.append(self._served(event.report, event.previous))
        return lines

    @staticmethod
    def _served(report: CheckinReport, previous: int) -> LogLine:
        was = f' (was session {previous})' if previous != NO_ROVER else ''
        return info(
            f'serving rover session {report.rover} from its command {report.follows + 1}{was}'
        )

    def command(self, command: Command, outcome: CommandOutcome) -> List[LogLine]:
        """Return the lines of a command: dropped or after lost ones, a missed pass, an end."""
        link, lines = self.runtime.link, []
        if outcome.dropped is not None:
            lines.append(
                warning(
                    f'dropped command {command.sequence} of rover session {command.rover} '
                    f'({outcome.dropped}); dropped so far: {dict(link.dropped)}',
                    COMMAND_DROPPED,
                )
            )
        elif outcome.lost:
            lines.append(
                warning(
                    f'{outcome.lost} command(s) of rover session {command.rover} never '
                    f'arrived before command {command.sequence}; lost so far: '
                    f'{link.lost_commands}',
                    COMMANDS_LOST,
                )
            )
        step = outcome.step
        if step is not None and step.finished is not None:
            lines.append(self._episode(step.episode, step.finished))
        if step is not None and outcome.missed_pass:
            lines.append(
                info(
                    f'pass after command {link.last_applied} missed (simulated; '
                    f'{link.missed_passes} so far)',
                    MISSED_PASS,
                )
            )
        return lines

    def rover_publishers(self, count: int, topic: str) -> List[LogLine]:
        """Return the warning of ``count`` publishers on the rover's command ``topic``, if > 1."""
        return [warning(f'{count} publishers on {topic}: expected one rover')] if count > 1 else []

    @staticmethod
    def _episode(episode: int, result: EpisodeResult) -> LogLine:
        ending = 'reached the goal' if result.reached else 'hit the tick limit'
        return info(
            f'episode {episode} {ending} after {result.ticks} ticks, {result.checkins} '
            f'check-ins: discounted return {result.discounted_return:.6f}'
        )
