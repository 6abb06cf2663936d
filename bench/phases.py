"""
What the benchmark measures: its phases, declared as data in ``FULL_PLAN`` / ``QUICK_PLAN``.

1. ``paper``: the paper's maps (rover_6x11, rover_4x7), κ = 4..9, naive and branch and bound
   (the paper's Fig. 4).
2. ``extension``: branch and bound alone on rover_6x11 from the next κ upward until a run
   takes more than --extension-seconds (but at least up to ``extension_at_least``), or up
   to the longest period whose sequences have 64-bit codes (psomdp_core.solvers.sequences).
3. ``slow``: slowly discounted models (γ ≥ 0.99); naive by policy iteration and by value
   iteration, and branch and bound.
4. ``scaling``: seeded random square grids (bench/random_maps.py) of growing size, κ over
   ``scaling.kappas``, both methods. The required periods run first on every size; the
   others while the phase's --scaling-budget lasts. A run is not started where the same
   method already failed (timeout or memory) on a map no larger at a κ no larger.
5. ``schedule``: branch and bound on a pass schedule (``schedule.gaps``, one search per
   phase in every improvement step) and on each of its gaps as a period, on a seeded random
   grid: the schedule should cost about the sum of its one-gap solves.
6. ``missed``: passes missed independently with probability p = 0, 0.1, 0.2, 0.3 in the
   closed loop of the nodes (psomdp_core.execution.closed_loop), both strategies — continue
   (plan the gap from the belief) and wait (the no-op until the next check-in) — on the
   shipped maps and a random 30×30 map; and the time of best_sequence_for_belief on the
   scaling phase's random maps (bench/measure_missed.py).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path
import sys
import tempfile
import time
from typing import Optional, Sequence, Tuple

from bench.random_maps import bench_name, SEED, write_random_map
from bench.records import BUDGET_REASON, FAILED
from bench.runner import BENCH, Runner

PHASES = ('paper', 'extension', 'slow', 'scaling', 'schedule', 'missed')
METHODS = ('naive', 'bnb')


@dataclass(frozen=True)
class ScalingPlan:
    """
    Random size × size grids drawn from ``seed``; ``required_kappas`` on every size.

    At most ``rounds`` alternating rounds for fast pairs (fewer than the paper maps get).

    At the maps' γ = 0.95 the far side of a large map is not worth the trip (most of the
    100×100 map waits with the no-op, U*(start) = 0), so every size is solved again at
    ``slow_discount`` for each of ``slow_kappas`` by ``slow_methods`` (branch and bound on one
    and on two worker processes; naive meets γ ≥ 0.99 in the ``slow`` phase), where every cell
    is worth driving from, and so are the larger ``slow_sizes`` (200×200 and 300×300: the
    real-scale maps of issue #17), each run with the benchmark's --timeout. The pair
    ``speedup_pair`` (size, κ) of the two-worker target plays ``speedup_rounds`` alternating
    rounds however long they take, each method's fastest kept: one round of each on this
    shared machine gave 1.56–1.78× for the same code.
    """

    sizes: Tuple[int, ...]
    kappas: Tuple[int, ...]
    required_kappas: Tuple[int, ...]
    seed: int = SEED
    rounds: int = 3
    slow_discount: float = 0.99
    slow_kappas: Tuple[int, ...] = ()
    slow_sizes: Tuple[int, ...] = ()
    slow_methods: Tuple[str, ...] = ('bnb',)
    speedup_pair: Optional[Tuple[int, int]] = None
    speedup_rounds: int = 1

    @property
    def slow_map_sizes(self) -> Tuple[int, ...]:
        """Return every size solved at ``slow_discount``: the phase's and ``slow_sizes``."""
        return tuple(sorted(set(self.sizes) | set(self.slow_sizes)))

    @property
    def map_names(self) -> Tuple[str, ...]:
        return tuple(bench_name(size, size) for size in self.slow_map_sizes)


@dataclass(frozen=True)
class SchedulePlan:
    """
    A size × size random grid from ``seed``, solved for ``gaps`` and for each gap alone.

    ``rounds`` alternating rounds of all of them, each run's fastest kept (a shared machine).
    """

    size: int
    gaps: Tuple[int, ...]
    seed: int = SEED
    rounds: int = 3

    @property
    def map_name(self) -> str:
        """Return the map's name in the records: not a scaling map's (whose κ are integers)."""
        return f'{bench_name(self.size, self.size)}_schedule'

    @property
    def period(self) -> str:
        """Return the schedule as the records' ``kappa`` and measure_one.py's PERIOD, 'g0,g1'."""
        return ','.join(map(str, self.gaps))


@dataclass(frozen=True)
class MissedPassPlan:
    """
    The missed-pass phase: ``cases`` (map name, pass schedule, episodes), each at every p.

    Every case runs at each miss probability of ``probabilities``; a schedule of one gap is a
    period κ (its records' ``kappa``), one of several is recorded as its gaps, e.g. '4,8,6'.

    A map name of the form random_NxN is the scaling phase's random map of that size; belief
    planning is timed on the random maps of ``belief_sizes`` at each of ``belief_lengths``, with
    the values of a solve at γ = ``belief_discount`` (where every cell is worth driving from).
    """

    cases: Tuple[Tuple[str, Tuple[int, ...], int], ...]
    probabilities: Tuple[float, ...] = (0.0, 0.1, 0.2, 0.3)
    belief_sizes: Tuple[int, ...] = (20, 30, 50, 100)
    belief_lengths: Tuple[int, ...] = (6, 8)
    belief_discount: float = 0.99
    seed: int = 1
    timeout_seconds: float = 900.0


@dataclass(frozen=True)
class Plan:
    """Every phase's maps and periods; ``phases`` are the ones a run does by default."""

    phases: Tuple[str, ...]
    paper_maps: Tuple[str, ...]
    paper_kappas: Tuple[int, ...]
    extension_map: str
    extension_at_least: int
    slow_cases: Tuple[Tuple[str, Optional[float], Tuple[int, ...]], ...]
    scaling: ScalingPlan
    schedule: SchedulePlan
    missed: MissedPassPlan


FULL_PLAN = Plan(
    phases=PHASES,
    paper_maps=('rover_6x11', 'rover_4x7'),
    paper_kappas=tuple(range(4, 10)),
    extension_map='rover_6x11',
    extension_at_least=12,
    slow_cases=(('counterexample', None, (2, 3, 4, 6, 8)), ('rover_6x11', 0.99, (4, 6, 8))),
    scaling=ScalingPlan(
        sizes=(20, 30, 50, 100),
        kappas=tuple(range(4, 10)),
        required_kappas=(6, 8),
        slow_kappas=(6, 8),
        slow_sizes=(200, 300),
        slow_methods=('bnb', 'bnb-2workers'),
        speedup_pair=(200, 8),
        speedup_rounds=3,
    ),
    schedule=SchedulePlan(size=50, gaps=(4, 8, 6)),
    missed=MissedPassPlan(
        cases=(
            ('rover_6x11', (6,), 10000),
            ('rover_6x11', (4, 8, 6), 10000),
            ('rover_4x7', (6,), 5000),
            ('random_30x30', (6,), 2000),
        ),
    ),
)
QUICK_PLAN = Plan(
    phases=('paper', 'slow', 'scaling', 'schedule'),
    paper_maps=FULL_PLAN.paper_maps,
    paper_kappas=tuple(range(4, 8)),
    extension_map=FULL_PLAN.extension_map,
    extension_at_least=FULL_PLAN.extension_at_least,
    slow_cases=(('counterexample', None, (2, 3, 4)), ('rover_6x11', 0.99, (4, 6))),
    scaling=ScalingPlan(sizes=(20, 30), kappas=(4, 5, 6), required_kappas=(6,)),
    schedule=SchedulePlan(size=20, gaps=(4, 8, 6)),
    missed=MissedPassPlan(
        cases=(('rover_6x11', (6,), 500),), belief_sizes=(20,), belief_lengths=(6,)
    ),
)


def run_paper_grid(runner: Runner, plan: Plan) -> None:
    kappas = plan.paper_kappas
    print(
        f'Phase paper: {", ".join(plan.paper_maps)}, κ = {kappas[0]}..{kappas[-1]}, '
        'naive and branch and bound'
    )
    for map_name in plan.paper_maps:
        for kappa in kappas:
            runner.run_alternating(map_name, kappa, METHODS)
    print(f'  {runner.estimate.describe()}')


def longest_codable_kappa(num_actions: int, ceiling: int) -> int:
    """Return the largest κ ≤ ``ceiling`` whose action sequences have 64-bit codes."""
    from psomdp_core.solvers.sequences import check_codable

    for kappa in range(ceiling, 0, -1):
        try:
            check_codable(num_actions, kappa)
            return kappa
        except ValueError:
            continue
    return 0


def run_extension(runner: Runner, plan: Plan) -> None:
    limit, at_least = runner.args.extension_seconds, plan.extension_at_least
    first = plan.paper_kappas[-1] + 1
    last = longest_codable_kappa(runner.shape(plan.extension_map)[1], runner.args.max_kappa)
    print(
        f'Phase extension: branch and bound alone on {plan.extension_map} from κ = {first} '
        f'until a run exceeds {limit:g} s (at least κ = {at_least}, at most κ = {last}: '
        '--max-kappa or the longest period with 64-bit sequence codes)'
    )
    for kappa in range(first, last + 1):
        record = runner.run(
            plan.extension_map, kappa, 'bnb', timeout=runner.args.extension_timeout
        )
        if record['status'] != 'ok':
            if kappa >= at_least:
                break
            continue
        if record['total_seconds'] > limit and kappa >= at_least:
            break


def run_slow_discount(runner: Runner, plan: Plan) -> None:
    print(
        'Phase slow: slowly discounted models (naive by policy iteration and by value '
        'iteration, branch and bound)'
    )
    for map_name, discount, kappas in plan.slow_cases:
        for kappa in kappas:
            runner.run_alternating(map_name, kappa, METHODS, discount)
            runner.run(map_name, kappa, 'naive-vi', discount, timeout=runner.args.vi_timeout)


def dominating_failure(
    runner: Runner, map_name: str, kappa: int, method: str, timeout: float
) -> Optional[dict]:
    """
    Return a failed run of ``method`` that says this run would fail too.

    Its map has no more states, its κ is no larger, and its timeout is no shorter (or it ran out of
    memory).
    """
    num_states = runner.shape(map_name)[0]
    for record in runner.records:
        if (
            record['method'] == method
            and record['status'] in FAILED
            and record['discount_override'] is None
            and record['kappa'] <= kappa
            and runner.shape(record['map_name'])[0] <= num_states
            and (record['status'] == 'memory' or record['timeout_seconds'] >= timeout)
        ):
            return record
    return None


def scaling_order(scaling: ScalingPlan) -> Sequence[Tuple[int, int, bool]]:
    """(size, κ, required) in run order: required periods on every size first."""
    every = [(size, kappa) for size in scaling.sizes for kappa in scaling.kappas]
    return [(size, kappa, True) for size, kappa in every if kappa in scaling.required_kappas] + [
        (size, kappa, False) for size, kappa in every if kappa not in scaling.required_kappas
    ]


def write_scaling_maps(runner: Runner, scaling: ScalingPlan) -> Path:
    """Draw the phase's maps into a fresh directory under bench/runs/ (git-ignored)."""
    (BENCH / 'runs').mkdir(exist_ok=True)
    directory = Path(tempfile.mkdtemp(prefix='maps-', dir=BENCH / 'runs'))
    for size, name in zip(scaling.slow_map_sizes, scaling.map_names):
        path = write_random_map(
            directory / f'{name}_seed{scaling.seed}.yaml', size, size, scaling.seed
        )
        runner.add_map(name, path)
    return directory


def run_scaling(runner: Runner, plan: Plan) -> None:
    scaling = plan.scaling
    budget, timeout = runner.args.scaling_budget, runner.args.scaling_timeout
    directory = write_scaling_maps(runner, scaling)
    sizes = ', '.join(f'{name} ({runner.shape(name)[0]} states)' for name in scaling.map_names)
    first = [str(kappa) for kappa in scaling.kappas if kappa in scaling.required_kappas]
    print(
        f'Phase scaling: {sizes} in {directory}; κ = {scaling.kappas[0]}..{scaling.kappas[-1]}'
        f' (κ = {", ".join(first) or "none"} on every size first, the rest within '
        f'{budget:g} s), {timeout:g} s per run'
    )
    started = time.perf_counter()
    for size, kappa, required in scaling_order(scaling):
        spent = time.perf_counter() - started
        run_scaling_pair(
            runner, scaling, bench_name(size, size), kappa, None if required else spent
        )
    for size in scaling.slow_map_sizes:
        for kappa in scaling.slow_kappas:
            run_scaling_pair(
                runner,
                scaling,
                bench_name(size, size),
                kappa,
                None,
                scaling.slow_discount,
                scaling.slow_methods,
                runner.args.timeout,
                scaling.speedup_rounds if (size, kappa) == scaling.speedup_pair else None,
            )


def run_scaling_pair(
    runner: Runner,
    scaling: ScalingPlan,
    map_name: str,
    kappa: int,
    spent: Optional[float],
    discount: Optional[float] = None,
    candidates: Sequence[str] = METHODS,
    timeout: Optional[float] = None,
    speedup_rounds: Optional[int] = None,
) -> None:
    """
    Run the ``candidates`` methods on one scaling map and κ (at ``discount``, or the map's γ).

    Each run gets ``timeout`` seconds (default: the phase's --scaling-timeout). With
    ``speedup_rounds`` the methods play that many alternating rounds however long they take
    (at most --rounds); else the phase's ``rounds`` while they are fast.

    A method is skipped when its failure on a map no larger at a κ no larger (at the map's γ) says
    it would fail, and, for a pair with the phase's time ``spent`` (None for a required pair), when
    the budget is spent.
    """
    budget = runner.args.scaling_budget
    timeout = runner.args.scaling_timeout if timeout is None else timeout
    methods = []
    for method in candidates:
        failure = dominating_failure(runner, map_name, kappa, method, timeout)
        if spent is not None and spent > budget:
            runner.skip(
                map_name,
                kappa,
                method,
                BUDGET_REASON,
                f'the scaling budget of {budget:g} s is spent ({spent:.0f} s)',
                timeout,
                discount,
            )
        elif failure is not None:
            where = f'{failure["map_name"]} κ={failure["kappa"]}'
            runner.skip(
                map_name,
                kappa,
                method,
                f'{failure["status"]} at {where}',
                f'{method} failed ({failure["status"]}) on {where}, a map no larger '
                'at a κ no larger',
                timeout,
                discount,
            )
        else:
            methods.append(method)
    if methods and speedup_rounds is not None:
        runs = [(kappa, method) for method in methods]
        runner.run_rounds(map_name, runs, discount, timeout, speedup_rounds, every_round=True)
    elif methods:
        runner.run_alternating(
            map_name, kappa, methods, discount, timeout=timeout, rounds=scaling.rounds
        )


def run_schedule(runner: Runner, plan: Plan) -> None:
    schedule = plan.schedule
    (BENCH / 'runs').mkdir(exist_ok=True)
    directory = Path(tempfile.mkdtemp(prefix='schedule-', dir=BENCH / 'runs'))
    path = write_random_map(
        directory / f'{schedule.map_name}_seed{schedule.seed}.yaml',
        schedule.size,
        schedule.size,
        schedule.seed,
    )
    runner.add_map(schedule.map_name, path)
    print(
        f'Phase schedule: branch and bound on {schedule.map_name} ({path}) for the pass '
        f'schedule [{schedule.period}] and for each of its gaps as a period, '
        f'{schedule.rounds} alternating rounds'
    )
    periods = [schedule.period, *sorted(set(schedule.gaps))]
    runs = [(period, 'bnb') for period in periods]
    runner.run_rounds(schedule.map_name, runs, rounds=schedule.rounds, every_round=True)


def run_missed_passes(runner: Runner, plan: Plan) -> None:
    missed = plan.missed
    names = {bench_name(size, size): size for size in missed.belief_sizes}
    names.update(
        (name, int(name.split('x')[-1]))
        for name, _, _ in missed.cases
        if name.startswith('random_')
    )
    sizes = tuple(sorted(set(names.values())))
    directory = write_scaling_maps(runner, replace(plan.scaling, sizes=sizes))
    probabilities = ','.join(f'{p:g}' for p in missed.probabilities)
    print(
        f'Phase missed: passes missed with p = {probabilities}, continue and wait, on '
        f'{", ".join(name for name, _, _ in missed.cases)} (maps in {directory}); '
        f'best_sequence_for_belief on {", ".join(bench_name(n, n) for n in missed.belief_sizes)}'
    )
    script = str(BENCH / 'measure_missed.py')
    for map_name, schedule, episodes in missed.cases:
        gaps = ','.join(map(str, schedule))
        kappa = schedule[0] if len(schedule) == 1 else gaps
        base = runner.base_record(map_name, kappa, 'loop', None, missed.timeout_seconds)
        command = [sys.executable, script, 'loop', runner.maps[map_name], gaps]
        command += ['--probabilities', probabilities, '--episodes', str(episodes)]
        runner.keep(runner.child([*command, '--seed', str(missed.seed)], base))
    for size in missed.belief_sizes:
        for length in missed.belief_lengths:
            map_name = bench_name(size, size)
            base = runner.base_record(map_name, length, 'belief', None, missed.timeout_seconds)
            command = [sys.executable, script, 'belief', runner.maps[map_name], str(length)]
            runner.keep(
                runner.child([*command, '--discount', str(missed.belief_discount)], base)
            )


RUNS = {
    'paper': run_paper_grid,
    'extension': run_extension,
    'slow': run_slow_discount,
    'scaling': run_scaling,
    'schedule': run_schedule,
    'missed': run_missed_passes,
}
