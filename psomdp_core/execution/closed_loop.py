"""
The closed loop without messages: the rover's executive driving the satellite's end directly.

The same three parts as the nodes — :class:`~psomdp_core.execution.executive.RoverExecutive`,
:class:`~psomdp_core.execution.checkin_protocol.SatelliteLink` and
:class:`~psomdp_core.execution.simulation.SimulatedWorld` — with every command and check-in
handed over at once, so the returns of the loop (passes missed or late included) can be
measured over many episodes: ``psomdp simulate`` and the benchmark run it.
"""

from __future__ import annotations

from dataclasses import dataclass
import math
from typing import Sequence

import numpy as np
from psomdp_core.execution.checkin_protocol import miss_generator, SatelliteLink
from psomdp_core.execution.executive import CONTINUE, RoverExecutive
from psomdp_core.execution.simulation import SimulatedWorld
from psomdp_core.model import PSOMDP
from psomdp_core.validation import validated_count

ROVER_SESSION, SATELLITE_SESSION = 1, 2
Z_95 = 1.959963984540054  # the standard normal's 97.5 % quantile


@dataclass(frozen=True)
class ClosedLoopRun:
    """
    Episodes of the loop and what both ends counted.

    ``returns`` holds each episode's return (the one of :mod:`~psomdp_core.execution.simulation`)
    and ``reached`` whether it reached a goal. The satellite counted ``missed_passes`` and
    ``late_passes``; the rover counted ``rover_missed_passes`` (passes whose check-in had not
    come by the deadline), ``rover_late_passes`` (check-ins used after it), ``dilatory_ticks``
    (no-ops while waiting) and ``belief_plans`` (sequences planned from the belief).
    """

    returns: np.ndarray
    reached: np.ndarray
    missed_passes: int
    late_passes: int
    rover_missed_passes: int
    rover_late_passes: int
    dilatory_ticks: int
    belief_plans: int

    @property
    def mean(self) -> float:
        """Return the mean return over the episodes."""
        return float(self.returns.mean())

    @property
    def half_width(self) -> float:
        """
        Return the 95 % confidence half-width of the mean return (normal approximation).

        The deviation is taken of the returns scaled to at most 1 in size: squared, returns
        near the largest a model allows (``psomdp_core.model.VALUE_LIMIT``) overflowed to inf.
        """
        if self.returns.size < 2:
            return math.inf
        scale = float(np.abs(self.returns).max()) or 1.0
        deviation = scale * float((self.returns / scale).std(ddof=1))
        return Z_95 * deviation / math.sqrt(self.returns.size)


def run_closed_loop(
    model: PSOMDP,
    phase_plans: Sequence[np.ndarray],
    phase_values: np.ndarray,
    start_state: int,
    goal_states: Sequence[int],
    episodes: int,
    seed: int,
    max_ticks: int = 1000,
    miss_probability: float = 0.0,
    pass_delay: int = 0,
    on_missed_pass: str = CONTINUE,
    checkin_grace: int = 0,
) -> ClosedLoopRun:
    """
    Run ``episodes`` episodes of the rover and the satellite on ``model`` from ``start_state``.

    The dynamics draw from ``numpy.random.default_rng(seed)``, the misses from
    :func:`~psomdp_core.execution.checkin_protocol.miss_generator` of the same seed, as in
    the satellite node. A bad argument raises ValueError naming it.
    """
    episodes = validated_count('episodes', episodes)
    world = SimulatedWorld(
        model, start_state, goal_states, np.random.default_rng(seed), max_ticks, episodes
    )
    link = SatelliteLink(
        world, SATELLITE_SESSION, miss_probability, pass_delay, miss_generator(seed)
    )
    rover = RoverExecutive(
        model, phase_plans, phase_values, ROVER_SESSION, on_missed_pass, checkin_grace
    )
    rover.receive(link.request(rover.request()))
    returns, reached = [], []
    while world.finished_episodes < episodes:
        outcome = link.command(rover.next_action().command)
        if outcome.step.finished is not None:
            returns.append(outcome.step.finished.discounted_return)
            reached.append(outcome.step.finished.reached)
        if outcome.checkin is not None:
            rover.receive(outcome.checkin)
    return ClosedLoopRun(
        returns=np.array(returns),
        reached=np.array(reached, dtype=bool),
        missed_passes=link.missed_passes,
        late_passes=link.late_passes,
        rover_missed_passes=rover.missed_passes,
        rover_late_passes=rover.late_passes,
        dilatory_ticks=rover.dilatory_ticks,
        belief_plans=rover.belief_plans,
    )
