"""psomdp_core: exact planning for periodically state-observed MDPs (PSO-MDPs).

A solver is a small configuration object; ``solve(solver, model)`` returns a
:class:`~psomdp_core.solution.Solution`.
"""

from .branch_and_bound import BranchAndBoundSolver
from .model import PSOMDP
from .naive import NaiveSolver
from .solution import KeptSequences, LevelStatistics, Solution


def solve(solver, model: PSOMDP) -> Solution:
    """Solve ``model`` with ``solver`` (e.g. ``NaiveSolver()`` or ``BranchAndBoundSolver()``)."""
    return solver.solve(model)


__all__ = [
    "BranchAndBoundSolver",
    "PSOMDP", "NaiveSolver", "KeptSequences", "LevelStatistics", "Solution", "solve"]
