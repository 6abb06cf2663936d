"""What rover_planner logs of a switch, a check-in accepted or dropped, a missed pass."""

from __future__ import annotations

from psomdp_core.execution.checkin_protocol import CheckinReport
from psomdp_core.execution.executive import AcceptedCheckin, Reception, TickAction
from psomdp_core.execution.replanning import SolvedWorld
from psomdp_core.execution.rover_runtime import RoverRuntime
from psomdp_core.solvers.sequences import format_sequence


def switched(solved: SolvedWorld, runtime: RoverRuntime) -> str:
    """Return the line of a switch onto ``solved``'s world (``runtime`` has switched)."""
    grid, cached = runtime.grid, solved.cached
    return (
        f'switched to the plan for the {solved.reason}: {grid.model.num_states} states, '
        f'solved in {cached.seconds:.2f} s ({cached.source}), U*(start) = '
        f'{cached.policy.values[grid.start_state]:.6f}; session {runtime.executive.session}'
    )


def accepted(checkin: AcceptedCheckin, runtime: RoverRuntime) -> str:
    """Return the line of an accepted check-in: cell, lateness and the plan it starts."""
    grid = runtime.grid
    row, col = grid.cells[checkin.report.state]
    late = f', {checkin.lateness} commands late' if checkin.lateness else ''
    late += ' (after its deadline)' if checkin.late else ''
    return (
        f'check-in #{runtime.executive.checkins} at cell ({row}, {col}) after command '
        f'{checkin.report.follows}{late}: '
        f'plan {format_sequence(checkin.plan, grid.model.action_names)}'
    )


def dropped(reception: Reception, report: CheckinReport, runtime: RoverRuntime) -> str:
    """Return the line of a dropped check-in: why, whose, and the drops so far."""
    return (
        f'dropped a check-in ({reception.dropped}): satellite session {report.satellite}, '
        f'check-in {report.index}, for rover session {report.rover}; dropped so far: '
        f'{dict(runtime.executive.dropped)}'
    )


def missed_pass(issued: TickAction, runtime: RoverRuntime) -> str:
    """Return the line of a missed pass: what replaces its check-in (a plan from the belief)."""
    if issued.plan is None:
        what = 'waiting (no-op) for a check-in'
    else:
        actions = format_sequence(issued.plan, runtime.grid.model.action_names)
        what = f'plan from the belief {actions}'
    return (
        f'pass of phase {issued.missed_phase} missed before command '
        f'{issued.command.sequence} ({runtime.executive.missed_passes} so far): {what}'
    )
