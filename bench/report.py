"""
The benchmark's markdown: tables, the targets list and the generated section of its page.

docs/benchmark.md (``BENCHMARK_PAGE``) holds the prose; only the section between
``BEGIN_MARKER`` and ``END_MARKER`` is rewritten, so no measured figure is kept by hand.
"""

from __future__ import annotations

import os
from pathlib import Path
import statistics
from typing import Optional, Sequence

from bench.machine import machine_line, source_line
from bench.phases import FULL_PLAN
from bench.records import find, MEASURED, ran_at_discount, seconds, solved
from bench.runner import REPO
from bench.targets import NOT_MEASURED

BEGIN_MARKER = '<!-- bench:begin -->'
END_MARKER = '<!-- bench:end -->'
BENCHMARK_PAGE = REPO / 'docs' / 'benchmark.md'


def cell_seconds(record: Optional[dict]) -> str:
    if record is None:
        return '—'
    if record['status'] == 'ok':
        return f'{seconds(record):#.3g}'
    if record['status'] == 'skipped':
        reason = record.get('skip_reason') or f'est. {record["naive_estimate_mib"] / 1024:.1f} GiB'
        return f'skipped ({reason})'
    if record['status'] == 'timeout':
        return f'timeout (> {record["timeout_seconds"]:g} s)'
    if record['status'] == 'memory':
        return f'out of memory ({record["memory_limit_gib"]:g} GiB cap)'
    return record['status']


def cell_peak(record: Optional[dict]) -> str:
    return f'{record["peak_rss_mib"]:.0f}' if solved(record) else '—'


def cell_value(*records: Optional[dict]) -> str:
    for record in records:
        if solved(record):
            return f'{record["start_value"]:.4f}'
    return '—'


def cell_tree_memory(record: Optional[dict]) -> str:
    """Return the peak memory of a run's processes together, else the parent's + a worker's."""
    if not solved(record):
        return '—'
    if 'peak_tree_pss_mib' in record:
        return f'{record["peak_tree_pss_mib"]:.0f}'
    workers = record.get('children_peak_rss_mib', 0.0)
    return f'{record["peak_rss_mib"]:.0f} + {workers:.0f}' if workers else cell_peak(record)


def cell_checked(record: Optional[dict]) -> str:
    """Return how bench/exactness.py's checks of ``record`` went: the largest gain found."""
    check = (record or {}).get('exactness')
    if check is None:
        return '—'
    verdict = 'ok' if check['holds'] else 'FAILED'
    return (
        f'{verdict}: gain ≤ {max(check["largest_sequence_gain"], 0.0):.0e} at '
        f'{check["sampled_states"]} states'
    )


def cell_ratio(numerator: Optional[dict], denominator: Optional[dict], digits: int = 1) -> str:
    """Return how many times longer ``numerator`` ran than ``denominator``, to ``digits``."""
    top, bottom = seconds(numerator), seconds(denominator)
    return f'{top / bottom:.{digits}f}×' if top and bottom else '—'


def table(header: Sequence[str], alignments: str, rows: Sequence[Sequence[str]]) -> str:
    """Return a markdown table; ``alignments`` has one letter per column, l (left) or r (right)."""
    rule = ['---' if alignment == 'l' else '---:' for alignment in alignments]
    return '\n'.join('| ' + ' | '.join(cells) + ' |' for cells in [header, rule, *rows])


def run_kappas(records: Sequence[dict], map_name: str, discount: Optional[float] = None) -> list:
    """
    Return the periods run on ``map_name`` at ``discount`` (None: the map's own γ), sorted.

    A pass schedule's runs (their κ the gaps, '4,8,6') are not periods: the missed-passes
    phase runs one on rover_6x11, and sorting it among the periods ended ``make bench``.
    """
    return sorted(
        {
            record['kappa']
            for record in records
            if record['map_name'] == map_name
            and record['discount_override'] == discount
            and isinstance(record['kappa'], int)
        }
    )


PAIR_HEADERS = ['naive s', 'B&B s', 'naive / B&B', 'naive peak MiB', 'B&B peak MiB', 'U*(start)']


def pair_cells(naive: Optional[dict], bnb: Optional[dict]) -> list:
    """Return the cells of PAIR_HEADERS: both methods' times and peaks, and the start value."""
    return [
        cell_seconds(naive),
        cell_seconds(bnb),
        cell_ratio(naive, bnb),
        cell_peak(naive),
        cell_peak(bnb),
        cell_value(bnb, naive),
    ]


def main_table(records: Sequence[dict], maps: Sequence[str]) -> str:
    rows = []
    for map_name in maps:
        for kappa in run_kappas(records, map_name):
            naive, bnb = (find(records, map_name, kappa, method) for method in ('naive', 'bnb'))
            formulate = min(
                (
                    r.get('shared_formulate_seconds', r['formulate_seconds'])
                    for r in (naive, bnb)
                    if solved(r)
                ),
                default=None,
            )
            formulated = '—' if formulate is None else f'{formulate:.4f}'
            rows.append([map_name, str(kappa), formulated, *pair_cells(naive, bnb)])
    return table(['map', 'κ', 'formulate s', *PAIR_HEADERS], 'lrrrrrrrr', rows)


def slow_table(records: Sequence[dict]) -> str:
    keys = sorted(
        {
            (r['map_name'], r['discount_override'], r['kappa'])
            for r in records
            if r['method'] == 'naive-vi'
        },
        key=lambda key: (key[0], key[1] or 0, key[2]),
    )
    rows = []
    for map_name, discount, kappa in keys:
        naive, vi, bnb = (
            find(records, map_name, kappa, method, discount)
            for method in ('naive', 'naive-vi', 'bnb')
        )
        gamma = next((r['discount'] for r in (naive, vi, bnb) if solved(r)), discount)
        iterations = [str(r['iterations']) if solved(r) else '—' for r in (naive, vi, bnb)]
        rows.append(
            [
                map_name,
                '—' if gamma is None else f'{gamma:g}',
                str(kappa),
                cell_seconds(naive),
                cell_seconds(vi),
                cell_seconds(bnb),
                cell_ratio(naive, bnb),
                *iterations,
                cell_value(bnb, naive, vi),
            ]
        )
    return table(
        [
            'map',
            'γ',
            'κ',
            'naive (PI) s',
            'naive VI s',
            'B&B s',
            'naive / B&B',
            'PI iters',
            'VI sweeps',
            'B&B iters',
            'U*(start)',
        ],
        'lrrrrrrrrrr',
        rows,
    )


def survivors_table(records: Sequence[dict], map_name: str) -> str:
    rows = []
    for record in records:
        if (
            record['map_name'],
            record['method'],
            record['discount_override'],
            record['status'],
        ) == (map_name, 'bnb', None, 'ok'):
            survivors = ', '.join(str(level['survivors']) for level in record['levels'])
            widest = max(level['max_survivors_per_state'] for level in record['levels'])
            rows.append([str(record['kappa']), str(record['iterations']), survivors, str(widest)])
    return table(
        [
            'κ',
            'B&B iterations',
            'survivors per searched prefix length, the last one κ (last improvement step)',
            'max per state',
        ],
        'rrlr',
        rows,
    )


def scaling_table(
    records: Sequence[dict], maps: Sequence[str], discount: Optional[float] = None
) -> str:
    """One row per map and κ run at ``discount`` (None: the maps' own γ)."""
    rows = []
    for map_name in maps:
        for kappa in run_kappas(records, map_name, discount):
            naive, bnb = (
                find(records, map_name, kappa, method, discount) for method in ('naive', 'bnb')
            )
            states = next((r['num_states'] for r in (naive, bnb) if solved(r)), None)
            counted = '—' if states is None else str(states)
            rows.append([map_name, counted, str(kappa), *pair_cells(naive, bnb)])
    return table(['map', 'states', 'κ', *PAIR_HEADERS], 'lrrrrrrrr', rows)


def workers_table(records: Sequence[dict], maps: Sequence[str], discount: float) -> str:
    """
    One row per map and κ run at ``discount``: branch and bound on one worker and on two.

    The memory is the peak of all the run's processes together (their summed proportional set
    size, :mod:`bench.tree_memory`); records without it show the peak resident sets of the
    parent and its largest worker, which both count the tables they share copy-on-write.
    """
    rows = []
    for map_name in maps:
        for kappa in run_kappas(records, map_name, discount):
            one, two = (
                find(records, map_name, kappa, method, discount)
                for method in ('bnb', 'bnb-2workers')
            )
            states = next((r['num_states'] for r in (one, two) if solved(r)), None)
            rows.append(
                [
                    map_name,
                    '—' if states is None else str(states),
                    str(kappa),
                    cell_seconds(one),
                    cell_seconds(two),
                    cell_ratio(one, two, digits=2),  # to the 0.01 of its target
                    cell_tree_memory(one),
                    cell_tree_memory(two),
                    f'{one["error_bound"]:.1e}' if solved(one) else '—',
                    cell_checked(one),
                    cell_value(one, two),
                ]
            )
    header = [
        'map',
        'states',
        'κ',
        'B&B 1 worker s',
        'B&B 2 workers s',
        'speed-up',
        '1 worker peak MiB (all processes)',
        '2 workers peak MiB (all processes)',
        'error bound',
        'checked',
        'U*(start)',
    ]
    return table(header, 'lrrrrrrrrrr', rows)


def schedule_table(records: Sequence[dict], map_name: str, gaps: Sequence[int]) -> str:
    """Return the table of the schedule's branch and bound solve and of each gap as a period."""
    period = ','.join(map(str, gaps))
    rows = []
    for kappa, label in [(period, f'schedule [{period}]'), *((gap, f'κ = {gap}') for gap in gaps)]:
        record = find(records, map_name, kappa, 'bnb')
        done = solved(record)
        rows.append(
            [
                label,
                f'{record["solve_seconds"]:.3f}' if done else cell_seconds(record),
                str(record['iterations']) if done else '—',
                cell_peak(record),
                cell_value(record),
                f'{record["error_bound"]:.1e}' if done else '—',
            ]
        )
    return table(
        ['period', 'B&B solve s', 'B&B iters', 'peak MiB', 'U*(start), phase 0', 'error bound'],
        'lrrrrr',
        rows,
    )


def measured(records: Sequence[dict], method: str) -> list:
    """Return the missed-pass phase's records of ``method`` (``loop`` or ``belief``)."""
    return [r for r in records if r['method'] == method and r['status'] == MEASURED]


def missed_pass_table(records: Sequence[dict]) -> str:
    """Return the table of mean returns (± 95 % half-width) and losses per map and p, both ways."""
    rows = []
    for record in measured(records, 'loop'):
        results = {(r['strategy'], r['miss_probability']): r for r in record['results']}
        for probability in sorted({p for _, p in results}):
            going, waiting = results['continue', probability], results['wait', probability]
            rows.append(
                [
                    record['map_name'],
                    str(record['kappa']),
                    f'{record["episodes"]}',
                    f'{probability:g}',
                    f'{going["mean"]:.1f} ± {going["ci95"]:.1f}',
                    f'{going["loss_percent"]:.1f} %',
                    f'{waiting["mean"]:.1f} ± {waiting["ci95"]:.1f}',
                    f'{waiting["loss_percent"]:.1f} %',
                    f'{going["mean"] - waiting["mean"]:+.1f}',
                    f'{record["start_value"]:.1f}',
                ]
            )
    header = [
        'map',
        'κ or gaps',
        'episodes',
        'p (missed)',
        'continue',
        'loss',
        'wait',
        'loss',
        'continue − wait',
        'U*(start)',
    ]
    return table(header, 'lrrrrrrrrr', rows)


def belief_timing_table(records: Sequence[dict]) -> str:
    """Seconds of best_sequence_for_belief per map and length, and the prefixes it scored."""
    rows = []
    for record in measured(records, 'belief'):
        every = record['num_actions'] ** record['kappa']
        rows.append(
            [
                record['map_name'],
                str(record['states']),
                str(record['kappa']),
                f'{min(record["supports"])}–{max(record["supports"])}',
                f'{statistics.median(record["seconds"]):.4f}',
                f'{max(record["seconds"]):.4f}',
                f'{max(record["scored"]) / every:.1%}',
            ]
        )
    header = ['map', 'states', 'L', 'belief cells', 'median s', 'slowest s', 'scored, of A^L']
    return table(header, 'lrrrrrr', rows)


def targets_list(targets: Sequence[dict]) -> str:
    """Return the targets as a list: met, **not met**, or not run (nothing of it was measured)."""
    return '\n'.join(f'- {target_verdict(t)}: {t["target"]} — {t["detail"]}' for t in targets)


def target_verdict(target: dict) -> str:
    """Return 'met', '**not met**', or 'not run' for a target whose every part is unmeasured."""
    if target['met']:
        return 'met'
    parts = [part.strip() for part in target['detail'].split(';')]
    return 'not run' if all(part.endswith(NOT_MEASURED) for part in parts) else '**not met**'


def agreement_line(comparisons: Sequence[dict]) -> str:
    disagreements = [c for c in comparisons if not c['agree']]
    if disagreements:
        return f'**{len(disagreements)} pairs disagree** — see bench/results.json.'
    largest = max((c['max_abs_difference'] for c in comparisons), default=0)
    return (
        f'All {len(comparisons)} pairs of methods that solved the same model agree '
        f'(largest difference {largest:.1e}).'
    )


def generated_section(results: dict, figures: str) -> str:
    """
    Return the page's lines between the bench markers, markers included.

    ``figures`` is the directory of fig4.png and scaling.png, relative to the page.
    """
    records, settings = results['runs'], results['settings']
    paper_maps = settings.get('paper_maps', FULL_PLAN.paper_maps)
    extension_map = settings.get('extension_map', FULL_PLAN.extension_map)
    scaling_maps = settings.get('scaling', {}).get('maps', {})
    codable = settings.get('longest_codable_kappa')
    revision = f' at {source_line(results["source"])}' if 'source' in results else ''
    lines = [
        BEGIN_MARKER,
        f'Latest run: `{results["command"]}`{revision}, '
        f'{results["finished"][:16].replace("T", " ")} UTC, '
        f'{results["duration_seconds"] / 60:.1f} min in all, on {machine_line(results["machine"])}'
        f' (load average {results["machine"]["load_average_at_start"][0]:.1f} at the start; '
        'shared machine).',
    ]
    if any(r['map_name'] in paper_maps and r['status'] != MEASURED for r in records):
        lines += [
            '',
            'Time to formulate and solve (s; formulate shared by both methods, runs under 1 s: '
            "median of repeats, fastest of alternating rounds), peak RSS and the start cell's "
            f'value; κ ≥ 10 on {extension_map} is branch and bound alone (until a run exceeds '
            f'{settings["extension_seconds"]:g} s, runs out of memory'
            + (
                f', or reaches κ = {codable}, the longest period whose sequences have 64-bit '
                'codes).'
                if codable
                else ').'
            ),
            '',
            main_table(records, paper_maps),
            '',
            f'![Fig. 4 redrawn]({figures}/fig4.png)',
        ]
    if any(r['method'] == 'naive-vi' for r in records):
        lines += [
            '',
            'Slowly discounted models (rover_6x11 with `--discount 0.99`, and the '
            'counterexample map, γ = 0.99):',
            '',
            slow_table(records),
        ]
    if any(r['map_name'] == extension_map and r['method'] == 'bnb' for r in records):
        lines += [
            '',
            f'Branch and bound on {extension_map}: surviving prefixes per level.',
            '',
            survivors_table(records, extension_map),
        ]
    if scaling_maps:
        scaling = settings['scaling']
        lines += [
            '',
            f'Map-size scaling on seeded random grids (bench/random_maps.py, seed '
            f'{scaling["seed"]}, 15% obstacles; {scaling["timeout_seconds"]:g} s per run, '
            f'κ = {", ".join(map(str, scaling["required_kappas"]))} on every size, the other '
            f'periods within a {scaling["budget_seconds"]:g} s budget):',
            '',
            scaling_table(records, list(scaling_maps)),
            '',
            f'![Time and peak memory vs number of states]({figures}/scaling.png)',
        ]
        slow_discount = scaling.get('slow_discount')
        if ran_at_discount(records, scaling_maps, slow_discount):
            lines += [
                '',
                f'The same maps and the real-scale ones at γ = {slow_discount:g} (at γ = 0.95 the '
                'far side of the large maps is not worth the trip: there U*(start) = 0, the '
                'no-op forever), branch and bound on one worker process and on two. Its peak '
                "memory is that of all the run's processes together (their summed proportional "
                "set size, bench/tree_memory.py); the Targets lines give the solving process's "
                'own peak resident set:',
                '',
                workers_table(records, list(scaling_maps), slow_discount),
            ]
    schedule = settings.get('schedule')
    if schedule:
        lines += [
            '',
            f'A pass schedule on {schedule["map_name"]} (bench/random_maps.py, seed '
            f'{schedule["seed"]}): branch and bound for the schedule (one search per phase in '
            'each improvement step) and for each gap as a period; solve times only.',
            '',
            schedule_table(records, schedule['map_name'], schedule['gaps']),
        ]
    if measured(records, 'loop'):
        lines += [
            '',
            'Passes missed independently with probability p, in the closed loop of the nodes '
            '(`psomdp simulate`; the same seed for both strategies): continue plans the gap from '
            'the belief, wait issues the no-op until the next check-in.',
            '',
            missed_pass_table(records),
            '',
            f'![Return vs missed passes]({figures}/missed_passes.png)',
        ]
    if measured(records, 'belief'):
        lines += [
            '',
            '`best_sequence_for_belief` from beliefs spread over the cells reachable in L steps '
            'of evenly spaced cells (values of a solve at γ = 0.99; median of 5 calls each):',
            '',
            belief_timing_table(records),
        ]
    lines += [
        '',
        'Targets:',
        '',
        targets_list(results['targets']),
        '',
        agreement_line(results['comparisons']),
        f'Naive memory estimate used for skipping: {settings["naive_memory_estimate"]}.',
        END_MARKER,
    ]
    return '\n'.join(lines)


def figure_directory(page: Path, out: Path) -> str:
    """Return the directory ``out`` of the figures as a link relative to ``page``."""
    return Path(os.path.relpath(out.resolve(), page.resolve().parent)).as_posix()


def marked_span(text: str, path: Path) -> tuple:
    """Return where the bench markers' section of ``text`` (read from ``path``) begins and ends."""
    begin, end = text.find(BEGIN_MARKER), text.find(END_MARKER)
    if begin < 0 or end < begin:
        raise ValueError(f'{path} has no {BEGIN_MARKER} … {END_MARKER} section to rewrite')
    return begin, end + len(END_MARKER)


def page_section(path: Path) -> str:
    """Return the section between the bench markers of ``path``, markers included."""
    text = path.read_text(encoding='utf-8')
    begin, end = marked_span(text, path)
    return text[begin:end]


def update_page(path: Path, section: str) -> None:
    """Replace the section between the bench markers (ValueError when they are missing)."""
    text = path.read_text(encoding='utf-8')
    begin, end = marked_span(text, path)
    temporary = path.with_name(path.name + '.bench-tmp')
    temporary.write_text(text[:begin] + section + text[end:], encoding='utf-8')
    os.replace(temporary, path)
