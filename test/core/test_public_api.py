"""The package's public API (psomdp_core/__init__.py): its names and ``solve``."""

from __future__ import annotations

from example_models import coin_flip_model
import numpy as np
import psomdp_core
from psomdp_core import BranchAndBoundSolver, NaiveSolver, solve
from psomdp_core.model import PSOMDP
from psomdp_core.progress import ProgressCallback, ProgressReport, ROUND_END
from psomdp_core.solution import KeptSequences, LevelStatistics, Solution
from psomdp_core.solvers.belief_planning import (
    BeliefSequence as BeliefResult,
    best_sequence_for_belief as belief_search,
)
from psomdp_core.solvers.branch_and_bound import BranchAndBoundSolver as SearchSolver
from psomdp_core.solvers.naive import NaiveSolver as CompositeSolver
import pytest


def test_every_exported_name_is_the_modules_own_object():
    exported = {name: getattr(psomdp_core, name) for name in psomdp_core.__all__}
    assert exported == {
        'BeliefSequence': BeliefResult,
        'best_sequence_for_belief': belief_search,
        'BranchAndBoundSolver': SearchSolver,
        'NaiveSolver': CompositeSolver,
        'PSOMDP': PSOMDP,
        'ProgressCallback': ProgressCallback,
        'ProgressReport': ProgressReport,
        'KeptSequences': KeptSequences,
        'LevelStatistics': LevelStatistics,
        'Solution': Solution,
        'solve': solve,
    }


def test_solve_runs_the_solver_and_passes_progress_on():
    model = coin_flip_model(kappa=2)
    for solver in (NaiveSolver(), BranchAndBoundSolver()):
        reports = []
        solution = solve(solver, model, progress=reports.append)
        np.testing.assert_allclose(solution.values, solver.solve(model).values, atol=1e-12)
        assert any(report.stage == ROUND_END for report in reports)


def test_solve_refuses_what_is_not_a_solver_a_model_or_a_callback_before_any_work():
    """The class was 'missing argument model', None an AttributeError, 5 failed after a round."""
    model = coin_flip_model(kappa=2)
    for solver in (BranchAndBoundSolver, None):
        with pytest.raises(TypeError, match='solver must be a solver such as'):
            solve(solver, model)
    with pytest.raises(TypeError, match='model must be a PSOMDP, got NoneType'):
        solve(NaiveSolver(), None)
    with pytest.raises(TypeError, match='progress must be a callable'):
        solve(NaiveSolver(), model, progress=5)


def test_results_holding_arrays_compare_and_hash_by_identity():
    """Two solutions compared raised numpy's ambiguous truth value; hashing one raised."""
    model = coin_flip_model(kappa=2)
    first, second = solve(NaiveSolver(), model), solve(NaiveSolver(), model)
    assert first == first and first != second and len({first, second}) == 2
    assert first.kept != second.kept and hash(first.kept) != hash(second.kept)
