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

With a pass schedule the improvement step is one search per phase i, for the g_i-sequences
against the values of phase i + 1. The loop is
:func:`~psomdp_core.solvers.iteration.policy_iteration`, shared with the naive solver.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
import time
from typing import Optional, Tuple
import warnings

import numpy as np

from psomdp_core.model import PSOMDP
from psomdp_core.progress import LEVEL, ProgressCallback, ProgressReport
from psomdp_core.solution import KeptSequences, LevelStatistics, Solution
from psomdp_core.solvers.composed_plans import ComposedPlans
from psomdp_core.solvers.forked_workers import available_cores, can_fork
from psomdp_core.solvers.iteration import Improvement, policy_iteration
from psomdp_core.solvers.memory import check_memory
from psomdp_core.solvers.parallel_search import (
    LevelCallback,
    search_states,
    validated_scheduler_address,
)
from psomdp_core.solvers.prefix_search import PrefixSearchResult, SearchTables
from psomdp_core.solvers.rival_bounds import RivalBounds
from psomdp_core.solvers.search_memory import estimated_search_bytes
from psomdp_core.solvers.seeding import seed_plans
from psomdp_core.solvers.sequences import check_codable, encode_sequences
from psomdp_core.validation import validated_count, validated_tolerance

SOLVER_NAME = 'branch and bound'


@dataclass(frozen=True)
class BranchAndBoundSolver:
    """
    Exact PSO-MDP solver: policy iteration whose improvement step is Algorithm 1.

    With a pass schedule, the step is one search per phase i, over the g_i-sequences against
    the values of phase i + 1 (:mod:`psomdp_core.solvers.iteration`).

    ``tolerance``: the pruning and switching slack ε is ``tolerance·(1 − c)/2`` (c = γ^κ, or
    γ^{min gap} for a schedule), so the certified error bound is about ``tolerance`` — never
    below the round-off floor of 64 ulps of the largest value, divided by ``1 − c`` (it
    reaches 1e-8 at γ = 0.99, κ = 2). ``max_iterations``: the policy-iteration rounds after
    which the solve gives up with RuntimeError. ``lookahead``: the longest open-loop chunk of the
    check-in bounds; they cost ``|S|·|A|^lookahead`` per level and are exact for the last
    ``lookahead`` levels. ``workers``: the processes that search blocks of start states
    (default: every core this process may use, ``forked_workers.available_cores``; a process
    running other threads cannot fork them and searches itself, with a RuntimeWarning if
    ``workers`` > 1 was asked for); ``cluster``: the address of a Dask scheduler
    (``tcp://host:8786``, ``pip install '/path/to/psomdp[cluster]'``; ValueError for another value,
    ImportError without Dask) whose workers search them instead. The results are the same bit
    for bit whatever ``workers`` and ``cluster``.
    """

    tolerance: float = 1e-9
    lookahead: int = 4
    max_iterations: int = 100
    workers: Optional[int] = None
    cluster: Optional[str] = None

    def __post_init__(self) -> None:
        validated_tolerance(self.tolerance)
        validated_count('lookahead', self.lookahead)
        validated_count('max_iterations', self.max_iterations)
        if self.workers is not None:
            validated_count('workers', self.workers)
        if self.cluster is not None:
            validated_scheduler_address(self.cluster)

    def solve(self, model: PSOMDP, progress: Optional[ProgressCallback] = None) -> Solution:
        """
        Solve ``model``.

        ``progress`` gets a report at the end of every policy-iteration round (with the
        states its search visited) and one per searched prefix level (not the last, scored
        at once). Where the search runs in this process (one worker, a search of a single
        block of states, or a process with other threads), each block's levels are reported
        as they are done; the blocks searched by forked workers or a cluster finish on their
        own, and their levels are reported added up once the round's search is done
        (:mod:`psomdp_core.solvers.parallel_search`).

        Before any work it raises MemoryRefusalError (a ValueError) if the search would not
        fit in the available memory, and ValueError if the sequences do not fit in 64-bit
        codes; it raises RuntimeError if policy iteration has not converged after
        ``max_iterations`` rounds, and ClusterError (a RuntimeError) if its Dask cluster fails
        under the search (:func:`~psomdp_core.solvers.parallel_search.cluster_search`).
        """
        check_codable(model.num_actions, model.max_gap)
        check_memory(
            max(
                estimated_search_bytes(model, min(self.lookahead, gap), gap)
                for gap in set(model.schedule)
            ),
            f'branch and bound on {model.num_states} states with {model.period_label()}',
        )
        contraction = model.discount ** min(model.schedule)
        margin = self.tolerance * (1.0 - contraction) / 2.0
        workers = available_cores() if self.workers is None else self.workers
        asked = self.workers is not None and self.workers > 1
        if asked and self.cluster is None and not can_fork():
            warnings.warn(
                f'workers={self.workers}: this process runs other threads (or is a worker), '
                'where forking is unsafe, so the states are searched in this process',
                RuntimeWarning,
                stacklevel=2,
            )
        started = time.perf_counter()  # progress counts the first plans' seconds too
        plans = seed_plans(model, self.lookahead, margin, workers)
        searches = PhaseSearches(plans, self.lookahead, progress, workers, self.cluster, started)
        solved = policy_iteration(
            plans,
            searches.improve,
            contraction,
            margin,
            self.max_iterations,
            progress,
            SOLVER_NAME,
            searches.started,
        )
        found = solved.improvement
        return Solution(
            phase_values=solved.values,
            phase_plans=tuple(plans.plans),
            phase_kept=tuple(result.kept for result in found.results),
            iterations=solved.iterations,
            error_bound=solved.error_bound,
            solver=SOLVER_NAME,
            levels=tuple(level for result in found.results for level in result.levels),
        )


def _level_reporter(
    progress: Optional[ProgressCallback], iteration: int, started: float, phase: Optional[int]
) -> Optional[LevelCallback]:
    """
    Return the per-level callback of search round ``iteration``, reporting to ``progress``.

    ``phase`` is the schedule phase searched, None for a periodic model.
    """
    if progress is None:
        return None

    def report(level: LevelStatistics, block: Optional[int], blocks: int) -> None:
        seconds = time.perf_counter() - started
        progress(
            ProgressReport(
                SOLVER_NAME,
                LEVEL,
                iteration,
                seconds,
                level.prefix_length,
                level.survivors,
                phase=phase,
                block=None if block is None else block + 1,
                blocks=blocks,
                level_seconds=level.seconds,
            )
        )

    return report


@dataclass(frozen=True)
class SearchImprovement(Improvement):
    """An improvement step of branch and bound: one :class:`PrefixSearchResult` per phase."""

    results: Tuple[PrefixSearchResult, ...] = ()


class PhaseSearches:
    """
    Branch and bound's improvement step: one prefix search per phase of the schedule.

    Phase i searches the g_i-sequences from the current plans of phase i against the values
    of phase i + 1; its best backups are within the pruning slack of the best over every
    sequence (the ``shortfall`` of the step). After the first round, a phase searches only
    the states whose best sequence can have changed (:mod:`psomdp_core.solvers.rival_bounds`);
    the others keep their plan, their backup their value. The states are searched in blocks
    by ``workers`` processes or on the Dask ``cluster``
    (:mod:`psomdp_core.solvers.parallel_search`). The seconds of its reports count from
    ``started`` (a ``time.perf_counter()`` reading; default: when it is made).
    """

    def __init__(
        self,
        plans: ComposedPlans,
        lookahead: int,
        progress: Optional[ProgressCallback],
        workers: int = 1,
        cluster: Optional[str] = None,
        started: Optional[float] = None,
    ) -> None:
        self.plans = plans
        self.lookahead = lookahead
        self.progress = progress
        self.workers = workers
        self.cluster = cluster
        self.started = time.perf_counter() if started is None else started
        model = plans.model
        self.rivals = [RivalBounds(model, gap) for gap in model.schedule]

    def improve(self, values: np.ndarray, slack: float, iteration: int) -> SearchImprovement:
        """
        Search every phase against the values (m, S) of the current plans; return what it found.

        Phase i is searched for its best backups of the values of phase i + 1, with the
        pruning slack ``slack``; its levels are reported to ``progress`` as those of
        policy-iteration round ``iteration``.
        """
        model = self.plans.model
        num_phases = model.num_phases
        results, best_values, best_choices, searched = [], values.copy(), [], 0
        for phase, plans in enumerate(self.plans.plans):
            terminal_values = values[(phase + 1) % num_phases]
            plan_codes = encode_sequences(plans, model.num_actions)
            states, rivals = self.rivals[phase].states_to_search(
                plan_codes, values[phase], terminal_values, slack
            )
            tables = SearchTables(model, plans, terminal_values, self.lookahead, self.workers)
            shown_phase = phase if num_phases > 1 else None
            reporter = _level_reporter(self.progress, iteration, self.started, shown_phase)
            found = search_states(tables, slack, states, self.workers, self.cluster, reporter)
            self.rivals[phase].record(terminal_values, plan_codes, rivals, found)
            searched += states.shape[0]
            best_values[phase, found.states] = found.best_values
            choices = plans.copy()
            choices[found.states] = found.best_plans
            best_choices.append(choices)
            results.append(_with_unsearched_plans(found, plan_codes, values[phase]))
        return SearchImprovement(
            best_values=best_values,
            best_choices=tuple(best_choices),
            shortfall=slack,
            searched=searched,
            results=tuple(results),
        )


def _with_unsearched_plans(
    found: PrefixSearchResult, plan_codes: np.ndarray, values: np.ndarray
) -> PrefixSearchResult:
    """
    Return ``found`` with the plans of the states it did not search kept at their values.

    ``found.states`` are sorted and distinct: as many as the model's states are all of them
    (every first round), and ``found`` is returned as it is.
    """
    if found.states.shape[0] == values.shape[0]:
        return found
    unsearched = np.ones(values.shape[0], dtype=bool)
    unsearched[found.states] = False
    unsearched = np.flatnonzero(unsearched)
    kept = found.kept
    states = np.concatenate([kept.states, unsearched])
    order = np.argsort(states, kind='stable')
    return replace(
        found,
        kept=KeptSequences(
            states[order],
            np.concatenate([kept.codes, plan_codes[unsearched]])[order],
            np.concatenate([kept.q_values, values[unsearched]])[order],
            kept.length,
        ),
    )
