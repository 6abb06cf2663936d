"""
The rover's executive, without ROS: check-ins in, one command per tick out, the belief.

The rover commits to ``π(cell)`` at each check-in (Definition 1) and issues one command
per tick. It is the rover's end of :mod:`psomdp_core.execution.checkin_protocol`: it acts only on
check-ins that name its own session, tells fresh ones from duplicates and stale ones by
the satellite's session and check-in number, and knows from ``follows`` which of its
commands were issued after the observation: the belief is the observed cell propagated
with T through exactly those (Definitions 2–3).

The next check-in is due after command ``follows + κ``. When the plan has run out and it
has not arrived (a late or missed pass), the rover issues the no-op — the dilatory
behaviour of Section V — and counts the tick. A late check-in's plan starts at once and
runs until the next check-in is due, so every command issued between the observation and
its receipt is a no-op and the observed cell is still the rover's cell when the plan starts.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from typing import List, Optional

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
from psomdp_core.validation import validated_plans


@dataclass(frozen=True)
class AcceptedCheckin:
    """An accepted check-in: how many commands the rover issued after the observation, the plan."""

    report: CheckinReport
    lateness: int
    plan: np.ndarray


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
    """The command of one tick; ``dilatory`` when it is a no-op waiting for a check-in."""

    command: Command
    dilatory: bool

    @property
    def action(self) -> int:
        return self.command.action


class RoverExecutive:
    """
    Executes κ-step plans between check-ins of its own and tracks the belief over states.

    ``plans[s]`` (S, κ) is the plan to start after a check-in in state s; the model's no-op
    is issued while waiting. ``session`` identifies this run of the rover.
    """

    def __init__(self, model: PSOMDP, plans: np.ndarray, session: int) -> None:
        plans = validated_plans(plans, model.num_states, model.kappa, model.num_actions)
        if model.noop is None:
            raise ValueError('the rover needs a model with a no-op action to wait for check-ins')
        if session <= NO_ROVER:
            raise ValueError(f'session must be a positive integer, got {session!r}')
        self.model = model
        self.plans = plans.astype(np.int64)
        self.kappa = model.kappa
        self.identity = ModelIdentity.of(model)
        self.session = session
        self.next_sequence = 0
        self.received = 0  # check-ins handled, accepted or not
        self.last_received: Optional[CheckinReport] = None
        self.checkins = 0
        self.dilatory_ticks = 0
        self.lost_checkins = 0
        self.lost_commands = 0  # of this session, as the satellite last reported
        self.lateness = 0  # of the last accepted check-in, in commands
        self.dropped: Counter = Counter()
        self.anchor: Optional[CheckinReport] = None  # the last accepted check-in, while it holds
        self.belief: Optional[np.ndarray] = None
        self.plan: Optional[np.ndarray] = None
        self._plan_position = 0
        self._since_anchor: List[int] = []  # actions of commands anchor.follows + 1, …

    @property
    def started(self) -> bool:
        """Whether the rover has a check-in of its own to act on."""
        return self.anchor is not None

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
        Let go of the current check-in: the rover acts again after a fresh one of its own.

        What a rover does after a pause: its plan may be stale, so it asks (see ``request``).
        Counters and belief stay.
        """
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
        anchor = self.anchor
        return (
            anchor is not None
            and report.satellite == anchor.satellite
            and report.index <= anchor.index
        )

    def _issued_after(self, follows: int) -> Optional[List[int]]:
        """
        Return the actions of commands follows + 1, … issued so far.

        None if unknown or not issued.
        """
        if follows >= self.next_sequence:
            return None
        if follows == self.next_sequence - 1:
            return []
        if self.anchor is None or follows < self.anchor.follows:
            return None
        return self._since_anchor[follows - self.anchor.follows:]

    def _accept(self, report: CheckinReport, late_actions: List[int]) -> AcceptedCheckin:
        anchor = self.anchor
        if anchor is not None and report.satellite == anchor.satellite:
            self.lost_checkins += report.index - anchor.index - 1
        belief = np.zeros(self.model.num_states)
        belief[report.state] = 1.0
        for action in late_actions:
            belief = self._step(belief, action)
        self.belief = belief
        self.anchor = report
        self._since_anchor = list(late_actions)
        self.plan = self.plans[report.state]
        self._plan_position = 0
        self.checkins += 1
        self.lateness = len(late_actions)
        self.lost_commands = report.lost_commands
        return AcceptedCheckin(report=report, lateness=self.lateness, plan=self.plan)

    def next_action(self) -> Optional[TickAction]:
        """
        Return the command of this tick (None without a check-in of its own).

        Advances the belief.
        """
        if self.anchor is None:
            return None
        dilatory = self.next_sequence > self.anchor.follows + self.kappa
        if dilatory:
            action = self.model.noop
            self.dilatory_ticks += 1
        else:
            action = int(self.plan[self._plan_position])
            self._plan_position += 1
        self.belief = self._step(self.belief, action)
        self._since_anchor.append(action)
        command = Command(rover=self.session, sequence=self.next_sequence, action=action)
        self.next_sequence += 1
        return TickAction(command=command, dilatory=dilatory)

    def _step(self, belief: np.ndarray, action: int) -> np.ndarray:
        return self.model.transitions[action].T @ belief
