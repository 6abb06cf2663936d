"""
What the benchmark's measurements must show, declared as data in ``TARGETS``.

Each target belongs to the phase that measures it and evaluates to ``{'target': text,
'met': bool, 'detail': measured numbers}``; a target of a phase that ran but whose runs are
missing (a quick run, a smaller plan) is not met and says so. The
first four are the paper-map targets of the solver rewrite, then those of the
rover-sized-maps issue (map-size scaling on bench/random_maps.py grids), then the pass
schedules' (issue #14) and the last three those of the missed-pass phase.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Iterable, List, Optional, Sequence, Tuple

from bench.phases import FULL_PLAN, PHASES
from bench.random_maps import bench_name
from bench.records import find, MEASURED, out_of_reach, seconds, solved
import numpy as np

METHOD_NAMES = {'naive': 'naive', 'bnb': 'B&B'}
NOT_MEASURED = 'not measured'
"""The detail of a target, or the end of each ``;``-separated part of it, that nothing measured
(bench/report.py's ``target_verdict`` reads it)."""


def kappa_range(kappas: Sequence[int]) -> str:
    return f'{kappas[0]}..{kappas[-1]}' if len(kappas) > 2 else ', '.join(map(str, kappas))


def gib(mib: float) -> str:
    return f'{mib / 1024:g} GiB'


def unsolved_detail(record: Optional[dict]) -> str:
    return record['status'] if record else NOT_MEASURED


@dataclass(frozen=True)
class FasterThanNaive:
    """
    Branch and bound faster than naive (formulate + solve) at every κ on every map.

    Where branch and bound solved and naive could not (timeout, memory, or not started on its
    estimates), branch and bound counts as faster.
    """

    phase: str
    maps: Tuple[str, ...]
    kappas: Tuple[int, ...]

    def evaluate(self, records: Sequence[dict]) -> dict:
        slower, unmeasured, beyond, ratios = [], [], [], []
        for map_name in self.maps:
            for kappa in self.kappas:
                naive_record = find(records, map_name, kappa, 'naive')
                naive, bnb = seconds(naive_record), seconds(find(records, map_name, kappa, 'bnb'))
                if bnb is not None and out_of_reach(naive_record):
                    beyond.append(f'{map_name} κ={kappa}')
                    continue
                if naive is None or bnb is None:
                    unmeasured.append(f'{map_name} κ={kappa}')
                    continue
                ratios.append(naive / bnb)
                if bnb >= naive:
                    slower.append(f'{map_name} κ={kappa} ({naive / bnb:.2f}×)')
        if not (ratios or beyond):
            return {'target': self.text(), 'met': False, 'detail': NOT_MEASURED}
        details = [f'smallest naive/B&B ratio {min(ratios):.1f}×' if ratios else 'no pairs']
        if slower:
            details.append(f'not faster at {", ".join(slower)}')
        if beyond:
            details.append(f'naive out of time or memory at {", ".join(beyond)}')
        if unmeasured:
            total = len(self.maps) * len(self.kappas)
            details.append(
                f'not both measured at {len(unmeasured)} of {total}: ' + ', '.join(unmeasured)
            )
        return {
            'target': self.text(),
            'met': not slower and not unmeasured,
            'detail': '; '.join(details),
        }

    def text(self) -> str:
        return (
            f'B&B faster than naive at every κ = {kappa_range(self.kappas)} on '
            f'{", ".join(self.maps)}'
        )


@dataclass(frozen=True)
class Speedup:
    """Branch and bound at least ``at_least`` times faster than naive at one (map, κ)."""

    phase: str
    map_name: str
    kappa: int
    at_least: float

    def evaluate(self, records: Sequence[dict]) -> dict:
        naive, bnb = (
            seconds(find(records, self.map_name, self.kappa, method))
            for method in ('naive', 'bnb')
        )
        return {
            'target': f'B&B ≥ {self.at_least:g}× faster than naive at κ = {self.kappa} '
            f'on {self.map_name}',
            'met': bool(naive and bnb and naive / bnb >= self.at_least),
            'detail': (
                f'{naive:.3f} s / {bnb:.3f} s = {naive / bnb:.0f}×'
                if naive and bnb
                else NOT_MEASURED
            ),
        }


@dataclass(frozen=True)
class ExactWithin:
    """Branch and bound solves one (map, κ) within a time (if any) and a peak memory."""

    phase: str
    map_name: str
    kappa: int
    seconds: Optional[float]
    peak_mib: float
    discount: Optional[float] = None

    def evaluate(self, records: Sequence[dict]) -> dict:
        record = find(records, self.map_name, self.kappa, 'bnb', self.discount)
        limits = [f'< {self.seconds:g} s'] if self.seconds is not None else []
        limits.append(f'< {gib(self.peak_mib)} peak')
        at = '' if self.discount is None else f' at γ = {self.discount:g}'

        met = (
            solved(record)
            and record['peak_rss_mib'] < self.peak_mib
            and (self.seconds is None or record['total_seconds'] < self.seconds)
        )
        return {
            'target': f'κ = {self.kappa} on {self.map_name}{at} exactly in {" and ".join(limits)}',
            'met': bool(met),
            'detail': (
                f'{record["total_seconds"]:.3f} s, {record["peak_rss_mib"]:.0f} MiB peak, '
                f'error bound {record["error_bound"]:.1e}'
                if solved(record)
                else unsolved_detail(record)
            ),
        }


@dataclass(frozen=True)
class WorkerSpeedup:
    """Branch and bound on two worker processes at least ``at_least`` times faster than on one."""

    phase: str
    map_name: str
    kappa: int
    discount: Optional[float]
    at_least: float

    def evaluate(self, records: Sequence[dict]) -> dict:
        one, two = (
            seconds(find(records, self.map_name, self.kappa, method, self.discount))
            for method in ('bnb', 'bnb-2workers')
        )
        return {
            'target': f'B&B on two workers ≥ {self.at_least:g}× faster than on one at '
            f'κ = {self.kappa} on {self.map_name} (γ = {self.discount:g}), the same values',
            'met': bool(one and two and one / two >= self.at_least),
            'detail': f'{one:.1f} s / {two:.1f} s = {one / two:.2f}×' if one and two else
            NOT_MEASURED,
        }


@dataclass(frozen=True)
class NaiveReaches:
    """Naive solves one (map, κ) at all."""

    phase: str
    map_name: str
    kappa: int

    def evaluate(self, records: Sequence[dict]) -> dict:
        record = find(records, self.map_name, self.kappa, 'naive')
        return {
            'target': f'naive reaches κ = {self.kappa} on {self.map_name}',
            'met': solved(record),
            'detail': (
                f'{seconds(record):.2f} s, {record["peak_rss_mib"]:.0f} MiB peak'
                if solved(record)
                else unsolved_detail(record)
            ),
        }


def log_log_slope(sizes: Sequence[float], amounts: Sequence[float]) -> float:
    """Return the least-squares slope of log(amount) against log(size): 1 is linear growth."""
    return float(np.polyfit(np.log(sizes), np.log(amounts), 1)[0])


def solve_memory_mib(record: dict) -> float:
    """Return what the solve adds to the process's resident set (at least 1 MiB)."""
    return max(record['peak_rss_mib'] - record['rss_before_solve_mib'], 1.0)


def growth_slopes(
    records: Sequence[dict], maps: Sequence[str], kappa: int, method: str
) -> Optional[Tuple[float, float, int]]:
    """(time slope, memory slope, sizes) over the maps ``method`` solved at ``kappa``."""
    runs = [find(records, map_name, kappa, method) for map_name in maps]
    runs = [record for record in runs if solved(record)]
    if len(runs) < 2:
        return None
    states = [record['num_states'] for record in runs]
    return (
        log_log_slope(states, [seconds(record) for record in runs]),
        log_log_slope(states, [solve_memory_mib(record) for record in runs]),
        len(runs),
    )


@dataclass(frozen=True)
class LinearGrowth:
    """
    Branch and bound's time and solve memory at fixed κ grow at most about linearly in |S|.

    The growth is measured over ``maps``: the log-log slope is at most ``max_slope`` on all of
    them. Naive's slopes are reported beside.
    """

    phase: str
    maps: Tuple[str, ...]
    kappas: Tuple[int, ...]
    max_slope: float

    def evaluate(self, records: Sequence[dict]) -> dict:
        details, met = [], True
        for kappa in self.kappas:
            for method in ('bnb', 'naive'):
                slopes = growth_slopes(records, self.maps, kappa, method)
                complete = slopes is not None and slopes[2] == len(self.maps)
                if method == 'bnb':
                    met = met and complete and max(slopes[:2]) <= self.max_slope
                if slopes is None:
                    details.append(f'κ={kappa} {METHOD_NAMES[method]}: {NOT_MEASURED}')
                    continue
                details.append(
                    f'κ={kappa} {METHOD_NAMES[method]}: time slope {slopes[0]:.2f}, '
                    f'memory slope {slopes[1]:.2f} ({slopes[2]} of {len(self.maps)} '
                    'sizes)'
                )
        return {
            'target': (
                f'B&B time and memory at κ = {kappa_range(self.kappas)} grow about '
                f'linearly in |S| from {self.maps[0]} to {self.maps[-1]} (log-log slope '
                f'≤ {self.max_slope:g}; memory is peak minus the resident set before '
                'the solve)'
            ),
            'met': bool(met),
            'detail': '; '.join(details),
        }


@dataclass(frozen=True)
class ScheduleCost:
    """
    A pass schedule costs about the sum of its one-gap solves: at most ``at_most`` times it.

    The schedule's record has the gaps as its ``kappa`` text ('4,8,6'); the periods' records
    the gaps. Solve times only (the map is formulated the same way for all).
    """

    phase: str
    map_name: str
    gaps: Tuple[int, ...]
    at_most: float

    def evaluate(self, records: Sequence[dict]) -> dict:
        period = ','.join(map(str, self.gaps))
        text = (
            f'B&B on the schedule [{period}] of {self.map_name} costs at most '
            f'{self.at_most:g}× the sum of its one-gap solves'
        )
        scheduled = find(records, self.map_name, period, 'bnb')
        one_gap = [find(records, self.map_name, gap, 'bnb') for gap in self.gaps]
        if not solved(scheduled) or not all(solved(record) for record in one_gap):
            return {'target': text, 'met': False, 'detail': NOT_MEASURED}
        total = sum(record['solve_seconds'] for record in one_gap)
        ratio = scheduled['solve_seconds'] / total
        parts = ' + '.join(f'{record["solve_seconds"]:.2f}' for record in one_gap)
        return {
            'target': text,
            'met': ratio <= self.at_most,
            'detail': (
                f'{scheduled["solve_seconds"]:.2f} s ({scheduled["iterations"]} rounds) against '
                f'{parts} = {total:.2f} s: {ratio:.2f}×'
            ),
        }


def loop_result(
    records: Sequence[dict], map_name: str, kappa: int, strategy: str, probability: float
) -> Optional[dict]:
    """Return one (strategy, p) result of the missed-pass phase's loop record, or None."""
    record = find(records, map_name, kappa, 'loop')
    if not record or record['status'] != MEASURED:
        return None
    for result in record['results']:
        if (result['strategy'], result['miss_probability']) == (strategy, probability):
            return result
    return None


@dataclass(frozen=True)
class ContinueBeatsWaiting:
    """
    Passes missed at ``probability``: continue loses at most ``max_loss_percent`` of U*(start).

    And its mean return is at least ``margin`` above wait's, at (map, κ).
    """

    phase: str
    map_name: str
    kappa: int
    probability: float
    max_loss_percent: float
    margin: float

    def evaluate(self, records: Sequence[dict]) -> dict:
        text = (
            f'{self.map_name} κ = {self.kappa}, {self.probability:.0%} of the passes missed: '
            f'continue within {self.max_loss_percent:g} % of U*(start) and ≥ {self.margin:g} '
            'above wait'
        )
        going, waiting = (
            loop_result(records, self.map_name, self.kappa, strategy, self.probability)
            for strategy in ('continue', 'wait')
        )
        if going is None or waiting is None:
            return {'target': text, 'met': False, 'detail': NOT_MEASURED}
        lead = going['mean'] - waiting['mean']
        return {
            'target': text,
            'met': going['loss_percent'] <= self.max_loss_percent and lead >= self.margin,
            'detail': f'continue {going["mean"]:.1f} ± {going["ci95"]:.1f} '
            f'({going["loss_percent"]:.2f} % below), wait {waiting["mean"]:.1f} ± '
            f'{waiting["ci95"]:.1f}: {lead:.1f} above',
        }


@dataclass(frozen=True)
class SameWithoutMisses:
    """With no pass missed, continue and wait run the same loop: equal returns on every case."""

    phase: str

    def evaluate(self, records: Sequence[dict]) -> dict:
        text = 'no pass missed: continue and wait return the same'
        loops = [r for r in records if r['method'] == 'loop' and r['status'] == MEASURED]
        unequal = []
        for record in loops:
            going, waiting = (
                loop_result(records, record['map_name'], record['kappa'], strategy, 0.0)
                for strategy in ('continue', 'wait')
            )
            if going is None or waiting is None or going['mean'] != waiting['mean']:
                unequal.append(f'{record["map_name"]} κ={record["kappa"]}')
        return {
            'target': text,
            'met': bool(loops) and not unequal,
            'detail': f'{len(loops)} maps'
            + (f'; not equal at {", ".join(unequal)}' if unequal else ', equal on all'),
        }


@dataclass(frozen=True)
class BeliefPlanningWithin:
    """best_sequence_for_belief within ``seconds`` from every belief timed at (map, length)."""

    phase: str
    map_name: str
    length: int
    seconds: float

    def evaluate(self, records: Sequence[dict]) -> dict:
        record = find(records, self.map_name, self.length, 'belief')
        text = (
            f'best_sequence_for_belief < {self.seconds:g} s on {self.map_name} at L = '
            f'{self.length}'
        )
        if not record or record['status'] != MEASURED:
            return {'target': text, 'met': False, 'detail': unsolved_detail(record)}
        slowest, median = max(record['seconds']), float(np.median(record['seconds']))
        return {
            'target': text,
            'met': slowest < self.seconds,
            'detail': f'slowest {slowest:.4f} s, median {median:.4f} s over '
            f'{len(record["seconds"])} beliefs of {min(record["supports"])}–'
            f'{max(record["supports"])} cells',
        }


TARGETS = (
    FasterThanNaive('paper', maps=('rover_6x11', 'rover_4x7'), kappas=tuple(range(4, 10))),
    Speedup('paper', 'rover_6x11', kappa=8, at_least=50),
    ExactWithin('extension', 'rover_6x11', kappa=12, seconds=60, peak_mib=4096),
    NaiveReaches('paper', 'rover_6x11', kappa=9),
    FasterThanNaive(
        'scaling',
        maps=tuple(bench_name(size, size) for size in (20, 30, 50)),
        kappas=tuple(range(4, 10)),
    ),
    ExactWithin('scaling', bench_name(50, 50), kappa=8, seconds=10, peak_mib=1024),
    ExactWithin('scaling', bench_name(100, 100), kappa=8, seconds=60, peak_mib=4096),
    ExactWithin('extension', 'rover_6x11', kappa=27, seconds=None, peak_mib=2048),
    ExactWithin('scaling', bench_name(200, 200), 8, seconds=60, peak_mib=2048, discount=0.99),
    ExactWithin('scaling', bench_name(300, 300), 8, seconds=180, peak_mib=4096, discount=0.99),
    WorkerSpeedup('scaling', bench_name(200, 200), 8, discount=0.99, at_least=1.7),
    LinearGrowth(
        'scaling',
        maps=tuple(bench_name(size, size) for size in (30, 50, 100)),
        kappas=(6, 8),
        max_slope=1.2,
    ),
    ScheduleCost(
        'schedule', FULL_PLAN.schedule.map_name, gaps=FULL_PLAN.schedule.gaps, at_most=1.25
    ),
    ContinueBeatsWaiting(
        'missed', 'rover_6x11', kappa=6, probability=0.2, max_loss_percent=4, margin=80
    ),
    SameWithoutMisses('missed'),
    BeliefPlanningWithin('missed', bench_name(100, 100), length=8, seconds=0.1),
)


def evaluate_targets(
    records: Sequence[dict], phases: Iterable[str] = PHASES, targets: Iterable = TARGETS
) -> List[dict]:
    """Return the targets of the phases that ran, evaluated on their records."""
    phases = set(phases)
    return [target.evaluate(records) for target in targets if target.phase in phases]
