#!/usr/bin/env python3
"""
One benchmark measurement in a fresh process; prints one JSON line on stdout.

    measure_one.py MAP PERIOD METHOD [--discount G] [--memory-limit-gib N] [--check-exactness]
                   [--solves N] [--source DIR]

MAP is any map file (docs/maps.md), e.g. one written by bench/random_maps.py. PERIOD is a
check-in period κ, or the gaps ``G0,G1,...`` of a pass schedule (recorded as that text).

METHOD is ``naive`` (policy iteration on the composite-action MDP), ``naive-vi`` (the
same MDP by value iteration), ``bnb`` (branch and bound, one worker), ``bnb-2workers``
(branch and bound searching on two worker processes) or ``bnb-default`` (branch and bound
as configured by default, which every release accepts). "formulate" is loading the
map into a PSOMDP; "solve" is ``solve(solver, model)``, both timed with
``time.perf_counter``. When one formulate+solve takes under a second it is repeated (up
to 25 times, about 2 s in all) and the medians are reported, so millisecond timings are
not noise; ``--solves N`` repeats it exactly N times instead (``solve_seconds_all`` has every
time). ``--source DIR`` solves with the psomdp_core of another checkout (an extracted
release: bench/compare_release.py). ``peak_rss_mib`` is the process's peak resident set
(``ru_maxrss``), ``children_peak_rss_mib`` the largest of its worker processes' (they share
the parent's tables copy-on-write, which each one's resident set counts again),
``rss_before_solve_mib`` the resident set after the imports and the first load.

``--check-exactness`` adds ``exactness``, the checks of :mod:`bench.exactness` (code shared
with no solver) on the solution of a period, after the timed solves.

``--memory-limit-gib`` caps the address space (RLIMIT_AS): a run that needs more ends
with status ``memory`` instead of pushing a shared machine into swap or the OOM killer.
The record's ``status`` is ``ok``, ``memory`` or ``error`` (with ``message``).
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import resource
import statistics
import sys
import time
from typing import Optional

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench.records import error_fields  # noqa: E402

METHODS = ('naive', 'naive-vi', 'bnb', 'bnb-2workers', 'bnb-default')
FAST_SECONDS = 1.0
MAX_REPEATS = 25
REPEAT_BUDGET_SECONDS = 2.0
MIB = 1024.0 * 1024.0


def make_solver(method: str):
    from psomdp_core import BranchAndBoundSolver, NaiveSolver

    if method == 'naive':
        return NaiveSolver()
    if method == 'naive-vi':
        return NaiveSolver(algorithm='value_iteration')
    if method == 'bnb-default':
        return BranchAndBoundSolver()
    return BranchAndBoundSolver(workers=2 if method == 'bnb-2workers' else 1)


def current_rss_mib() -> float:
    """Return the resident set now (VmRSS), in MiB."""
    for line in Path('/proc/self/status').read_text().splitlines():
        if line.startswith('VmRSS:'):
            return int(line.split()[1]) / 1024.0
    return float('nan')


def children_peak_rss_mib() -> float:
    """Return the largest peak resident set of the worker processes so far (0 without any)."""
    return resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0


def peak_rss_mib() -> float:
    """Return the peak resident set so far; ``ru_maxrss`` is in KiB on Linux."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def level_records(levels, start_state: int) -> list:
    """Per prefix length of the last search: candidates, survivors and where they are."""
    return [
        {
            'prefix_length': int(level.prefix_length),
            'candidates': int(level.candidates),
            'survivors': int(level.survivors),
            'start_state_survivors': int(level.survivors_per_state[start_state]),
            'max_survivors_per_state': int(level.survivors_per_state.max()),
            'seconds': float(level.seconds),
            'gap': float(level.gap),
        }
        for level in levels
    ]


def positive(text: str) -> int:
    """``"N"`` as the count N, which must be at least 1."""
    count = int(text)
    if count < 1:
        raise argparse.ArgumentTypeError(f'must be at least 1, got {text}')
    return count


def period(text: str):
    """``"K"`` as the period K, ``"G0,G1,..."`` (a pass schedule) as the text itself."""
    return int(text) if ',' not in text else text


def measure(
    map_path: str,
    kappa,
    method: str,
    discount,
    check_exactness: bool = False,
    solves: Optional[int] = None,
) -> dict:
    from psomdp_core import solve
    from psomdp_core.maps.gridworld import load_map

    solver = make_solver(method)
    if isinstance(kappa, str):
        period_arguments = {'schedule': [int(gap) for gap in kappa.split(',')]}
    else:
        period_arguments = {'kappa': kappa}
    formulate_times, solve_times = [], []
    rss_before = None
    while True:
        started = time.perf_counter()
        grid = load_map(map_path, discount=discount, **period_arguments)
        loaded = time.perf_counter()
        if rss_before is None:
            rss_before = current_rss_mib()
        solution = solve(solver, grid.model)
        finished = time.perf_counter()
        formulate_times.append(loaded - started)
        solve_times.append(finished - loaded)
        first_total = formulate_times[0] + solve_times[0]
        spent = sum(formulate_times) + sum(solve_times)
        if solves is not None:
            if len(solve_times) >= solves:
                break
        elif first_total >= FAST_SECONDS or len(solve_times) >= MAX_REPEATS:
            break
        elif len(solve_times) >= 3 and spent >= REPEAT_BUDGET_SECONDS:
            break
    model = grid.model
    formulate, solved = statistics.median(formulate_times), statistics.median(solve_times)
    checked = {}
    if check_exactness:
        from bench.exactness import exactness_record

        checked['exactness'] = exactness_record(model, solution, grid.start_state)
    return {
        'num_states': int(model.num_states),
        'num_actions': int(model.num_actions),
        'discount': float(model.discount),
        'start_state': int(grid.start_state),
        'formulate_seconds': formulate,
        'solve_seconds': solved,
        'total_seconds': formulate + solved,
        'repeats': len(solve_times),
        'solve_seconds_all': solve_times,
        'rss_before_solve_mib': rss_before,
        'peak_rss_mib': peak_rss_mib(),
        'children_peak_rss_mib': children_peak_rss_mib(),
        'start_value': float(solution.values[grid.start_state]),
        'values': [float(value) for value in solution.values],
        'error_bound': float(solution.error_bound),
        'iterations': int(solution.iterations),
        'solver': solution.solver,
        'levels': level_records(solution.levels or (), grid.start_state),
        **checked,
    }


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('map')
    parser.add_argument('kappa', type=period, metavar='PERIOD')
    parser.add_argument('method', choices=METHODS)
    parser.add_argument('--discount', type=float, default=None, help="override the map's discount")
    parser.add_argument(
        '--memory-limit-gib', type=float, default=None, help='cap the address space (RLIMIT_AS)'
    )
    parser.add_argument(
        '--check-exactness',
        action='store_true',
        help='check the values and sampled states with bench/exactness.py (a period only)',
    )
    parser.add_argument(
        '--solves', type=positive, default=None, help='formulate and solve exactly N times'
    )
    parser.add_argument(
        '--source', type=Path, default=None, help='import psomdp_core from this checkout'
    )
    args = parser.parse_args(argv)
    if args.check_exactness and not isinstance(args.kappa, int):
        parser.error(f'--check-exactness checks a period, not the schedule {args.kappa}')
    if args.source is not None:
        sys.path.insert(0, str(args.source.resolve()))
    if args.memory_limit_gib:
        limit = int(args.memory_limit_gib * 1024**3)
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    record = {
        'map': args.map,
        'kappa': args.kappa,
        'method': args.method,
        'discount_override': args.discount,
    }
    try:
        record.update(
            measure(
                args.map,
                args.kappa,
                args.method,
                args.discount,
                args.check_exactness,
                args.solves,
            )
        )
        record['status'] = 'ok'
    except MemoryError as error:
        record.update(
            status='memory', message=f'MemoryError: {error}', peak_rss_mib=peak_rss_mib()
        )
    except Exception as error:  # reported to the driver, which fails the benchmark
        record.update(error_fields(error))
    print(json.dumps(record), flush=True)
    return 0 if record['status'] == 'ok' else 1


if __name__ == '__main__':
    sys.exit(main())
