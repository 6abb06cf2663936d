"""
The benchmark's figures: fig4.png, scaling.png and missed_passes.png.

fig4.png is the paper's Fig. 4 (time vs κ on its maps); scaling.png is time and peak memory
vs the number of states on random grids, log-log; missed_passes.png the mean return of the
closed loop, relative to U*(start), vs the probability of a missed pass, both strategies.
"""

from __future__ import annotations

from pathlib import Path
from typing import List, Optional, Sequence, Tuple

from bench.phases import FULL_PLAN
from bench.records import find, MEASURED, ran_at_discount, seconds, solved
from bench.report import cell_seconds

METHOD_STYLES = {
    'naive': ('tab:red', 'o', 'naive (composite-action MDP)'),
    'bnb': ('tab:blue', 's', 'branch and bound'),
}


def note_box(axis, notes: list) -> None:
    """Write ``notes``, one per line, in a box at the lower right of ``axis``."""
    axis.text(
        0.98,
        0.03,
        '\n'.join(notes),
        transform=axis.transAxes,
        fontsize=7,
        ha='right',
        va='bottom',
        bbox={'boxstyle': 'round', 'facecolor': 'white', 'alpha': 0.8},
    )


def pyplot():
    import matplotlib

    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    return plt


def figure_title(results: dict, what: str) -> str:
    machine = results['machine']
    return (
        f'{what} — {machine["nproc"]} cores, {machine["memory_total_mib"] / 1024:.0f} GiB, '
        f'1 BLAS thread, {results["finished"][:10]}'
    )


def finish_axis(axis, xlabel: str, ylabel: str) -> None:
    """Log y, labels, grid and legend: what both figures' panels share."""
    axis.set_yscale('log')
    axis.set_xlabel(xlabel)
    axis.set_ylabel(ylabel)
    axis.grid(True, which='both', alpha=0.3)
    if axis.get_legend_handles_labels()[0]:
        axis.legend(fontsize=8, loc='upper left')


def save(figure, title: str, path: Path) -> None:
    figure.suptitle(title, fontsize=10)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    pyplot().close(figure)


def draw_fig4(results: dict, path: Path) -> None:
    from matplotlib.ticker import MaxNLocator

    plt = pyplot()
    records, settings = results['runs'], results['settings']
    paper = settings['kappas']
    paper_maps = settings.get('paper_maps', FULL_PLAN.paper_maps)
    figure, axes = plt.subplots(1, len(paper_maps), figsize=(5.5 * len(paper_maps), 4.3))
    for axis, map_name in zip(axes, paper_maps):

        def series(method, chosen):
            points = sorted(
                (r['kappa'], seconds(r))
                for r in records
                if r['map_name'] == map_name
                and r['method'] == method
                and r['discount_override'] is None
                and solved(r)
                and chosen(r['kappa'])
            )
            return [p[0] for p in points], [p[1] for p in points]

        for method, chosen in (('naive', lambda k: True), ('bnb', lambda k: k in paper)):
            color, marker, label = METHOD_STYLES[method]
            axis.plot(*series(method, chosen), marker + '-', color=color, label=label)
        extension = series('bnb', lambda k: k >= paper[-1])
        if len(extension[0]) > 1:
            axis.plot(
                *extension, 's--', color='tab:blue', mfc='none', label='branch and bound alone'
            )
            limit = settings['extension_seconds']
            axis.axhline(
                limit, color='grey', lw=0.8, ls=':', label=f'{limit:g} s: end of the extension'
            )
        notes = [
            f'{record["method"]} κ={record["kappa"]}: {cell_seconds(record)}'
            for record in records
            if record['map_name'] == map_name
            and record['discount_override'] is None
            and record['status'] in ('skipped', 'timeout', 'memory')
        ]
        if notes:
            note_box(axis, notes)
        axis.xaxis.set_major_locator(MaxNLocator(integer=True))
        axis.set_title(map_name)
        finish_axis(axis, 'check-in period κ', 'time to formulate and solve (s)')
    save(figure, figure_title(results, 'PSO-MDP solve time vs κ'), path)


WORKER_STYLES = {
    'bnb': ('tab:blue', 's', 'branch and bound, 1 worker'),
    'bnb-2workers': ('tab:green', '^', 'branch and bound, 2 workers'),
}
SCALING_QUANTITIES = (
    ('time to formulate and solve (s)', seconds),
    ('peak memory of all its processes (MiB)', lambda record: record.get(
        'peak_tree_pss_mib', record['peak_rss_mib'])),
)
"""What the scaling figure draws against |S|: the memory is the processes' summed PSS
(bench/tree_memory.py), or the peak resident set in records without it."""


def draw_scaling(results: dict, path: Path) -> None:
    """
    Time and peak memory vs |S|: both methods at the maps' γ, then B&B on 1 and 2 workers.

    The second row, at the scaling phase's slow discount, is drawn when it was run.
    """
    plt = pyplot()
    records, scaling = results['runs'], results['settings']['scaling']
    maps = set(scaling['maps'])
    rows = scaling_rows(records, scaling)
    figure, axes = plt.subplots(len(rows), 2, figsize=(11, 4.3 * len(rows)), squeeze=False)
    for row_axes, (discount, styles, kappas) in zip(axes, rows):
        for axis, (label, quantity) in zip(row_axes, SCALING_QUANTITIES):
            series = _scaling_series(records, maps, discount, styles, kappas, quantity)
            for (color, marker, name, kappa, line), points in series:
                axis.plot(*zip(*points), marker + line, color=color, label=f'{name}, κ = {kappa}')
            if series:
                _draw_linear_growth(axis, series[-1][1])
            axis.set_xscale('log')
            axis.xaxis.set_minor_formatter(plt.NullFormatter())  # 3·10², 4·10², … overlap
            if discount is not None:
                axis.set_title(f'γ = {discount:g}', fontsize=9)
            finish_axis(axis, 'number of states |S|', label)
        if discount is not None:
            _note_worker_speedups(row_axes[0], records, maps, discount, kappas)
    save(figure, figure_title(results, 'PSO-MDP on random grids vs |S|'), path)


def scaling_rows(
    records: Sequence[dict], scaling: dict
) -> List[Tuple[Optional[float], dict, Sequence[int]]]:
    """
    Return the scaling figure's rows: ``(discount override or None, styles, κs)`` each.

    The first is both methods at the maps' own γ; the second, B&B on 1 and 2 workers at the
    phase's slow discount, only where such runs are in ``records`` (results from before the
    slow discount have none, and no second row).
    """
    slow = scaling.get('slow_discount')
    rows = [(None, METHOD_STYLES, scaling['required_kappas'])]
    if ran_at_discount(records, scaling['maps'], slow):
        rows.append((slow, WORKER_STYLES, scaling.get('slow_kappas') or [6, 8]))
    return rows


def _scaling_series(records, maps, discount, styles, kappas, quantity) -> list:
    """Return ``[((color, marker, name, κ, line style), sorted (|S|, quantity) points), …]``."""
    line_styles = ('-', '--', ':', '-.')
    series = []
    for method, (color, marker, name) in styles.items():
        for kappa, line in zip(kappas, line_styles):
            points = sorted(
                (r['num_states'], quantity(r))
                for r in records
                if r['map_name'] in maps
                and r['method'] == method
                and r['kappa'] == kappa
                and r['discount_override'] == discount
                and solved(r)
            )
            if points:
                series.append(((color, marker, name, kappa, line), points))
    return series


def _draw_linear_growth(axis, points: list) -> None:
    """Draw the line through the first of ``points`` growing in proportion to |S|."""
    (first_states, first_amount), last_states = points[0], points[-1][0]
    axis.plot(
        [first_states, last_states],
        [first_amount, first_amount * last_states / first_states],
        ':',
        color='grey',
        label='∝ |S| (linear growth)',
    )


def _note_worker_speedups(axis, records, maps, discount, kappas) -> None:
    """Write on ``axis`` the two-worker speed-up on the largest map, and what more cores need."""
    notes = []
    for kappa in kappas:
        speedups = []
        for one in records:
            if one['map_name'] in maps and one['method'] == 'bnb' and one['kappa'] == kappa:
                two = find(records, one['map_name'], kappa, 'bnb-2workers', discount)
                if one['discount_override'] == discount and solved(one) and solved(two):
                    speedups.append((one['num_states'], seconds(one) / seconds(two)))
        if speedups:
            states, speedup = max(speedups)
            notes.append(f'κ = {kappa}, |S| = {states}: 2 workers {speedup:.2f}× faster')
    if notes:
        notes.append('more cores: the search time ÷ workers,')
        notes.append('down to the serial part (docs/large_maps.md)')
        note_box(axis, notes)


def draw_missed_passes(results: dict, path: Path) -> None:
    """Mean return / U*(start) vs p per map: continue solid, wait dashed, 95 % intervals."""
    plt = pyplot()
    figure, axis = plt.subplots(figsize=(6.5, 4.3))
    loops = [r for r in results['runs'] if r['method'] == 'loop' and r['status'] == MEASURED]
    colors = plt.rcParams['axes.prop_cycle'].by_key()['color']
    for record, color in zip(loops, colors):
        optimum = abs(record['start_value'])
        kappa = record['kappa']
        period = f'κ={kappa}' if isinstance(kappa, int) else f'gaps {kappa}'
        for strategy, line in (('continue', 'o-'), ('wait', 's--')):
            points = sorted(
                (r['miss_probability'], r['mean'] / optimum * 100, r['ci95'] / optimum * 100)
                for r in record['results']
                if r['strategy'] == strategy
            )
            probabilities, means, widths = zip(*points)
            axis.errorbar(
                probabilities,
                means,
                yerr=widths,
                fmt=line,
                color=color,
                capsize=3,
                label=f'{record["map_name"]} {period}, {strategy}',
            )
    axis.set_xlabel('probability p that a pass is missed')
    axis.set_ylabel('mean return, % of U*(start)')
    axis.grid(True, alpha=0.3)
    axis.legend(fontsize=7, loc='lower left')
    save(figure, figure_title(results, 'Missed passes: keep driving vs wait'), path)
