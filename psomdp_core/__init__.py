"""
psomdp_core: exact planning for periodically state-observed MDPs (PSO-MDPs).

A solver is a small configuration object; ``solve(solver, model)`` returns a
:class:`~psomdp_core.solution.Solution`.
"""

from typing import Optional, Union

from psomdp_core.model import PSOMDP
from psomdp_core.progress import ProgressCallback, ProgressReport
from psomdp_core.solution import KeptSequences, LevelStatistics, Solution
from psomdp_core.solvers.belief_planning import BeliefSequence, best_sequence_for_belief
from psomdp_core.solvers.branch_and_bound import BranchAndBoundSolver
from psomdp_core.solvers.naive import NaiveSolver


def solve(
    solver: Union[NaiveSolver, BranchAndBoundSolver],
    model: PSOMDP,
    progress: Optional[ProgressCallback] = None,
) -> Solution:
    """
    Solve ``model`` with ``solver`` (e.g. ``NaiveSolver()`` or ``BranchAndBoundSolver()``).

    ``progress`` (see :mod:`psomdp_core.progress`), if given, is called with a ProgressReport
    at the end of every policy-iteration round and, for branch and bound, after every
    searched prefix level. A solver class instead of an instance, a model that is not a
    PSOMDP or a ``progress`` that cannot be called is a TypeError naming it, before any work.
    """
    if isinstance(solver, type) or not callable(getattr(solver, 'solve', None)):
        raise TypeError(
            f'solver must be a solver such as BranchAndBoundSolver() (an instance), got {solver!r}'
        )
    if not isinstance(model, PSOMDP):
        raise TypeError(f'model must be a PSOMDP, got {type(model).__name__}')
    if progress is not None and not callable(progress):
        raise TypeError(f'progress must be a callable taking a ProgressReport, got {progress!r}')
    return solver.solve(model, progress=progress)


__all__ = [
    'BeliefSequence',
    'BranchAndBoundSolver',
    'PSOMDP',
    'NaiveSolver',
    'ProgressCallback',
    'ProgressReport',
    'KeptSequences',
    'LevelStatistics',
    'Solution',
    'best_sequence_for_belief',
    'solve',
]
