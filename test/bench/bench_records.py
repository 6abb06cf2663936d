"""Synthetic benchmark records for the tests of bench/ (test_bench_*.py)."""

from __future__ import annotations


def run(map_name, kappa, method, total=1.0, peak=100.0, states=100, status='ok', **extra):
    record = {
        'map_name': map_name,
        'kappa': kappa,
        'method': method,
        'discount_override': None,
        'status': status,
        'timeout_seconds': 120.0,
        'memory_limit_gib': 16.0,
    }
    if status == 'ok':
        record.update(
            total_seconds=total,
            formulate_seconds=0.01,
            solve_seconds=total - 0.01,
            peak_rss_mib=peak,
            rss_before_solve_mib=50.0,
            num_states=states,
            num_actions=5,
            discount=0.95,
            start_value=1.5,
            error_bound=1e-10,
            values=[1.0, 2.0],
            iterations=3,
            levels=[],
            repeats=1,
        )
    return dict(record, **extra)
