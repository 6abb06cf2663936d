"""
Solving new worlds in the background while the rover keeps running (a live map or goal).

A node that receives a new map or goal asks for a solve; one worker thread solves it (the
policy cache first, else branch and bound: :func:`psomdp_core.files.policy_cache.load_or_solve`)
while the node keeps serving check-ins and ticks with the plan it has. The node picks the
result up at its next check-in (:meth:`BackgroundSolver.take`), so a new plan always starts
at a check-in, as every plan does (Definition 1). Requests supersede each other: the newest
one is solved next and is the only one delivered; a solve still running when a newer request
arrives is finished (numpy cannot be interrupted) and dropped.

The worker is a daemon thread, so a node that shuts down mid-solve exits at once.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
import threading
import time
from typing import Callable, Optional, Union

from psomdp_core.execution.checkin_protocol import ModelIdentity
from psomdp_core.files.policy_cache import CachedPolicy, load_or_solve
from psomdp_core.maps.gridworld import GridWorld
from psomdp_core.progress import ProgressCallback, ProgressReport
from psomdp_core.solvers.forked_workers import blas_thread_limiter

PolicyFile = Callable[[GridWorld], Optional[Path]]
SOLVE_ERRORS = (Exception,)
"""The errors a background solve is caught failing with: any a world makes it raise, so the
worker never dies of one; :meth:`BackgroundSolver.take` raises it instead."""


@dataclass(frozen=True)
class SolvedWorld:
    """
    A world solved in the background, with its policy and why it was asked for.

    ``cached`` is the policy with its source and solve seconds; ``reason`` says what asked
    for the solve (a new map or goal).
    """

    world: GridWorld
    cached: CachedPolicy
    reason: str


@dataclass(frozen=True)
class SolveProgress:
    """The solve running now: why, and for how many seconds so far."""

    reason: str
    seconds: float


class _Unwanted(Exception):
    """Ends a background solve whose result is no longer wanted (closed, or superseded)."""


@dataclass(frozen=True)
class _Request:
    number: int
    world: GridWorld
    reason: str


class BackgroundSolver:
    """
    One worker thread solving the newest requested world.

    ``policy_file(world)`` names the policy cache of a world (None for no cache); ``progress``
    receives the solver's progress reports (:mod:`psomdp_core.progress`), on the worker thread.
    A solve whose result is no longer wanted — a newer request came, or the solver was
    closed — stops at its next report (the end of a policy-iteration round or of a searched
    prefix level) instead of running to its end.
    """

    def __init__(
        self, policy_file: Optional[PolicyFile] = None, progress: Optional[ProgressCallback] = None
    ) -> None:
        self._policy_file = policy_file or (lambda world: None)
        self._progress = progress
        self._condition = threading.Condition()
        self._requested = 0  # number of the newest request
        self._queued: Optional[_Request] = None
        self._running: Optional[_Request] = None
        self._started = 0.0
        self._finished: Optional[Union[SolvedWorld, Exception]] = None
        self._closed = False
        self._thread = threading.Thread(target=self._work, name='psomdp-solver', daemon=True)
        self._thread.start()

    def request(self, world: GridWorld, reason: str) -> None:
        """
        Solve ``world`` next, superseding every earlier request not yet taken.

        A world the same as the one being solved, waiting to be or solved and not yet taken
        (the same model, its cells in the same places) leaves that solve alone: a map
        republished every few seconds, as slam_toolbox does, restarted the solve each time,
        and one slower than the stream never finished.
        """
        identity = ModelIdentity.of_world(world)
        with self._condition:
            if self._closed:
                return
            latest = self._queued or self._running
            if latest is not None and latest.number == self._requested:
                if ModelIdentity.of_world(latest.world) == identity:
                    return
            elif isinstance(self._finished, SolvedWorld):  # solved, not taken yet
                if ModelIdentity.of_world(self._finished.world) == identity:
                    return
            self._requested += 1
            self._queued = _Request(self._requested, world, reason)
            self._finished = None
            self._condition.notify_all()

    @property
    def pending(self) -> bool:
        """Return whether a requested world is not solved yet."""
        with self._condition:
            return self._queued is not None or self._running is not None

    @property
    def ready(self) -> bool:
        """Return whether a solved world (or a failure) waits to be taken."""
        with self._condition:
            return self._finished is not None

    @property
    def failed(self) -> bool:
        """Return whether what waits to be taken is a failure (then :meth:`take` raises it)."""
        with self._condition:
            return isinstance(self._finished, Exception)

    def progress(self) -> Optional[SolveProgress]:
        """Return the solve running now, or None."""
        with self._condition:
            if self._running is None:
                return None
            return SolveProgress(self._running.reason, time.monotonic() - self._started)

    def take(self) -> Optional[SolvedWorld]:
        """
        Return the newest request's solved world once it is ready (once), else None.

        A solve that failed raises its exception here (once).
        """
        with self._condition:
            finished, self._finished = self._finished, None
        if isinstance(finished, Exception):
            raise finished
        return finished

    def wait(self, timeout: float) -> bool:
        """Wait until nothing is pending or ``timeout`` seconds pass; return whether nothing is."""
        deadline = time.monotonic() + timeout
        with self._condition:
            while self._queued is not None or self._running is not None:
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self._closed:
                    return False
                self._condition.wait(remaining)
            return True

    def close(self) -> None:
        """
        Stop: the running solve (if any) stops at its next progress report and is dropped.

        Later requests are ignored.
        """
        with self._condition:
            self._closed = True
            self._queued = None
            self._condition.notify_all()

    def _work(self) -> None:
        while True:
            with self._condition:
                while self._queued is None and not self._closed:
                    self._condition.wait()
                if self._closed:
                    return
                job, self._queued = self._queued, None
                self._running, self._started = job, time.monotonic()
            outcome = self._solve(job)
            with self._condition:
                self._running = None
                if job.number == self._requested and not self._closed:
                    self._finished = outcome
                self._condition.notify_all()

    def _solve(self, job: _Request) -> Union[SolvedWorld, Exception, None]:
        """Return ``job``'s solved world or its failure; None when it stopped unwanted."""

        def progress(report: ProgressReport) -> None:
            with self._condition:
                if self._closed or job.number != self._requested:
                    raise _Unwanted
            if self._progress is not None:
                self._progress(report)

        try:
            world = job.world
            path = self._policy_file(world)
            # One core: numpy's BLAS started a thread of its own beside this one (two cores busy).
            with blas_thread_limiter()(1):
                cached = load_or_solve(world.model, path, world.cells, progress=progress)
        except _Unwanted:
            return None
        except SOLVE_ERRORS as error:
            return error
        return SolvedWorld(world=job.world, cached=cached, reason=job.reason)
