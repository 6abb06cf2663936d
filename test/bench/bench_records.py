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


def loop_run(map_name, kappa, returns, start_value=100.0, episodes=1000):
    """Return a missed-pass loop record; ``returns`` maps (strategy, p) to the mean return."""
    results = [
        {
            'strategy': strategy,
            'miss_probability': probability,
            'mean': mean,
            'ci95': 1.0,
            'loss_percent': (start_value - mean) / start_value * 100.0,
            'missed_passes': 0,
            'rover_missed_passes': 0,
            'dilatory_ticks': 0,
            'belief_plans': 0,
            'goal_reached': episodes,
            'seconds': 1.0,
        }
        for (strategy, probability), mean in returns.items()
    ]
    record = run(
        map_name,
        kappa,
        'loop',
        status='measured',
        start_value=start_value,
        episodes=episodes,
        results=results,
    )
    return dict(record, states=56)


def belief_run(map_name, length, seconds, supports=(40, 145), scored=(100, 200)):
    """Return a missed-pass belief-timing record."""
    record = run(
        map_name,
        length,
        'belief',
        status='measured',
        num_actions=5,
        seconds=list(seconds),
        supports=list(supports),
        scored=list(scored),
    )
    return dict(record, states=8500)
