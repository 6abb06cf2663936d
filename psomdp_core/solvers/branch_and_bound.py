"""
Branch and bound over action prefixes (Section V, Algorithm 1), inside policy iteration.

The paper's Algorithm 1 prunes prefixes with bounds on U* — an extra-check-in relaxation
above, a restricted-suffix process below — whose gap compounds over the infinite horizon.
Here the same level-by-level search is the *improvement step of policy iteration*
(:mod:`psomdp_core.solvers.prefix_search`): for the current plans π with exactly evaluated
values V = V^π it finds each state's best κ-sequence against V, so its bounds only relax one
period. Plans switch where the search finds a sequence better by more than ``ε``; when none
exists, the search itself certifies ``BV ≤ V + ε``, so ``‖V − U*‖∞ ≤ ε/(1 − γ^κ)``, the
reported error bound. The first plans come from :mod:`psomdp_core.solvers.seeding`.
"""

from __future__ import annotations

from dataclasses import dataclass
import time
from typing import Callable, Optional

import numpy as np

from psomdp_core.model import PSOMDP
from psomdp_core.progress import LEVEL, ProgressCallback, ProgressReport, ROUND_END
from psomdp_core.solution import LevelStatistics, Solution
from psomdp_core.solvers.composition import compose_rows
from psomdp_core.solvers.memory import check_memory
from psomdp_core.solvers.operators import belief_operators, Beliefs
from psomdp_core.solvers.prefix_search import PrefixSearch
from psomdp_core.solvers.search_memory import estimated_search_bytes
from psomdp_core.solvers.seeding import seed_plans
from psomdp_core.solvers.sequence_mdp import ROUNDING
from psomdp_core.solvers.sequences import check_codable
from psomdp_core.validation import validated_count, validated_tolerance

SOLVER_NAME = 'branch and bound'


@dataclass(frozen=True)
class BranchAndBoundSolver:
    """
    Exact PSO-MDP solver: policy iteration whose improvement step is Algorithm 1.

    ``tolerance``: the pruning and switching slack ε is ``tolerance·(1 − γ^κ)/2``, so the
    certified error bound is about ``tolerance`` — never below the round-off floor of 64
    ulps of the largest value, divided by ``1 − γ^κ`` (it reaches 1e-8 at γ = 0.99, κ = 2).
    ``lookahead``: the longest open-loop chunk of the check-in bounds; they cost
    ``|S|·|A|^lookahead`` per level and are exact for the last ``lookahead`` levels.
    """

    tolerance: float = 1e-9
    lookahead: int = 4
    max_iterations: int = 100

    def __post_init__(self) -> None:
        validated_tolerance(self.tolerance)
        validated_count('lookahead', self.lookahead)
        validated_count('max_iterations', self.max_iterations)

    def solve(self, model: PSOMDP, progress: Optional[ProgressCallback] = None) -> Solution:
        """
        Solve ``model``.

        ``progress`` gets a report after every searched prefix level and at the end of
        every policy-iteration round.

        ValueError, before any work, when the solve would not fit in the available memory.
        """
        check_codable(model.num_actions, model.kappa)
        lookahead = min(self.lookahead, model.kappa)
        check_memory(
            estimated_search_bytes(model, lookahead),
            f'branch and bound on {model.num_states} states with kappa {model.kappa}',
        )
        started = time.perf_counter()
        period_discount = model.discount**model.kappa
        operators = belief_operators(model)
        plans, beliefs, rewards = seed_plans(model, lookahead, self._slack)
        for iteration in range(1, self.max_iterations + 1):
            values = operators.policy_values(beliefs, rewards, period_discount)
            rounding, slack = _rounding(values), self._slack(model, values)
            search = PrefixSearch(model, plans, values, lookahead, slack)
            result = search.run(_level_reporter(progress, iteration, started))
            improving = result.best_values > values + slack
            if progress is not None:
                seconds = time.perf_counter() - started
                improved = int(improving.sum())
                progress(
                    ProgressReport(SOLVER_NAME, ROUND_END, iteration, seconds, improving=improved)
                )
            if not improving.any():
                break
            beliefs = _switched(model, plans, beliefs, rewards, improving, result.best_plans)
        else:
            iterations = self.max_iterations
            raise RuntimeError(f'branch and bound did not converge in {iterations} iterations')
        # No sequence beats its state's best survivor by more than the slack (pruning rule),
        # so ‖BV − V‖∞ ≤ bellman_gap, up to the round-off of computing it.
        bellman_gap = max(float(np.max(result.best_values - values)), 0.0) + slack
        return Solution(
            values=values,
            plans=plans,
            kept=result.kept,
            iterations=iteration,
            error_bound=(bellman_gap + rounding) / (1.0 - period_discount),
            solver=SOLVER_NAME,
            levels=result.levels,
        )

    def _slack(self, model: PSOMDP, values: np.ndarray) -> float:
        """Return the pruning and switching slack ε for values ``values``."""
        return max(self.tolerance * (1.0 - model.discount**model.kappa) / 2.0, _rounding(values))


def _rounding(values: np.ndarray) -> float:
    """Return the round-off of computing ``values``: 64 ulps of the largest (plus one)."""
    return ROUNDING * (float(np.max(np.abs(values))) + 1.0)


def _level_reporter(
    progress: Optional[ProgressCallback], iteration: int, started: float
) -> Optional[Callable[[LevelStatistics], None]]:
    """Return the per-level callback of search round ``iteration``, reporting to ``progress``."""
    if progress is None:
        return None

    def report(level: LevelStatistics) -> None:
        seconds = time.perf_counter() - started
        progress(
            ProgressReport(
                SOLVER_NAME, LEVEL, iteration, seconds, level.prefix_length, level.survivors
            )
        )

    return report


def _switched(
    model: PSOMDP,
    plans: np.ndarray,
    beliefs: Beliefs,
    rewards: np.ndarray,
    switching: np.ndarray,
    new_plans: np.ndarray,
) -> Beliefs:
    """
    Switch ``plans`` to ``new_plans`` where ``switching``, and return the updated beliefs.

    ``rewards`` become the switched plans' ``R^{κ,γ}`` (``plans`` and ``rewards`` change in place).
    In the returned rows, the beliefs ``T^κ`` of the switched plans replace theirs, and the others
    are kept.
    """
    states = np.flatnonzero(switching)
    plans[states] = new_plans[states]
    new_beliefs, rewards[states] = compose_rows(model, states, plans[states])
    return belief_operators(model).replaced(beliefs, states, new_beliefs)
