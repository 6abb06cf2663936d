"""
The rover's executive, without ROS: check-ins in, one command per tick out, the belief.

The rover commits to its plan for the cell of each check-in (Definition 1) and issues one
command per tick. It is the rover's end of :mod:`psomdp_core.execution.checkin_protocol`: it
acts only on check-ins that name its own session, tells fresh ones from duplicates and
stale ones by the satellite's session, the command they follow and their check-in number
(:meth:`RoverExecutive._is_old`), and knows from ``follows``
which of its commands were issued after the observation: the belief is the observed cell
propagated with T through exactly those (Definitions 2–3).

The rover knows the pass schedule, the gaps g_0, …, g_{m−1} between passes (one gap κ for a
periodic model): after a check-in of phase i the next pass is due after command
``follows + g_i``. When its check-in has not arrived ``checkin_grace`` ticks later (waiting
with the no-op meanwhile), the rover counts a *missed pass* and, with ``on_missed_pass``
``continue`` (the default), plans the gap that starts there from the belief it tracks:
for the missed pass of phase j, the best sequence of the g_j − grace ticks left for that
belief and the values U_{j+1 mod m} of the pass after
(:func:`~psomdp_core.solvers.belief_planning.best_sequence_for_belief`) — exactly as if it
had been checked in with that belief. With ``wait`` it issues the no-op until a check-in
arrives: the dilatory behaviour of Section IV-A, whose value is the lower bound of the
dilatory process, not U*.

A check-in that arrives late (after its pass's deadline) is still used: its cell propagated
through the commands issued since is the belief, and the rover plans the ticks left until
the next pass from it (``continue``) or starts that cell's plan at once, truncated at the
next pass (``wait``: every command since the pass was a no-op, so the cell is still the
rover's).
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
import hashlib
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np
from psomdp_core.execution.checkin_protocol import (
    CheckinReport,
    CheckinRequest,
    Command,
    DUPLICATE,
    INVALID,
    MISMATCH,
    ModelIdentity,
    NO_ROVER,
    OTHER_SESSION,
)
from psomdp_core.model import PSOMDP
from psomdp_core.solvers.belief_planning import best_sequence_for_belief
from psomdp_core.validation import shown, validated_count, validated_plans

BELIEF_PLAN_MEMORY = 4096
"""How many plans from beliefs the executive remembers: a belief at a missed pass is a function of
the cell last seen and the commands since, and recurs (rover_6x11, κ = 6, 20 % of passes missed,
10 000 episodes: 6322 plans from the belief, 106 distinct beliefs). A belief is remembered by
its SHA-256 digest, so the memory does not grow with the map."""
CONTINUE = 'continue'  # a missed pass: plan the gap from the belief
WAIT = 'wait'  # a missed pass: the no-op until a check-in arrives (Section IV-A)
ON_MISSED_PASS = (CONTINUE, WAIT)


def validated_on_missed_pass(value: object) -> str:
    """Return ``value`` if it is one of ON_MISSED_PASS; raise ValueError naming it otherwise."""
    if value not in ON_MISSED_PASS:
        raise ValueError(
            f'on_missed_pass must be one of {", ".join(ON_MISSED_PASS)}, got {shown(value)}'
        )
    return str(value)


def validated_grace(grace: object, schedule: Sequence[int], name: str = 'checkin_grace') -> int:
    """
    Return a check-in grace as an int; ValueError naming ``name`` unless in [0, shortest gap).

    A grace of a whole gap would wait until the next pass is due: that is ``wait``.
    """
    grace = validated_count(name, grace, minimum=0)
    if grace >= min(schedule):
        raise ValueError(
            f'{name} must be shorter than the shortest gap of the schedule '
            f'({min(schedule)} ticks), got {grace}'
        )
    return grace


def check_noop(model: PSOMDP) -> None:
    """Raise ValueError unless ``model`` has a no-op action, which the rover waits with."""
    if model.noop is None:
        raise ValueError(
            'the rover needs a model with a no-op action to wait for check-ins (a model archive '
            'names it with its key noop)'
        )


@dataclass(frozen=True)
class AcceptedCheckin:
    """
    An accepted check-in: how many commands the rover issued after the observation, the plan.

    ``plan`` holds the commands the rover issues from now until the next pass; ``late`` says the
    check-in arrived after its pass's deadline (and was still used).
    """

    report: CheckinReport
    lateness: int
    plan: np.ndarray
    late: bool


@dataclass(frozen=True)
class Reception:
    """
    What a received check-in did: ``accepted``, or ``dropped`` for a reason.

    ``request`` says the rover has no check-in of its own (any more) and must ask for one;
    ``problem`` says why a mismatched check-in was refused.
    """

    accepted: Optional[AcceptedCheckin] = None
    dropped: Optional[str] = None
    request: bool = False
    problem: Optional[str] = None


@dataclass(frozen=True)
class TickAction:
    """
    The command of one tick; ``dilatory`` is true when it is a no-op waiting for a check-in.

    ``missed_phase`` is the phase of the pass this tick counted as missed (None if it counted
    no missed pass), and ``plan`` the sequence the rover then planned from its belief (None
    when it waits).
    """

    command: Command
    dilatory: bool
    missed_phase: Optional[int] = None
    plan: Optional[np.ndarray] = None

    @property
    def action(self) -> int:
        """Return the action of the tick's command."""
        return self.command.action


class RoverExecutive:
    """
    Executes the plans between check-ins of its own, tracks the belief, plans through misses.

    ``phase_plans[i]`` (S, g_i) is the plan to start after a check-in of phase i in state s,
    ``phase_values`` (m, S) the values U_i at a check-in of phase i (the terminal values of
    the gap before it); the gaps g_i are the plans' widths. ``session`` identifies this run
    of the rover; ``on_missed_pass`` and ``checkin_grace`` are described in the module
    docstring. The model's no-op is issued while waiting.
    """

    def __init__(
        self,
        model: PSOMDP,
        phase_plans: Sequence[np.ndarray],
        phase_values: np.ndarray,
        session: int,
        on_missed_pass: str = CONTINUE,
        checkin_grace: int = 0,
        identity: Optional[ModelIdentity] = None,
    ) -> None:
        check_noop(model)
        if session <= NO_ROVER:
            raise ValueError(f'session must be a positive integer, got {session!r}')
        self.model = model
        self._pushed = [matrix.T.tocsr() for matrix in model.transitions]  # belief · T_a
        self.schedule = model.schedule
        if len(phase_plans) != len(self.schedule):
            raise ValueError(
                f'phase_plans must hold one plan table per gap of the schedule '
                f'{self.schedule}, got {len(phase_plans)}'
            )
        self.phase_plans = tuple(
            validated_plans(plans, model.num_states, gap, model.num_actions)
            for plans, gap in zip(phase_plans, self.schedule)
        )
        self.phase_values = np.asarray(phase_values, dtype=np.float64)
        expected = (len(self.schedule), model.num_states)
        if self.phase_values.shape != expected or not np.all(np.isfinite(self.phase_values)):
            raise ValueError(
                f'phase_values must be finite values of shape (phases, S) = {expected}, got '
                f'shape {self.phase_values.shape}'
            )
        self.on_missed_pass = validated_on_missed_pass(on_missed_pass)
        self.checkin_grace = validated_grace(checkin_grace, self.schedule)
        self.identity = ModelIdentity.of(model) if identity is None else identity
        self.session = session
        self.next_sequence = 0
        self.received = 0  # check-ins handled, accepted or not
        self.last_received: Optional[CheckinReport] = None
        self.checkins = 0
        self.dilatory_ticks = 0
        self.missed_passes = 0  # passes whose check-in had not arrived by their deadline
        self.passes_missed_in_a_row = 0  # since the last accepted check-in
        self.late_passes = 0  # check-ins accepted after their pass's deadline
        self.belief_plans = 0  # sequences planned from the belief
        self.lost_checkins = 0
        self.lost_commands = 0  # of this session, as the satellite last reported
        self.lateness = 0  # of the last accepted check-in, in commands
        self.dropped: Counter = Counter()
        self.anchor: Optional[CheckinReport] = None  # the last accepted check-in, while it holds
        self.belief: Optional[np.ndarray] = None
        self.plan: Optional[np.ndarray] = None  # None: waiting with the no-op
        # The pass that opened the gap being run (a check-in's or a missed one's): the command
        # it followed and its phase; the command number of plan[0].
        self._pass_follows = 0
        self._pass_phase = 0
        self._plan_first = 0
        # The actions of commands history_follows + 1, … (history_follows: the last accepted
        # check-in's command, kept while the rover awaits a new one after a pause).
        self._history_follows: Optional[int] = None
        self._since_anchor: List[int] = []
        self._let_go: Optional[CheckinReport] = None  # the check-in let go of at a pause
        self._belief_plans: Dict[Tuple[int, int, bytes], np.ndarray] = {}

    @property
    def started(self) -> bool:
        """Return whether the rover has a check-in of its own to act on."""
        return self.anchor is not None

    @property
    def phase(self) -> int:
        """Return the phase of the pass that opened the gap being run."""
        return self._pass_phase

    def request(self) -> CheckinRequest:
        """Return the request for a check-in of its own (sent while not ``started``)."""
        return CheckinRequest(
            rover=self.session, next_sequence=self.next_sequence, identity=self.identity
        )

    def receive(self, report: CheckinReport) -> Reception:
        """Accept ``report`` if it is a fresh check-in of this session for this model."""
        self.received += 1
        self.last_received = report
        differences = self.identity.differences(report.identity)
        if differences:
            self.anchor = None
            return self._drop(MISMATCH, request=False, problem='; '.join(differences))
        if report.state is None or not 0 <= report.state < self.model.num_states:
            return self._drop(INVALID)
        if not 0 <= report.phase < len(self.schedule):
            return self._drop(INVALID)
        if report.rover != self.session:
            if not self._is_old(report):
                self.anchor = None  # a restarted satellite, or one that now serves another rover
            return self._drop(OTHER_SESSION)
        if self._is_old(report):
            return self._drop(DUPLICATE)
        late_actions = self._issued_after(report.follows)
        if late_actions is None:
            return self._drop(INVALID)
        return Reception(accepted=self._accept(report, late_actions))

    def await_checkin(self) -> None:
        """
        Let go of the current check-in: the rover acts again after a new one of its own.

        A rover does this after a pause: its plan may be stale, so it asks (see ``request``).
        Counters, belief, plan and the actions sent since the last accepted check-in stay: a
        satellite in step answers with that check-in again (nothing has moved since), and the
        rover takes it back and goes on with its plan where it paused, counting nothing new. A
        newer check-in is brought up to date with those actions, as any late one is.
        """
        self._let_go = self.anchor if self.anchor is not None else self._let_go
        self.anchor = None

    def drop(self, reason: str) -> None:
        """Count a check-in that was not received for ``reason`` (e.g. PREVIOUS_WORLD)."""
        self.dropped[reason] += 1

    def _drop(
        self, reason: str, request: Optional[bool] = None, problem: Optional[str] = None
    ) -> Reception:
        """Count a dropped check-in; by default the rover asks for one while it has none."""
        self.drop(reason)
        request = not self.started if request is None else request
        return Reception(dropped=reason, request=request, problem=problem)

    def _is_old(self, report: CheckinReport) -> bool:
        """
        Return whether ``report`` is no newer than the check-in held: a copy, or a stale one.

        Of the held check-in's satellite session, a check-in for this rover is newer when it
        follows a later command, or the same command with a higher number; one for another
        rover (whose ``follows`` count another rover's commands), when its number is higher.
        A copy of a check-in with its number forged high is thus overtaken by the next pass
        (numbers alone: the rover took every later check-in for a stale one, for good).
        """
        anchor = self.anchor
        if anchor is None or report.satellite != anchor.satellite:
            return False
        if report.rover != self.session:
            return report.index <= anchor.index
        return (report.follows, report.index) <= (anchor.follows, anchor.index)

    def _issued_after(self, follows: int) -> Optional[List[int]]:
        """
        Return the actions of commands follows + 1, … issued so far.

        Return None when one of them is unknown or not yet issued.
        """
        if follows >= self.next_sequence:
            return None
        if follows == self.next_sequence - 1:
            return []
        if self._history_follows is None or follows < self._history_follows:
            return None
        return self._since_anchor[follows - self._history_follows:]

    def _accept(self, report: CheckinReport, late_actions: List[int]) -> AcceptedCheckin:
        if report == self._let_go:  # taken back after a pause: the plan goes on where it was
            self.anchor, self._let_go = report, None
            plan = np.zeros(0, dtype=np.int64) if self.plan is None else self.plan
            left = plan[self.next_sequence - self._plan_first:]
            return AcceptedCheckin(report, lateness=len(late_actions), plan=left, late=False)
        self._let_go = None
        anchor = self.anchor
        if anchor is not None and report.satellite == anchor.satellite:
            # At most one check-in per command applied in between can have been lost.
            numbered = min(report.index - anchor.index, report.follows - anchor.follows)
            self.lost_checkins += max(0, numbered - 1)
        belief = np.zeros(self.model.num_states)
        belief[report.state] = 1.0
        for action in late_actions:
            belief = self._step(belief, action)
        self.belief = belief
        self.anchor = report
        self._history_follows = report.follows
        self._since_anchor = list(late_actions)
        self.checkins += 1
        self.passes_missed_in_a_row = 0
        self.lateness = len(late_actions)
        self.lost_commands = report.lost_commands
        late = self.lateness > self.checkin_grace
        self.late_passes += late
        follows, phase = self._current_gap(report)
        self._pass_follows, self._pass_phase = follows, phase
        self._plan_first = self.next_sequence
        if self.lateness == 0 or self.on_missed_pass == WAIT:
            self.plan = self.phase_plans[phase][report.state]
        else:
            gap_end = follows + self.schedule[phase]
            self.plan = self._plan_from_belief(gap_end - self.next_sequence + 1)
        return AcceptedCheckin(
            report=report, lateness=self.lateness, plan=self.plan, late=late
        )

    def _current_gap(self, report: CheckinReport) -> Tuple[int, int]:
        """
        Return the pass that opens the gap the rover is in after ``report``: its command, phase.

        That is the reported pass, or a later one whose deadline has already passed (the rover
        counted it missed when it came): a check-in can be later than a whole gap.
        """
        follows, phase = report.follows, report.phase
        while self.next_sequence > follows + self.schedule[phase] + self.checkin_grace + 1:
            follows += self.schedule[phase]
            phase = (phase + 1) % len(self.schedule)
        return follows, phase

    def _plan_from_belief(self, ticks: int) -> np.ndarray:
        """Return the best sequence of ``ticks`` actions (none if 0) for the current belief."""
        if ticks <= 0:
            return np.zeros(0, dtype=np.int64)
        self.belief_plans += 1
        following = (self._pass_phase + 1) % len(self.schedule)
        key = (following, ticks, hashlib.sha256(self.belief.tobytes()).digest())
        if key not in self._belief_plans:
            if len(self._belief_plans) >= BELIEF_PLAN_MEMORY:
                self._belief_plans.clear()
            planned = best_sequence_for_belief(
                self.model, self.belief, ticks, self.phase_values[following]
            )
            self._belief_plans[key] = planned.actions
        return self._belief_plans[key]

    def next_action(self) -> Optional[TickAction]:
        """
        Return the command of this tick (None without a check-in of its own).

        It counts a missed pass at its deadline (and plans from the belief in ``continue``
        mode), and advances the belief.
        """
        if self.anchor is None:
            return None
        sequence = self.next_sequence
        gap_end = self._pass_follows + self.schedule[self._pass_phase]
        missed_phase, planned = None, None
        if sequence > gap_end + self.checkin_grace:
            self.missed_passes += 1
            self.passes_missed_in_a_row += 1
            self._pass_follows = gap_end
            self._pass_phase = missed_phase = (self._pass_phase + 1) % len(self.schedule)
            self._plan_first = sequence
            gap_end += self.schedule[missed_phase]
            if self.on_missed_pass == CONTINUE:
                self.plan = planned = self._plan_from_belief(gap_end - sequence + 1)
            else:
                self.plan = None
        offset = sequence - self._plan_first
        dilatory = sequence > gap_end or self.plan is None or offset >= self.plan.shape[0]
        if dilatory:
            action = self.model.noop
            self.dilatory_ticks += 1
        else:
            action = int(self.plan[offset])
        self.belief = self._step(self.belief, action)
        self._since_anchor.append(action)
        command = Command(rover=self.session, sequence=sequence, action=action)
        self.next_sequence += 1
        return TickAction(
            command=command, dilatory=dilatory, missed_phase=missed_phase, plan=planned
        )

    def _step(self, belief: np.ndarray, action: int) -> np.ndarray:
        """
        Return ``belief`` one action later, renormalised to sum to 1.

        A model's rows may sum to 1 within 1e-9 (a file's rounded probabilities): unnormalised,
        the total drifted that much per tick, and after about 1000 ticks without a check-in
        planning from the belief refused it (its sum off by more than 1e-6).
        """
        stepped = self._pushed[action] @ belief
        return stepped / stepped.sum()
