#!/usr/bin/env python3
"""
Time this checkout against an earlier release side by side, in one run: small maps and start-up.

    compare_release.py OLD_COMMIT [--new NEW_COMMIT] [--solves N] [--rounds R] [--quick]

OLD_COMMIT (any commit, tag or branch) is extracted with ``git archive`` into a temporary
directory, and so is NEW_COMMIT when it is given instead of this checkout. Both trees solve
the benchmark's small models with branch and bound as configured by default: the paper's
maps (rover_6x11, rover_4x7) at κ = 4, 6, 8, 9 and the reference models of its slow phase
(bench/phases.py). Every measurement is one bench/measure_one.py
child (of this checkout, importing the tree's psomdp_core with ``--source``) doing N
formulate+solve repetitions, with BLAS on one thread (bench/runner.py); old and new
alternate, model by model, for R rounds, and each keeps the fastest solve of all its rounds,
so both see the same state of a shared machine whose absolute times drift from day to day.
``psomdp --help`` (``python -m psomdp_core.tools.cli --help`` in each tree) is timed the same
way, the fastest of N·R starts. ``--quick`` is one map and one model at their shortest
periods (the test of this script).

Prints a table (fastest solve in ms, new/old) and exits 1 if the two trees disagree on a
model's values by more than their error bounds (bench/records.py), 2 on a usage error.
"""

from __future__ import annotations

import argparse
from pathlib import Path
import subprocess
import sys
import tarfile
import tempfile
import time
from typing import List, Optional, Sequence, Tuple

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from bench.measure_one import positive  # noqa: E402
from bench.phases import FULL_PLAN  # noqa: E402
from bench.records import compare_pairs  # noqa: E402
from bench.runner import BENCH, REPO, Runner  # noqa: E402

PAPER_KAPPAS = (4, 6, 8, 9)
ROUNDS = 10
"""The default alternating rounds (3 before): with 4, two runs whose trees differed in nothing
these solves compute ran 0.79–1.57× the release's time on this machine; with 10 (about 9.5
minutes), two such runs agreed within 0.10 on every ratio (all four on 2026-12-17)."""
CHECKOUT_LABEL = 'this checkout'
Case = Tuple[str, int, Optional[float]]
"""A model: (map name, κ, discount override or None)."""


def cases(quick: bool) -> List[Case]:
    """Return the paper maps at ``PAPER_KAPPAS`` and the slow phase's reference models."""
    paper = [(name, kappa, None) for name in FULL_PLAN.paper_maps for kappa in PAPER_KAPPAS]
    reference = [
        (name, kappa, discount)
        for name, discount, kappas in FULL_PLAN.slow_cases
        for kappa in kappas
    ]
    if quick:
        return [(FULL_PLAN.paper_maps[-1], PAPER_KAPPAS[0], None), reference[0]]
    return paper + reference


def extract(commit: str, directory: Path) -> None:
    """Extract ``commit`` of this repository into ``directory`` (ValueError if it cannot)."""
    archive = subprocess.run(
        ['git', 'archive', '--format=tar', commit], cwd=REPO, capture_output=True, check=False
    )
    if archive.returncode != 0:
        raise ValueError(f'git archive {commit}: {archive.stderr.decode().strip()}')
    directory.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryFile() as stream:
        stream.write(archive.stdout)
        stream.seek(0)
        with tarfile.open(fileobj=stream) as tar:
            tar.extractall(directory, filter='data')


def solve_record(runner: Runner, label: str, source: Path, case: Case, solves: int) -> dict:
    """Return the measure_one.py record of ``solves`` solves of ``case`` by the tree ``source``."""
    map_name, kappa, discount = case
    command = [
        sys.executable,
        str(BENCH / 'measure_one.py'),
        str(REPO / runner.maps[map_name]),
        str(kappa),
        'bnb-default',
        '--solves',
        str(solves),
        '--source',
        str(source),
    ]
    if discount is not None:
        command += ['--discount', str(discount)]
    base = runner.base_record(map_name, kappa, label, discount, None)
    return runner.child(command, base)


def startup_seconds(runner: Runner, source: Path) -> float:
    """Return the wall time of one ``psomdp --help`` of the tree ``source``."""
    started = time.perf_counter()
    subprocess.run(
        [sys.executable, '-m', 'psomdp_core.tools.cli', '--help'],
        cwd=source,
        env=runner.environment,
        capture_output=True,
        check=True,
    )
    return time.perf_counter() - started


def fastest(records: Sequence[dict]) -> dict:
    """Return the record of the fastest solve, with ``fastest_solve_seconds`` over all."""
    done = [record for record in records if record['status'] == 'ok']
    if not done:
        return records[0]
    best = min(done, key=lambda record: min(record['solve_seconds_all']))
    return dict(best, fastest_solve_seconds=min(best['solve_seconds_all']))


def compare(
    trees: Sequence[Tuple[str, Path]], models: Sequence[Case], solves: int, rounds: int
) -> Tuple[List[dict], List[dict], Tuple[float, float]]:
    """
    Measure ``models`` and the start-up in both trees, alternating, for ``rounds`` rounds.

    ``trees`` are (label, directory), old then new. Returns each tree's fastest record per
    model (old, new) and the fastest start-ups.
    """
    runner = Runner(argparse.Namespace(timeout=600.0, memory_limit_gib=16.0))
    played = {(label, case): [] for label, _ in trees for case in models}
    starts = {label: [] for label, _ in trees}
    for _ in range(rounds):
        for _ in range(solves):
            for label, source in trees:
                starts[label].append(startup_seconds(runner, source))
        for case in models:
            for label, source in trees:
                played[label, case].append(solve_record(runner, label, source, case, solves))
    kept = [[fastest(played[label, case]) for case in models] for label, _ in trees]
    return kept[0], kept[1], tuple(min(starts[label]) for label, _ in trees)


def table(
    old: List[dict], new: List[dict], startup: Tuple[float, float], labels: Sequence[str]
) -> str:
    """Return the comparison as a Markdown table, milliseconds."""
    lines = [
        f'| model | κ | {labels[0]} ms | {labels[1]} ms | new / old |',
        '| --- | ---: | ---: | ---: | ---: |',
    ]
    for before, after in zip(old, new):
        name = before['map_name']
        if before['discount_override'] is not None:
            name += f' γ={before["discount_override"]:g}'
        cells = [
            f'{record["fastest_solve_seconds"] * 1e3:.2f}'
            if 'fastest_solve_seconds' in record
            else record['status']
            for record in (before, after)
        ]
        ratio = (
            f'{after["fastest_solve_seconds"] / before["fastest_solve_seconds"]:.2f}'
            if 'fastest_solve_seconds' in before and 'fastest_solve_seconds' in after
            else '—'
        )
        lines.append(f'| {name} | {before["kappa"]} | {cells[0]} | {cells[1]} | {ratio} |')
    lines.append(
        f'| `psomdp --help` | — | {startup[0] * 1e3:.0f} | {startup[1] * 1e3:.0f} | '
        f'{startup[1] / startup[0]:.2f} |'
    )
    return '\n'.join(lines)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.strip().splitlines()[0])
    parser.add_argument('old_commit', metavar='OLD_COMMIT')
    parser.add_argument(
        '--new', metavar='NEW_COMMIT', default=None, help='instead of this checkout'
    )
    parser.add_argument('--solves', type=positive, default=30, help='solves per child (30)')
    parser.add_argument(
        '--rounds', type=positive, default=ROUNDS, help=f'alternating rounds ({ROUNDS})'
    )
    parser.add_argument('--quick', action='store_true', help='one map and one model')
    args = parser.parse_args(argv)
    models = cases(args.quick)
    with tempfile.TemporaryDirectory(prefix='psomdp-release-') as directory:
        trees = [(args.old_commit, Path(directory) / 'old'), (CHECKOUT_LABEL, REPO)]
        if args.new is not None:
            trees[1] = (args.new, Path(directory) / 'new')
        try:
            for commit, tree in trees:
                if tree != REPO:
                    extract(commit, tree)
        except ValueError as error:
            print(f'compare_release.py: error: {error}', file=sys.stderr)
            return 2
        labels = [label for label, _ in trees]
        print(
            f'{labels[0]} vs {labels[1]}: branch and bound as configured by default, '
            f'fastest of {args.rounds} alternating rounds of {args.solves} solves each'
        )
        before, after, startup = compare(trees, models, args.solves, args.rounds)
    print(table(before, after, startup, labels))
    failed = [record for record in before + after if record['status'] != 'ok']
    for record in failed:
        print(
            f'FAILED {record["map_name"]} κ={record["kappa"]} {record["method"]}: '
            f'{record.get("message", "")}'
        )
    disagreements = [pair for pair in compare_pairs(before + after) if not pair['agree']]
    for pair in disagreements:
        print(
            f'DISAGREEMENT {pair["map_name"]} κ={pair["kappa"]} γ={pair["discount"]}: '
            f'{pair["max_abs_difference"]:.3e} > {pair["allowed"]:.3e}'
        )
    return 1 if failed or disagreements else 0


if __name__ == '__main__':
    sys.exit(main())
