"""bench/compare_release.py: an earlier release timed beside this checkout on the small models."""

from __future__ import annotations

from bench.compare_release import cases, main
from bench.phases import FULL_PLAN


def test_the_paper_maps_and_the_reference_models_are_compared():
    models = cases(quick=False)
    for name in ('rover_6x11', 'rover_4x7'):
        paper = [model for model in models if model[0] == name and model[2] is None]
        assert paper == [(name, kappa, None) for kappa in (4, 6, 8, 9)]
    for name, discount, kappas in FULL_PLAN.slow_cases:  # the benchmark's slow phase
        assert {(name, kappa, discount) for kappa in kappas} <= set(models)
    assert ('counterexample', 8, None) in models and ('rover_6x11', 8, 0.99) in models
    assert cases(quick=True) == [('rover_4x7', 4, None), ('counterexample', 2, None)]


def test_head_against_this_checkout_prints_a_table_of_agreeing_solves(capsys):
    assert main(['HEAD', '--quick', '--solves', '1', '--rounds', '1']) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[1] == '| model | κ | HEAD ms | this checkout ms | new / old |'
    rows = [line.split(' | ') for line in lines[3:]]
    assert [row[:2] for row in rows] == [
        ['| rover_4x7', '4'],
        ['| counterexample', '2'],
        ['| `psomdp --help`', '—'],
    ]
    for row in rows:
        assert float(row[2]) > 0 and float(row[3]) > 0


def test_an_unknown_commit_is_a_usage_error(capsys):
    assert main(['no-such-commit-of-psomdp', '--quick']) == 2
    assert 'git archive no-such-commit-of-psomdp' in capsys.readouterr().err
