"""psomdp_core.execution.status: problems reported once, and the level they rank above."""

from __future__ import annotations

from psomdp_core.execution.status import (
    Level,
    lifecycle_status,
    ProblemLog,
    ranked_status,
    Status,
)


def test_a_problem_is_new_once_and_the_error_is_over_once():
    problems = ProblemLog()
    assert problems.add('kappa 3 there, 4 here') and not problems.add('kappa 3 there, 4 here')
    assert problems.add('discount 0.9 there, 0.95 here') and len(problems) == 2
    assert problems.summary() == 'discount 0.9 there, 0.95 here; kappa 3 there, 4 here'
    assert problems.clear() and not problems and not problems.clear()
    assert problems.add('kappa 3 there, 4 here')  # reported again after it was over


def test_problems_rank_above_warnings_and_the_first_warning_that_holds_wins():
    problems = ProblemLog()
    warnings = [(False, 'no rover'), (True, 'silent'), (True, 'late')]
    assert ranked_status(problems, warnings, 'fine') == Status(Level.WARN, 'silent')
    assert ranked_status(problems, [(False, 'no rover')], 'fine') == Status(Level.OK, 'fine')
    problems.add('another model')
    assert ranked_status(problems, warnings, 'fine') == Status(Level.ERROR, 'another model')


def test_levels_are_those_of_diagnostic_status():
    assert [int(level) for level in (Level.OK, Level.WARN, Level.ERROR)] == [0, 1, 2]


def test_an_inactive_node_warns_what_it_does_not_do_unless_it_is_in_error():
    ok, error = Status(Level.OK, 'serving'), Status(Level.ERROR, 'another model')
    assert lifecycle_status(ok, True, 'active', 'not serving') == ok
    assert lifecycle_status(ok, False, 'inactive', 'not serving') == Status(
        Level.WARN, 'inactive: not serving'
    )
    assert lifecycle_status(error, False, 'inactive', 'not serving') == error
