"""
Policy and value iteration on the (phase, state) MDP of a pass schedule, with certificates.

With check-ins after gaps g_0, …, g_{m−1} (cyclic), the values are one function per phase,
``U_i(s) = max_σ R^{g_i,γ}(s, σ) + γ^{g_i} Σ_{s'} T^{g_i}(s' | s, σ) U_{i+1 mod m}(s')``
over sequences σ of g_i actions: Eq. (4) with the period depending on the phase (a single
gap κ is Eq. (4) itself). It is the MDP over (phase, state) pairs whose action in phase i
is a g_i-sequence; its Bellman operator B contracts by ``c = max_i γ^{g_i} = γ^{min gap}``.

:func:`policy_iteration` is Howard's algorithm for any improvement step: the naive solver's
steps maximise over every sequence, branch and bound's search prefixes (Section V). Both
share the loop, the switching rule, the round-off floor (:func:`round_off`) and the error
bound ``‖V − U*‖∞ ≤ ‖BV − V‖∞ / (1 − c)``.
"""

from __future__ import annotations

from dataclasses import dataclass
import time
from typing import Callable, Optional, Protocol, Tuple

import numpy as np

from psomdp_core.progress import ProgressCallback, ProgressReport, ROUND_END

ROUNDING = 64 * np.finfo(np.float64).eps
"""The round-off of computed values, relative to the largest of them plus one: 64 ulps."""


def round_off(values: np.ndarray) -> float:
    """Return the round-off of computing ``values``: 64 ulps of the largest (plus one)."""
    return ROUNDING * (float(np.max(np.abs(values))) + 1.0)


def switching_slack(margin: float, values: np.ndarray) -> float:
    """
    Return by how much a backup must beat ``values`` to switch a plan: ``margin`` or more.

    Never below the round-off of the values, which rules out cycling on ties and round-off
    whatever the margin.
    """
    return max(margin, round_off(values))


@dataclass(frozen=True)
class Improvement:
    """
    What an improvement step found for the values V (m, S) of the current plans.

    ``best_values[i, s]``: the best backup of ``V[i + 1 mod m]`` over the g_i-sequences of
    phase i it looked at, and ``best_choices[i][s]`` one attaining it (in whatever form the
    plans' ``switch`` takes); the best backup over *every* sequence is at most
    ``shortfall`` above ``best_values`` (0 for a step that looks at all of them).
    ``searched`` is how many (phase, state) pairs the step searched, None for a step that
    looks at every sequence of every pair.
    """

    best_values: np.ndarray
    best_choices: Tuple[np.ndarray, ...]
    shortfall: float = 0.0
    searched: Optional[int] = None


ImprovementStep = Callable[[np.ndarray, float, int], Improvement]
"""``step(values, slack, round)`` returns the improvement of the values (m, S), with switching
slack ``slack`` (which a step may use to prune), in policy-iteration round ``round``."""


class CurrentPlans(Protocol):
    """The plans of every (phase, state) that policy iteration evaluates and switches."""

    def evaluate(self) -> np.ndarray:
        """Return the exact values (m, S) of the current plans."""

    def switch(self, improving: np.ndarray, improvement: Improvement) -> None:
        """Switch to ``improvement``'s choices where ``improving`` (m, S) is True."""


@dataclass(frozen=True)
class Converged:
    """
    The result of policy or value iteration.

    ``values`` (m, S) are the values it ended with, ``improvement`` its last improvement step,
    ``iterations`` the rounds it ran and ``error_bound`` the certified bound on ``‖V − U*‖∞``,
    U* being the fixed point of the Bellman operator B it iterated.
    """

    values: np.ndarray
    improvement: Improvement
    iterations: int
    error_bound: float


def policy_iteration(
    plans: CurrentPlans,
    improve: ImprovementStep,
    contraction: float,
    margin: float,
    max_iterations: int,
    progress: Optional[ProgressCallback] = None,
    name: str = 'policy iteration',
    started: Optional[float] = None,
) -> Converged:
    """
    Run Howard's policy iteration: evaluate ``plans``, ``improve``, report, switch, until stable.

    A (phase, state) switches only when its best backup beats its value by more than
    :func:`switching_slack` of ``margin``. On exit no backup the step found beats the values
    by more than the slack, and ``BV`` lies between the best backups found and ``shortfall``
    above them, which bounds ``‖BV − V‖∞``; the reported error bound is that plus the
    round-off of the values, over ``1 − contraction`` (the modulus ``γ^{min gap}`` of B).
    ``progress`` gets a report named ``name`` at the end of every round: the pairs improving,
    those the step searched and the step's seconds. Its seconds are counted from ``started``
    (a ``time.perf_counter()`` reading, by default the call's): an improvement step that
    reports too passes its own origin, so that the seconds of all the reports never decrease.
    It raises RuntimeError after ``max_iterations`` rounds without convergence.
    """
    started = time.perf_counter() if started is None else started
    for iteration in range(1, max_iterations + 1):
        values = plans.evaluate()
        slack = switching_slack(margin, values)
        step_started = time.perf_counter()
        improvement = improve(values, slack, iteration)
        improving = improvement.best_values > values + slack
        if progress is not None:
            now = time.perf_counter()
            progress(
                ProgressReport(
                    name,
                    ROUND_END,
                    iteration,
                    now - started,
                    improving=int(improving.sum()),
                    searched=improvement.searched,
                    searchable=values.size,
                    step_seconds=now - step_started,
                )
            )
        if not improving.any():
            break
        plans.switch(improving, improvement)
    else:
        raise RuntimeError(f'{name} did not converge in {max_iterations} iterations')
    # The best backup over every sequence lies in [best, best + shortfall].
    above = float(np.max(improvement.best_values - values)) + improvement.shortfall
    below = float(np.max(values - improvement.best_values))
    error_bound = (max(above, below) + round_off(values)) / (1.0 - contraction)
    return Converged(values, improvement, iteration, error_bound)


def value_iteration(
    improve: Callable[[np.ndarray], Improvement],
    initial_values: np.ndarray,
    contraction: float,
    tolerance: float,
    max_iterations: int = 100000,
    name: str = 'value iteration',
) -> Converged:
    """
    Solve by value iteration ``V ← BV`` until the certified error is within ``tolerance``.

    ``improve`` is an exact improvement step (its best backups are BV).
    The certified error is ``c/(1−c)·‖ΔV‖∞`` for the contraction c; the iteration also stops
    when ``‖ΔV‖∞`` is down to the round-off of the values, whichever comes first. It raises
    RuntimeError after ``max_iterations`` sweeps without either.
    """
    values = np.asarray(initial_values, dtype=np.float64).copy()
    for iteration in range(1, max_iterations + 1):
        improvement = improve(values)
        change = float(np.max(np.abs(improvement.best_values - values)))
        values = improvement.best_values
        error = contraction / (1.0 - contraction) * change if contraction > 0 else 0.0
        rounding = round_off(values)
        if error <= tolerance or change <= rounding:
            break
    else:
        raise RuntimeError(f'{name} did not converge in {max_iterations} iterations')
    return Converged(values, improvement, iteration, error + rounding / (1.0 - contraction))
