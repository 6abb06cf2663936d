"""
The check-in protocol between rover and satellite, without ROS: records and the satellite's end.

Every node run is a *session*, a random positive integer drawn at start-up, so a restarted
node is a new session and everything addressed to its predecessor can be told apart.

* The rover numbers its commands 0, 1, 2, … (:class:`Command`) and acts only on a
  check-in that names its own session. Until it has one it sends a
  :class:`CheckinRequest` (its session, the sequence number of its next command, the model
  it runs) and issues nothing.
* A :class:`CheckinReport` is one observation of the rover's cell: the satellite's
  session and its check-in number, the rover session whose commands the satellite applies,
  ``follows`` — the sequence number of the last command applied before the observation —
  how many of that rover's commands never arrived, and the model the satellite runs
  (κ, γ and the fingerprint of T, R, γ). With ``follows`` the rover knows exactly which of
  its commands come after the observation, whatever was lost, duplicated or delayed.
* :class:`SatelliteLink` is the satellite's end (the rover's is
  :class:`psomdp_core.execution.executive.RoverExecutive`): it applies the commands of the rover it
  serves in sequence order to a :class:`psomdp_core.execution.simulation.SimulatedWorld`, counts
  gaps as lost and drops duplicates, late arrivals and other sessions' commands; it checks
  the rover in at every pass of the schedule (every κ applied commands for a periodic model,
  Definition 1) and at once for a rover that asks. Each check-in says the phase of its pass.
* Passes can be simulated lost or slow: each pass is missed with ``miss_probability``
  (drawn from its own generator, so the dynamics draw the same numbers whatever is missed),
  and a check-in is published ``pass_delay`` applied commands after its observation. The pass
  that starts a new episode (the rover put back at the start) is never missed nor delayed: the
  rover could not know it had been moved.

The check-in times follow Definition 1 in commands applied: the world advances one tick
per command it receives.
"""

from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass
import hashlib
import secrets
from typing import Deque, List, Optional, Tuple, TYPE_CHECKING

import numpy as np
from psomdp_core.execution.simulation import SimulatedWorld, WorldStep
from psomdp_core.model import PSOMDP
from psomdp_core.validation import validated_count, validated_probability

if TYPE_CHECKING:  # a map's world; the protocol itself needs no maps
    from psomdp_core.maps.gridworld import GridWorld

NO_ROVER = 0  # the rover session of a check-in that follows no rover's commands
NO_COMMAND = -1  # ``follows`` before any command of the rover was applied
FINGERPRINT_DIGITS = 13  # fingerprint hex digits in messages: 52 bits, exact in a double

# Why a message was not used; the counters of both ends are keyed by these.
DUPLICATE = 'duplicate'  # a check-in or command already handled (or older than one handled)
OTHER_SESSION = 'other session'  # addressed to, or sent by, another session than the current one
MISMATCH = 'model mismatch'  # sent by a node that runs another map, κ or γ
INVALID = 'invalid'  # a cell outside the map, an action out of range, a command never issued
PREVIOUS_WORLD = 'previous world'  # a check-in of the world the rover has just switched from
TOO_FAR_AHEAD = 'too far ahead'  # a command numbered more than MAX_COMMAND_GAP past the last one
MAX_COMMAND_GAP = 1000
"""The most commands of the served rover that may be lost between two the satellite applies. A
command numbered further ahead is dropped (``TOO_FAR_AHEAD``): one forged command numbered 2^62
made every real command look old, for good. A real outage longer than that is caught up by the
rover's request after its missed passes, which sets the count right
(:data:`psomdp_core.execution.rover_runtime.RESYNC_MISSED_PASSES`). A forged command or request
less far ahead is taken for a real one: the real commands look old for at most that many."""
MISS_STREAM = 1  # the misses draw from seed sequence (seed, MISS_STREAM), the dynamics from seed


def miss_generator(seed: int) -> np.random.Generator:
    """Return the generator of the missed passes for a simulation seeded with ``seed``."""
    return np.random.default_rng([seed, MISS_STREAM])


class ModelMismatchError(ValueError):
    """
    Raised when a peer runs another model; ``differences`` lists what differs, one phrase each.

    The message is the differences joined by '; '.
    """

    def __init__(self, differences: List[str]) -> None:
        super().__init__('; '.join(differences))
        self.differences = list(differences)


class MalformedMessageError(ValueError):
    """
    Raised for a protocol message that cannot be read.

    A field is missing, not finite or not an integer, or out of its range.
    """


LARGEST_SESSION = 2**31 - 1  # sessions are 1 … LARGEST_SESSION (NO_ROVER, 0, is none)


def new_session() -> int:
    """Return a random session number for a run of a node (positive, exact as a double)."""
    return secrets.randbelow(LARGEST_SESSION) + 1


@dataclass(frozen=True)
class ModelIdentity:
    """
    What both nodes must agree on: κ, γ and the model fingerprint (T, R, γ), shortened.

    ``kappa`` is the length of the check-in cycle: κ, or the sum of the gaps of a schedule of
    several (whose fingerprint covers the gaps themselves). The fingerprint of a world on a map
    covers where its cells lie too (:meth:`of_world`).
    """

    kappa: int
    discount: float
    fingerprint: int

    @classmethod
    def of(cls, model: PSOMDP, placement: bytes = b'') -> 'ModelIdentity':
        """
        Return the identity of ``model``, its cells placed as ``placement`` says.

        ``placement`` (e.g. :meth:`~psomdp_core.maps.gridworld.GridWorld.placement`) enters
        the fingerprint where it is given.
        """
        fingerprint = model.fingerprint()
        if placement:
            fingerprint = hashlib.sha256(fingerprint.encode() + placement).hexdigest()
        return cls(sum(model.schedule), model.discount, int(fingerprint[:FINGERPRINT_DIGITS], 16))

    @classmethod
    def of_world(cls, world: 'GridWorld') -> 'ModelIdentity':
        """
        Return the identity of ``world`` (a GridWorld): its model and where its cells lie.

        A map grown by a border of unknown cells, or moved, has the model of the one before,
        but not its cells: the rover read the satellite's (row, col) in another grid, one cell
        off, or dropped every check-in as invalid.
        """
        return cls.of(world.model, world.placement())

    def differences(self, other: 'ModelIdentity') -> List[str]:
        """Return what differs between this (here) and ``other`` (the peer), one phrase each."""
        differences = []
        if other.kappa != self.kappa:
            differences.append(f'kappa {other.kappa} there, {self.kappa} here')
        if other.discount != self.discount:
            differences.append(f'discount {other.discount} there, {self.discount} here')
        if other.fingerprint != self.fingerprint:
            differences.append(
                f'model fingerprint {other.fingerprint:013x} there, {self.fingerprint:013x} here '
                '(another map or placement of its cells, rewards, discount or checkin_schedule)'
            )
        return differences


@dataclass(frozen=True)
class Command:
    """Command number ``sequence`` of rover session ``rover``: one ``action``, one world tick."""

    rover: int
    sequence: int
    action: int


@dataclass(frozen=True)
class CheckinRequest:
    """
    The request of a rover without a check-in of its own for one.

    ``rover`` is its session, ``next_sequence`` the number of its next command and
    ``identity`` the model it runs.
    """

    rover: int
    next_sequence: int
    identity: ModelIdentity


@dataclass(frozen=True)
class CheckinReport:
    """
    One observation of the rover: ``state`` after command ``follows`` of session ``rover``.

    ``state`` is None when the reported cell is not a state of the receiver's map; ``phase``
    is the phase of the schedule of the pass (0 for a check-in that answers a request: the
    schedule restarts there).
    """

    satellite: int
    index: int
    rover: int
    follows: int
    lost_commands: int
    identity: ModelIdentity
    state: Optional[int]
    phase: int = 0


@dataclass(frozen=True)
class CommandOutcome:
    """
    What the satellite did with a command: applied it (``step``) or dropped it (``dropped``).

    ``lost`` counts the commands of the rover skipped by this one (sequence gaps);
    ``checkin`` is the check-in to publish after it, if one is due; ``missed_pass`` says a
    pass came after it and was missed (nothing observed); ``observed`` is the check-in a pass
    after it observed, published now (``checkin``) or ``pass_delay`` commands later.
    """

    step: Optional[WorldStep] = None
    checkin: Optional[CheckinReport] = None
    dropped: Optional[str] = None
    lost: int = 0
    missed_pass: bool = False
    observed: Optional[CheckinReport] = None


class SatelliteLink:
    """
    The satellite's end of the protocol over one simulated world.

    ``received`` counts the commands that arrived; ``rover`` is the session served
    (NO_ROVER until a rover asks), ``last_applied`` the sequence number of its last handled
    command (applied, or dropped as invalid), ``lost_commands`` how many of its commands
    never arrived, ``dropped`` the commands not applied, by reason, and ``checkin`` the
    latest check-in published. ``missed_passes`` counts the passes it did not publish,
    ``late_passes`` the ones published ``pass_delay`` > 0 commands after their observation. A
    check-in still held back when an episode starts or a request is answered is dropped
    unpublished: its pass counts as missed, not late, and its number goes to the next one (no
    rover saw it, so none counts it lost).
    ``miss_rng`` draws the misses (required when ``miss_probability`` > 0). ``first_checkin``
    is the number of its first check-in: a link that takes over from another of the same
    session (a world switch) continues its numbering, ``next_checkin``, since a rover takes a
    check-in numbered like one it has as a copy of that one. ``identity`` is the model it
    answers for (default: ``ModelIdentity.of(world.model)``; a map's world names its cells'
    placement too, :meth:`ModelIdentity.of_world`).
    """

    def __init__(
        self,
        world: SimulatedWorld,
        session: int,
        miss_probability: float = 0.0,
        pass_delay: int = 0,
        miss_rng: Optional[np.random.Generator] = None,
        first_checkin: int = 0,
        identity: Optional[ModelIdentity] = None,
    ) -> None:
        if session <= NO_ROVER:
            raise ValueError(f'session must be a positive integer, got {session!r}')
        self.miss_probability = validated_probability('miss_probability', miss_probability)
        self.pass_delay = validated_count('pass_delay', pass_delay, minimum=0)
        if self.miss_probability > 0 and miss_rng is None:
            raise ValueError('a miss_probability above 0 needs a miss_rng to draw the misses')
        self.world = world
        self.session = session
        self.identity = ModelIdentity.of(world.model) if identity is None else identity
        self.rover = NO_ROVER
        self.received = 0
        self.last_applied = NO_COMMAND
        self._counted_by_request = False  # last_applied set by a request, no command since
        self.lost_commands = 0
        self.missed_passes = 0
        self.late_passes = 0
        self.dropped: Counter = Counter()
        self._miss_rng = miss_rng
        self.next_checkin = validated_count('first_checkin', first_checkin, minimum=0)
        # Observed check-ins not yet published: (world tick to publish at, episode, report).
        self._pending: Deque[Tuple[int, int, CheckinReport]] = deque()
        self.checkin = self._observe(phase=0)

    def _observe(self, phase: int) -> CheckinReport:
        """Return the next check-in: the rover's cell now, after the last applied command."""
        report = CheckinReport(
            satellite=self.session,
            index=self.next_checkin,
            rover=self.rover,
            follows=self.last_applied,
            lost_commands=self.lost_commands,
            identity=self.identity,
            state=self.world.state,
            phase=phase,
        )
        self.next_checkin += 1
        return report

    def request(self, request: CheckinRequest) -> CheckinReport:
        """
        Return the check-in that answers ``request``: a new one that serves its rover from now on.

        A repeated request (its rover already served, nothing applied since) gets the same
        check-in again, as does any request of the rover served that does not name a command
        more than one past the last handled, ``last_applied`` (in step; or it overtook the
        command before it; or it is older than commands handled since, or than another
        request): nothing changes, and the count of handled commands never goes back — except
        past a request more than ``MAX_COMMAND_GAP`` ahead with no command handled since, a
        forged one. A request further ahead (the rover's commands were lost or refused as too
        far ahead) is answered after command ``next_sequence`` − 1, the commands between
        counted lost (at most ``MAX_COMMAND_GAP``; those still on their way are dropped when
        they come).
        It raises ModelMismatchError naming the differences when the rover runs another model,
        and MalformedMessageError for a negative ``next_sequence``. The answer is never missed
        or delayed, and check-ins still held back are dropped.
        """
        differences = self.identity.differences(request.identity)
        if differences:
            raise ModelMismatchError(differences)
        if request.next_sequence < 0:
            raise MalformedMessageError(f'next_sequence must be >= 0, got {request.next_sequence}')
        follows = request.next_sequence - 1
        if request.rover == self.rover:
            forged_ahead = (
                self._counted_by_request and self.last_applied - follows > MAX_COMMAND_GAP
            )
            if follows <= self.last_applied + 1 and not forged_ahead:
                return self.checkin
            self.lost_commands += min(MAX_COMMAND_GAP, max(0, follows - self.last_applied))
        else:
            self.rover = request.rover
            self.lost_commands = 0
        self.last_applied = follows
        self._counted_by_request = True
        self._drop_held_back()
        self.world.reanchor()
        self.checkin = self._observe(phase=0)
        return self.checkin

    def command(self, command: Command) -> CommandOutcome:
        """Apply ``command`` if it is the served rover's and newer than the last applied one."""
        self.received += 1
        if command.rover != self.rover or self.rover == NO_ROVER:
            return self._drop(OTHER_SESSION)
        if command.sequence <= self.last_applied:
            return self._drop(DUPLICATE)
        lost = command.sequence - self.last_applied - 1
        if lost > MAX_COMMAND_GAP:
            return self._drop(TOO_FAR_AHEAD)
        self._counted_by_request = False
        self.lost_commands += lost
        self.last_applied = command.sequence  # handled: a later copy is a duplicate
        if not 0 <= command.action < self.world.model.num_actions:
            return self._drop(INVALID, lost)
        step = self.world.apply(command.action)
        missed = step.checkin_state is not None and not self._pass(step)
        observed = self._pending[-1][2] if step.checkin_state is not None and not missed else None
        checkin = None
        if self._pending and self._pending[0][0] <= self.world.total_ticks:
            checkin = self.checkin = self._pending.popleft()[2]
        return CommandOutcome(
            step=step, checkin=checkin, lost=lost, missed_pass=missed, observed=observed
        )

    def _pass(self, step: WorldStep) -> bool:
        """
        Observe at a pass unless it is missed; hold the check-in back ``pass_delay`` ticks.

        The pass that starts a new episode is published at once, and the previous episode's
        check-ins still held back are dropped (the rover would take them for stale ones).
        Return whether the rover was observed.
        """
        may_miss = not step.new_episode and self.miss_probability > 0
        if may_miss and self._miss_rng.random() < self.miss_probability:
            self.missed_passes += 1
            self.world.retract_checkin(step.episode)
            return False
        delay = 0 if step.new_episode else self.pass_delay
        if step.new_episode:
            self._drop_held_back()
        self.late_passes += delay > 0
        publish_at = self.world.total_ticks + delay
        self._pending.append((publish_at, step.episode, self._observe(step.checkin_phase)))
        return True

    def _drop_held_back(self) -> None:
        """Drop the check-ins held back, unpublished: missed passes, their numbers reused."""
        if self._pending:
            self.late_passes -= len(self._pending)
            self.missed_passes += len(self._pending)
            self.next_checkin = self._pending[0][2].index
            for _, episode, _ in self._pending:
                self.world.retract_checkin(episode)
            self._pending.clear()

    def _drop(self, reason: str, lost: int = 0) -> CommandOutcome:
        self.dropped[reason] += 1
        return CommandOutcome(dropped=reason, lost=lost)
