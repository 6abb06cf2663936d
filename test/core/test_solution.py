"""What solvers return: the certified interval of a Solution, and its parts being frozen."""

from __future__ import annotations

import dataclasses

import numpy as np
from psomdp_core.solution import KeptSequences, LevelStatistics, Solution
import pytest


def a_solution(**changes) -> Solution:
    kept = KeptSequences(
        states=np.array([0, 1]), codes=np.array([3, 0]), q_values=np.array([2.0, -1.0]), length=2
    )
    fields = {
        'phase_values': np.array([[2.0, -1.0]]),
        'phase_plans': (np.array([[1, 1], [0, 0]]),),
        'phase_kept': (kept,),
        'iterations': 4,
        'error_bound': 0.25,
        'solver': 'test',
    }
    return Solution(**{**fields, **changes})


def test_the_certified_interval_is_the_values_plus_and_minus_the_error_bound():
    solution = a_solution()
    np.testing.assert_array_equal(solution.certified_upper, [2.25, -0.75])
    np.testing.assert_array_equal(solution.certified_lower, [1.75, -1.25])


def test_an_exact_solution_has_a_point_interval_and_no_levels_by_default():
    solution = a_solution(error_bound=0.0)
    np.testing.assert_array_equal(solution.certified_upper, solution.values)
    np.testing.assert_array_equal(solution.certified_lower, solution.values)
    assert solution.levels == ()


def test_levels_are_kept_in_order():
    levels = tuple(
        LevelStatistics(
            prefix_length=length,
            candidates=2 * 4**length,
            survivors=2,
            survivors_per_state=np.array([1, 1]),
            seconds=0.0,
            gap=1.0 / length,
        )
        for length in (1, 2)
    )
    assert [level.prefix_length for level in a_solution(levels=levels).levels] == [1, 2]


@pytest.mark.parametrize(
    'part, field',
    [
        (lambda: a_solution(), 'error_bound'),
        (lambda: a_solution().kept, 'length'),
        (lambda: LevelStatistics(1, 4, 2, np.array([2]), 0.0, 0.0), 'survivors'),
    ],
)
def test_results_are_frozen(part, field):
    with pytest.raises(dataclasses.FrozenInstanceError):
        setattr(part(), field, 0)
