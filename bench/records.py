"""
Queries over the benchmark's run records, and the check that methods agree on values.

A record is one bench/measure_one.py result as the runner kept it (docs/benchmark.md):
``map_name``, ``kappa``, ``method``, ``discount_override``, ``status`` (``ok``, ``skipped``,
``timeout``, ``memory`` or ``error``) and, when ``ok``, times, peak memory and values.
"""

from __future__ import annotations

import traceback
from typing import Iterable, List, Optional

AGREEMENT_SLACK = 1e-9
FAILED = ('timeout', 'memory')
BUDGET_REASON = 'budget'
MEASURED = 'measured'


def error_fields(error: Exception) -> dict:
    """Return the fields of a child's record that failed with ``error`` (status ``error``)."""
    return {
        'status': 'error',
        'message': f'{type(error).__name__}: {error}',
        'traceback': traceback.format_exc(),
    }


def find(
    records: Iterable[dict],
    map_name: str,
    kappa: int,
    method: str,
    discount_override: Optional[float] = None,
) -> Optional[dict]:
    """Return the record of one (map, κ, method, discount override), or None."""
    for record in records:
        if (
            record['map_name'],
            record['kappa'],
            record['method'],
            record['discount_override'],
        ) == (map_name, kappa, method, discount_override):
            return record
    return None


def seconds(record: Optional[dict]) -> Optional[float]:
    """Formulate + solve; for methods measured side by side, with their shared formulate time."""
    if not record or record['status'] != 'ok':
        return None
    return record.get('compared_seconds', record['total_seconds'])


def solved(record: Optional[dict]) -> bool:
    return bool(record) and record['status'] == 'ok'


def out_of_reach(record: Optional[dict]) -> bool:
    """
    Return whether ``record`` is a run that failed, or one not started as bound to fail.

    A run is bound to fail when its estimates or a smaller failed run say it would; a run not
    started for lack of the phase's time budget does not count.
    """
    return bool(record) and (
        record['status'] in FAILED
        or (record['status'] == 'skipped' and record.get('skip_reason') != BUDGET_REASON)
    )


def ran_at_discount(
    records: Iterable[dict], map_names: Iterable[str], discount: Optional[float]
) -> bool:
    """
    Return whether ``records`` hold a run of one of ``map_names`` at the override ``discount``.

    Never for None: every run without a discount override would match it (results from before
    the scaling phase had a slow discount).
    """
    names = set(map_names)
    return discount is not None and any(
        record['map_name'] in names and record['discount_override'] == discount
        for record in records
    )


def compare_pairs(records: Iterable[dict]) -> List[dict]:
    """Every pair of methods that solved the same model: max |ΔU*| against the allowed error."""
    groups = {}
    for record in records:
        if record['status'] == 'ok':
            key = (record['map_name'], record['kappa'], record['discount'])
            groups.setdefault(key, []).append(record)
    comparisons = []
    for (map_name, kappa, discount), group in groups.items():
        for index, first in enumerate(group):
            for second in group[index + 1:]:
                difference = max(abs(a - b) for a, b in zip(first['values'], second['values']))
                allowed = max(first['error_bound'], second['error_bound']) + AGREEMENT_SLACK
                comparisons.append(
                    {
                        'map_name': map_name,
                        'kappa': kappa,
                        'discount': discount,
                        'methods': [first['method'], second['method']],
                        'max_abs_difference': difference,
                        'allowed': allowed,
                        'agree': difference <= allowed,
                    }
                )
    return comparisons
