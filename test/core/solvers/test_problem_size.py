"""The least memory of a solve, from sizes alone: never above what the solvers estimate."""

from __future__ import annotations

from common import MAPS_DIRECTORY
from psomdp_core.maps.gridworld import load_map
from psomdp_core.solvers.branch_and_bound import BranchAndBoundSolver
from psomdp_core.solvers.problem_size import check_problem_size, least_solve_bytes
from psomdp_core.solvers.search_memory import estimated_search_bytes
from psomdp_core.solvers.sequence_mdp import required_memory_bytes
import pytest


@pytest.mark.parametrize('schedule', [(1,), (3,), (6,), (2, 5)])
def test_the_least_bytes_are_at_most_either_solvers_estimate(schedule):
    model = load_map(MAPS_DIRECTORY / 'rover_6x11.yaml', schedule=schedule).model
    least = least_solve_bytes(model.num_states, model.num_actions, schedule)
    lookahead = BranchAndBoundSolver().lookahead
    search = max(estimated_search_bytes(model, min(lookahead, gap), gap) for gap in schedule)
    naive = required_memory_bytes(model, schedule, keep_q_values=False)
    assert 0 < least <= min(search, naive)


def test_a_problem_too_large_for_any_machine_is_refused_in_one_line():
    with pytest.raises(ValueError, match=r'^10\^12 states needs about \d+\.\d GiB, more than the'):
        check_problem_size(10**12, 5, (6,), '10^12 states')
    check_problem_size(100, 5, (6,), 'a hundred states')


def test_uncodable_sequences_are_refused_as_the_solvers_refuse_them():
    with pytest.raises(ValueError, match='sequences of 1000000000 actions over 5 actions'):
        least_solve_bytes(10, 5, (10**9,))
