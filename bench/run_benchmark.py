#!/usr/bin/env python3
"""
`make bench`: the paper's Fig. 4 redrawn with our solvers, and map-size scaling.

docs/benchmark.md says what is measured and how; bench/phases.py declares the phases and
bench/targets.py the targets. Every measurement is bench/measure_one.py in its own process.
Writes results.json, fig4.png and scaling.png (to bench/, or a temporary directory for
--quick and --phases) and the generated section of docs/benchmark.md. The exit status
is 1 when two methods disagree on a model's values or a run fails, 2 on a usage error.
"""

from __future__ import annotations

import argparse
import dataclasses
import datetime
import json
import os
from pathlib import Path
import shlex
import sys
import tempfile
import time

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.machine import machine_info, machine_line, source_line, source_revision  # noqa: E402
from bench.phases import FULL_PLAN, longest_codable_kappa, PHASES, QUICK_PLAN, RUNS  # noqa: E402
from bench.records import AGREEMENT_SLACK, compare_pairs, MEASURED  # noqa: E402
from bench.report import (  # noqa: E402
    BENCHMARK_PAGE,
    figure_directory,
    generated_section,
    targets_list,
    update_page,
)
from bench.runner import BENCH, FAST_ROUND_SECONDS, Runner, THREAD_VARIABLES  # noqa: E402
from bench.targets import evaluate_targets  # noqa: E402

LIMITS = (
    ('--timeout', float, 900.0, 'seconds per child run'),
    (
        '--rounds',
        int,
        5,
        'alternating naive / B&B rounds for pairs under a second, the fastest kept',
    ),
    ('--vi-timeout', float, 60.0, 'seconds per naive value-iteration run'),
    ('--extension-seconds', float, 120.0, 'stop the κ ≥ 10 runs after one this slow'),
    ('--extension-timeout', float, 300.0, 'seconds per κ ≥ 10 run'),
    ('--max-kappa', int, 40, 'last κ of the extension in any case'),
    ('--scaling-timeout', float, 120.0, 'seconds per scaling run'),
    (
        '--scaling-budget',
        float,
        480.0,
        'seconds after which the scaling phase runs only its required periods',
    ),
    ('--naive-memory-gib', float, 16.0, 'skip naive above this estimated peak'),
    ('--memory-limit-gib', float, 16.0, 'address-space cap of every child'),
)


def command_line(argv) -> str:
    if os.environ.get('MAKELEVEL') and not argv:
        return 'make bench'
    return ' '.join(['python', 'bench/run_benchmark.py', *map(shlex.quote, argv)])


def phase_list(text: str) -> tuple:
    phases = tuple(name.strip() for name in text.split(',') if name.strip())
    unknown = [name for name in phases if name not in PHASES]
    if unknown or not phases:
        raise argparse.ArgumentTypeError(
            f'unknown phase {", ".join(unknown) or repr(text)} (choose from {", ".join(PHASES)})'
        )
    return phases


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument(
        '--quick',
        action='store_true',
        help='κ ≤ 7, no extension, fewer slow models, scaling on 20×20 and 30×30 '
        'at κ ≤ 6; temporary output',
    )
    parser.add_argument(
        '--phases',
        type=phase_list,
        default=None,
        help=f'comma-separated phases to run ({", ".join(PHASES)}; default all, '
        'or all but extension with --quick); a subset writes to a '
        'temporary directory',
    )
    parser.add_argument(
        '--out',
        type=Path,
        default=None,
        help='where results.json and the figures go (default bench/)',
    )
    parser.add_argument(
        '--page',
        type=Path,
        default=None,
        help='page whose generated section to rewrite (default docs/benchmark.md on a full run)',
    )
    parser.add_argument('--no-page', action='store_true', help='do not touch the page')
    parser.add_argument(
        '--redraw',
        action='store_true',
        help='only redo the targets, figures and page from results.json',
    )
    for option, kind, default, meaning in LIMITS:
        parser.add_argument(
            option, type=kind, default=default, help=f'{meaning} (default {default:g})'
        )
    parser.add_argument(
        '--scaling-sizes',
        type=int,
        nargs='+',
        default=None,
        help='side lengths of the random square maps (default 20 30 50 100)',
    )
    parser.add_argument(
        '--scaling-kappas',
        type=int,
        nargs='+',
        default=None,
        help='periods of the scaling phase (default 4..9)',
    )
    parser.add_argument('--seed', type=int, default=None, help='seed of the random maps')
    args = parser.parse_args(argv)
    args.plan = plan_from(args)
    partial = args.quick or args.phases is not None
    if args.out is None:
        args.out = Path(tempfile.gettempdir()) / 'psomdp-bench-quick' if partial else BENCH
    args.page_given = args.page is not None
    if args.page is None and not partial:
        args.page = BENCHMARK_PAGE
    if args.no_page:
        args.page = None
    return args


def is_full_run(results: dict) -> bool:
    settings = results['settings']
    return not settings['quick'] and set(settings.get('phases', PHASES)) == set(PHASES)


def plan_from(args):
    plan = QUICK_PLAN if args.quick else FULL_PLAN
    scaling = plan.scaling
    if args.scaling_sizes:
        scaling = dataclasses.replace(scaling, sizes=tuple(sorted(args.scaling_sizes)))
    if args.scaling_kappas:
        scaling = dataclasses.replace(scaling, kappas=tuple(sorted(args.scaling_kappas)))
    if args.seed is not None:
        scaling = dataclasses.replace(scaling, seed=args.seed)
    return dataclasses.replace(plan, phases=args.phases or plan.phases, scaling=scaling)


def settings(args, runner: Runner) -> dict:
    plan = args.plan
    result = {
        'quick': args.quick,
        'phases': list(plan.phases),
        'kappas': list(plan.paper_kappas),
        'paper_maps': list(plan.paper_maps),
        'extension_map': plan.extension_map,
        'thread_environment': dict.fromkeys(THREAD_VARIABLES, '1'),
        'timeout_seconds': args.timeout,
        'vi_timeout_seconds': args.vi_timeout,
        'extension_seconds': args.extension_seconds,
        'extension_timeout_seconds': args.extension_timeout,
        'memory_limit_gib': args.memory_limit_gib,
        'naive_memory_gib': args.naive_memory_gib,
        'rounds': args.rounds,
        'fast_round_seconds': FAST_ROUND_SECONDS,
        'longest_codable_kappa': longest_codable_kappa(
            runner.shape(plan.extension_map)[1], args.max_kappa
        ),
        'naive_memory_estimate': runner.estimate.describe(),
        'naive_time_estimate': runner.estimate.describe_time(),
        'agreement_slack': AGREEMENT_SLACK,
    }
    if 'missed' in plan.phases:
        result['missed'] = dataclasses.asdict(plan.missed)
    if 'scaling' in plan.phases:
        scaling = plan.scaling
        result['scaling'] = {
            'sizes': list(scaling.sizes),
            'kappas': list(scaling.kappas),
            'required_kappas': list(scaling.required_kappas),
            'seed': scaling.seed,
            'rounds': scaling.rounds,
            'slow_discount': scaling.slow_discount,
            'slow_kappas': list(scaling.slow_kappas),
            'timeout_seconds': args.scaling_timeout,
            'budget_seconds': args.scaling_budget,
            'maps': {name: runner.maps[name] for name in scaling.map_names},
        }
    if 'schedule' in plan.phases:
        schedule = plan.schedule
        result['schedule'] = {
            'map_name': schedule.map_name,
            'map': runner.maps[schedule.map_name],
            'gaps': list(schedule.gaps),
            'seed': schedule.seed,
        }
    return result


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    try:
        if args.redraw:
            results = json.loads((args.out / 'results.json').read_text(encoding='utf-8'))
            if not (args.page_given or is_full_run(results)):
                args.page = None
            results['targets'] = evaluate_targets(
                results['runs'], results['settings'].get('phases', PHASES)
            )
            return write_outputs(results, args)
        return write_outputs(measure(args, argv), args)
    except (OSError, ValueError) as error:
        print(f'run_benchmark.py: error: {error}', file=sys.stderr)
        return 2


def measure(args, argv) -> dict:
    """Run the plan's phases; the results document (docs/benchmark.md)."""
    started_clock, started = time.perf_counter(), datetime.datetime.now(datetime.timezone.utc)
    machine, source = machine_info(), source_revision()
    print(
        f'psomdp benchmark: {command_line(argv)} at {source_line(source)}; phases '
        f'{", ".join(args.plan.phases)}'
    )
    print(
        f'  machine: {machine_line(machine)}; load average '
        f'{machine["load_average_at_start"][0]:.2f}'
    )
    print(
        f'  children run one at a time with {"=".join(THREAD_VARIABLES)}=1, a '
        f'{args.memory_limit_gib:g} GiB address-space cap and a {args.timeout:g} s timeout '
        f'(value iteration {args.vi_timeout:g} s, extension {args.extension_timeout:g} s, '
        f'scaling {args.scaling_timeout:g} s)'
    )
    runner = Runner(args)
    for phase in PHASES:
        if phase in args.plan.phases:
            RUNS[phase](runner, args.plan)
    records = runner.records
    machine['load_average_at_end'] = list(os.getloadavg())
    return {
        'command': command_line(argv),
        'started': started.isoformat(timespec='seconds'),
        'finished': datetime.datetime.now(datetime.timezone.utc).isoformat(timespec='seconds'),
        'duration_seconds': time.perf_counter() - started_clock,
        'source': source,
        'machine': machine,
        'settings': settings(args, runner),
        'targets': evaluate_targets(records, args.plan.phases),
        'comparisons': compare_pairs(records),
        'runs': records,
    }


def write_outputs(results: dict, args) -> int:
    """
    Write results.json, the figures and the page's generated section; return the exit status.

    The status is 1 when two methods disagree, a run failed or an exactness check failed
    (:mod:`bench.exactness`), else 0.
    """
    from bench.figures import draw_fig4, draw_missed_passes, draw_scaling

    comparisons, records = results['comparisons'], results['runs']
    args.out.mkdir(parents=True, exist_ok=True)
    written = [args.out / 'results.json']
    written[0].write_text(json.dumps(results, indent=1) + '\n', encoding='utf-8')
    paper_maps = results['settings'].get('paper_maps', ['rover_6x11', 'rover_4x7'])
    solves = [record for record in records if record['status'] != MEASURED]
    if any(record['map_name'] in paper_maps for record in solves):
        written.append(args.out / 'fig4.png')
        draw_fig4(results, written[-1])
    if any(record['method'] == 'loop' and record['status'] == MEASURED for record in records):
        written.append(args.out / 'missed_passes.png')
        draw_missed_passes(results, written[-1])
    if results['settings'].get('scaling'):
        written.append(args.out / 'scaling.png')
        draw_scaling(results, written[-1])
    if args.page is not None:
        update_page(args.page, generated_section(results, figure_directory(args.page, args.out)))
        written.append(args.page)

    print('Targets:')
    print(targets_list(results['targets']))
    failures = [c for c in comparisons if not c['agree']]
    errors = [r for r in records if r['status'] == 'error']
    inexact = [r for r in records if not r.get('exactness', {}).get('holds', True)]
    for comparison in failures:
        print(
            f'DISAGREEMENT {comparison["map_name"]} κ={comparison["kappa"]} '
            f'γ={comparison["discount"]}: {" vs ".join(comparison["methods"])} differ by '
            f'{comparison["max_abs_difference"]:.3e} > {comparison["allowed"]:.3e}'
        )
    for record in errors:
        print(
            f'ERROR {record["map_name"]} κ={record["kappa"]} {record["method"]}: '
            f'{record["message"]}'
        )
    for record in inexact:
        check = record['exactness']
        print(
            f'NOT EXACT {record["map_name"]} κ={record["kappa"]} {record["method"]}: a sequence '
            f'gains {check["largest_sequence_gain"]:.3e} (allowed {check["allowed_gain"]:.3e}), '
            f'the values are {check["plan_value_error"]:.3e} from the plans\' '
            f'(error bound {record["error_bound"]:.3e})'
        )
    checked = sum('exactness' in record for record in records)
    print(
        f'{len(comparisons)} value comparisons, {len(failures)} disagreements, {len(errors)} '
        f'failed runs, {checked} exactness checks ({len(inexact)} failed); '
        f'{results["duration_seconds"]:.0f} s. Wrote ' + ', '.join(map(str, written))
    )
    return 1 if failures or errors or inexact else 0


if __name__ == '__main__':
    sys.exit(main())
