"""
psomdp_core: exact planning for periodically state-observed MDPs (PSO-MDPs).

A solver is a small configuration object; ``solve(solver, model)`` returns a
:class:`~psomdp_core.solution.Solution`.
"""

from typing import Optional

from .branch_and_bound import BranchAndBoundSolver
from .model import PSOMDP
from .naive import NaiveSolver
from .progress import ProgressCallback, ProgressReport
from .solution import KeptSequences, LevelStatistics, Solution


def solve(solver, model: PSOMDP, progress: Optional[ProgressCallback] = None) -> Solution:
    """
    Solve ``model`` with ``solver`` (e.g. ``NaiveSolver()`` or ``BranchAndBoundSolver()``).

    ``progress`` (see :mod:`psomdp_core.progress`) is called with a ProgressReport per
    policy-iteration round and, for branch and bound, per searched prefix level.
    """
    return solver.solve(model, progress=progress)


__all__ = [
    'BranchAndBoundSolver',
    'PSOMDP',
    'NaiveSolver',
    'ProgressCallback',
    'ProgressReport',
    'KeptSequences',
    'LevelStatistics',
    'Solution',
    'solve',
]
