#!/usr/bin/env python3
"""
One measurement of the missed-pass phase in a fresh process; prints one JSON line on stdout.

    measure_missed.py loop MAP SCHEDULE --probabilities P1,P2,… --episodes N --seed S
    measure_missed.py belief MAP LENGTH --discount G --centres C

``loop``: solves MAP with the pass schedule SCHEDULE (``6`` for κ = 6, ``4,8,6`` for gaps of 4,
8 and 6 ticks) by branch and bound and runs the closed loop of the nodes
(psomdp_core.execution.closed_loop, as ``psomdp simulate`` does) for each miss probability
with both strategies, continue and wait, from the same seed: ``results`` holds per
(strategy, probability) the mean return, its 95 % half-width, the loss against U*(start)
and what both ends counted.

``belief``: solves MAP at κ = LENGTH (discount G) for the terminal values, then times
``best_sequence_for_belief`` from beliefs spread over the cells reachable in LENGTH steps
from C cells evenly spaced over the states (random weights, seeded), each the median of
five calls: ``seconds`` per belief, the support sizes and how many prefixes the search scored.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path
import statistics
import sys
import time

REPO = Path(__file__).resolve().parent.parent
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from bench.records import error_fields, MEASURED  # noqa: E402

STRATEGIES = ('continue', 'wait')
TIMING_REPEATS = 5


def measure_loop(map_file: str, schedule, probabilities, episodes: int, seed: int) -> dict:
    from psomdp_core import BranchAndBoundSolver, solve
    from psomdp_core.execution.closed_loop import run_closed_loop
    from psomdp_core.maps.gridworld import load_map

    grid = load_map(map_file, schedule=schedule)
    solution = solve(BranchAndBoundSolver(), grid.model)
    optimum = float(solution.values[grid.start_state])
    results = []
    for probability in probabilities:
        for strategy in STRATEGIES:
            started = time.perf_counter()
            run = run_closed_loop(
                grid.model,
                solution.phase_plans,
                solution.phase_values,
                grid.start_state,
                grid.goal_states,
                episodes,
                seed,
                miss_probability=probability,
                on_missed_pass=strategy,
            )
            results.append(
                {
                    'strategy': strategy,
                    'miss_probability': probability,
                    'mean': run.mean,
                    'ci95': run.half_width,
                    'loss_percent': (optimum - run.mean) / abs(optimum) * 100.0,
                    'missed_passes': run.missed_passes,
                    'rover_missed_passes': run.rover_missed_passes,
                    'dilatory_ticks': run.dilatory_ticks,
                    'belief_plans': run.belief_plans,
                    'goal_reached': int(run.reached.sum()),
                    'seconds': time.perf_counter() - started,
                }
            )
    return {
        'states': grid.model.num_states,
        'start_value': optimum,
        'episodes': episodes,
        'seed': seed,
        'results': results,
    }


def measure_belief(map_file: str, length: int, discount: float, centres: int) -> dict:
    import numpy as np
    from psomdp_core import best_sequence_for_belief, BranchAndBoundSolver, solve
    from psomdp_core.maps.gridworld import load_map
    from psomdp_core.solvers.belief_planning import reachable_region

    model = load_map(map_file, kappa=length, discount=discount).model
    values = solve(BranchAndBoundSolver(), model).values
    rng = np.random.default_rng(0)
    seconds, supports, scored = [], [], []
    for centre in np.linspace(0, model.num_states - 1, centres).astype(np.int64):
        support, _ = reachable_region(model, np.array([centre]), length)
        belief = np.zeros(model.num_states)
        belief[support] = rng.random(support.size) + 0.01
        belief /= belief.sum()
        times = []
        for _ in range(TIMING_REPEATS):
            started = time.perf_counter()
            result = best_sequence_for_belief(model, belief, length, values)
            times.append(time.perf_counter() - started)
        seconds.append(statistics.median(times))
        supports.append(int(support.size))
        scored.append(result.scored)
    return {
        'states': model.num_states,
        'num_actions': model.num_actions,
        'seconds': seconds,
        'supports': supports,
        'scored': scored,
    }


def summary(record: dict) -> str:
    """Return the record in a line for the benchmark's progress output."""
    if 'results' in record:
        return '; '.join(
            f'{result["strategy"]} p={result["miss_probability"]:g} {result["mean"]:.1f} '
            f'± {result["ci95"]:.1f} ({result["loss_percent"]:.1f} % loss)'
            for result in record['results']
        )
    return (
        f'median {statistics.median(record["seconds"]):.4f} s, max {max(record["seconds"]):.4f} s '
        f'over beliefs of {min(record["supports"])}–{max(record["supports"])} cells'
    )


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    kinds = parser.add_subparsers(dest='kind', required=True)
    loop = kinds.add_parser('loop')
    loop.add_argument('map')
    loop.add_argument('schedule')
    loop.add_argument('--probabilities', required=True)
    loop.add_argument('--episodes', type=int, required=True)
    loop.add_argument('--seed', type=int, default=0)
    belief = kinds.add_parser('belief')
    belief.add_argument('map')
    belief.add_argument('length', type=int)
    belief.add_argument('--discount', type=float, required=True)
    belief.add_argument('--centres', type=int, default=5)
    args = parser.parse_args(argv)
    record = {}
    try:
        if args.kind == 'loop':
            probabilities = [float(value) for value in args.probabilities.split(',')]
            schedule = [int(gap) for gap in args.schedule.split(',')]
            record.update(
                measure_loop(args.map, schedule, probabilities, args.episodes, args.seed)
            )
        else:
            record.update(measure_belief(args.map, args.length, args.discount, args.centres))
        record.update(status=MEASURED, message=summary(record))
    except Exception as error:  # reported to the driver, which fails the benchmark
        record.update(error_fields(error))
    print(json.dumps(record), flush=True)
    return 0 if record['status'] == MEASURED else 1


if __name__ == '__main__':
    sys.exit(main())
