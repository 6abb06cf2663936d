"""bench/figures.py: which rows the scaling figure draws."""

from __future__ import annotations

from bench.figures import METHOD_STYLES, scaling_rows, WORKER_STYLES

SCALING = {'maps': {'random_30x30': 'm.yaml'}, 'required_kappas': [6, 8]}


def records(*discounts) -> list:
    return [{'map_name': 'random_30x30', 'discount_override': d} for d in discounts]


def test_the_slow_discount_row_is_drawn_only_where_it_was_run():
    slow = dict(SCALING, slow_discount=0.99, slow_kappas=[8])
    assert scaling_rows(records(None, 0.99), slow) == [
        (None, METHOD_STYLES, [6, 8]),
        (0.99, WORKER_STYLES, [8]),
    ]
    assert scaling_rows(records(None), slow) == [(None, METHOD_STYLES, [6, 8])]


def test_results_from_before_the_slow_discount_get_one_row():
    # Their records have no discount override, which must not pass for a slow-discount run.
    assert scaling_rows(records(None, None), SCALING) == [(None, METHOD_STYLES, [6, 8])]
