"""What solvers return: the certified interval of a Solution, and its parts being frozen."""

from __future__ import annotations

import dataclasses
import pickle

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


@pytest.mark.parametrize('counted', [np.arange(0), np.array([3, 17]), np.arange(40)])
def test_a_level_pickles_to_the_same_counts_and_few_bytes_where_few_states_count(counted):
    counts = np.zeros(40, dtype=np.int64)
    counts[counted] = np.arange(1, counted.shape[0] + 1)
    level = LevelStatistics(3, 900, int(counts.sum()), counts, 0.25, 0.5)
    unpickled = pickle.loads(pickle.dumps(level))
    assert unpickled.prefix_length == 3 and unpickled.candidates == 900
    assert unpickled.survivors == level.survivors
    assert (unpickled.seconds, unpickled.gap) == (0.25, 0.5)
    np.testing.assert_array_equal(unpickled.survivors_per_state, counts)
    assert unpickled.survivors_per_state.dtype == counts.dtype


def test_a_level_of_a_block_of_states_pickles_its_own_counts_only():
    counts = np.zeros(34_000, dtype=np.int64)
    counts[1000:2000] = 5  # a block's states
    whole = len(pickle.dumps(counts))
    assert len(pickle.dumps(LevelStatistics(6, 10, 5000, counts, 0.0, 0.0))) < whole / 10
