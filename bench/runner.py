"""
Runs bench/measure_one.py children one at a time and keeps their records.

Every child gets OPENBLAS/OMP/MKL_NUM_THREADS=1, a timeout and an address-space cap, so a
slow or large run ends as status ``timeout`` or ``memory`` instead of hanging the benchmark
or swapping a shared machine. Naive runs whose estimated peak memory or time exceeds the
limits are not started (status ``skipped``, with the estimate). Pairs of methods that each
take under ``FAST_ROUND_SECONDS`` run in alternating rounds, so that both see the same
state of the machine.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
import subprocess
import sys
import time
from typing import Dict, Optional, Sequence, Tuple

from bench.tree_memory import run_sampled

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
THREAD_VARIABLES = ('OPENBLAS_NUM_THREADS', 'OMP_NUM_THREADS', 'MKL_NUM_THREADS')
FAST_ROUND_SECONDS = 1.0
SHIPPED_MAPS = {
    'rover_6x11': 'config/maps/rover_6x11.yaml',
    'rover_4x7': 'config/maps/rover_4x7.yaml',
    'counterexample': 'config/maps/counterexample.yaml',
}


class NaiveCostEstimate:
    """
    Estimates of naive's peak memory and solve time from |S|, |A| and κ.

    Naive's peak ≈ baseline + factor · |S|·|A|^(κ−1) · 8 bytes (its backup arrays), and
    its solve time ≈ rate · |S|·|A|^κ.

    The memory factor starts at ``default_factor`` and is replaced by the largest ratio
    measured on naive runs whose arrays are at least ``calibration_mib``; the rate (one per
    method, as value iteration sweeps far more often) is the largest measured on runs whose
    solve took at least ``calibration_seconds``, and is unknown before the first such run.
    """

    def __init__(
        self,
        default_factor: float = 3.0,
        calibration_mib: float = 4.0,
        calibration_seconds: float = 1.0,
    ) -> None:
        self.factor = default_factor
        self.baseline_mib = 64.0
        self.calibration_mib = calibration_mib
        self.calibration_seconds = calibration_seconds
        self.calibrated_from = []
        self.rates: Dict[str, float] = {}
        self._ratios = []

    @staticmethod
    def array_mib(num_states: int, num_actions: int, kappa: int) -> float:
        return num_states * num_actions ** (kappa - 1) * 8 / 1024.0**2

    def peak_mib(self, num_states: int, num_actions: int, kappa: int) -> float:
        return self.baseline_mib + self.factor * self.array_mib(num_states, num_actions, kappa)

    def solve_seconds(
        self, method: str, num_states: int, num_actions: int, kappa: int
    ) -> Optional[float]:
        rate = self.rates.get(method)
        return None if rate is None else rate * num_states * num_actions**kappa

    def calibrate(self, record: dict) -> None:
        if record.get('status') != 'ok':
            return
        shape = (record['num_states'], record['num_actions'], record['kappa'])
        if record['solve_seconds'] >= self.calibration_seconds:
            rate = record['solve_seconds'] / (shape[0] * shape[1] ** shape[2])
            self.rates[record['method']] = max(rate, self.rates.get(record['method'], 0.0))
        array = self.array_mib(*shape)
        self.baseline_mib = record['rss_before_solve_mib']
        if array < self.calibration_mib:
            return
        self._ratios.append((record['peak_rss_mib'] - record['rss_before_solve_mib']) / array)
        source = f'{record["map_name"]} κ={record["kappa"]}'
        if record['discount_override'] is not None:
            source += f' γ={record["discount_override"]:g}'
        self.calibrated_from.append(source)
        self.factor = max(self._ratios)

    def describe(self) -> str:
        source = (
            ', '.join(self.calibrated_from)
            if self.calibrated_from
            else 'default, not yet calibrated'
        )
        return (
            f'naive peak ≈ {self.baseline_mib:.0f} MiB + {self.factor:.2f} × |S|·|A|^(κ−1)·8 B '
            f'(factor from {source})'
        )

    def describe_time(self) -> str:
        if not self.rates:
            return 'naive solve time not yet calibrated'
        rates = ', '.join(f'{method} {rate:.2e} s' for method, rate in sorted(self.rates.items()))
        return f'naive solve ≈ rate × |S|·|A|^κ with rate {rates} (the slowest measured)'


class Runner:
    """Runs measure_one.py children one at a time and keeps their records."""

    def __init__(self, args) -> None:
        self.args = args
        self.records = []
        self.environment = dict(os.environ, **dict.fromkeys(THREAD_VARIABLES, '1'))
        self.estimate = NaiveCostEstimate()
        self.maps = dict(SHIPPED_MAPS)
        self.shapes = {}

    def add_map(self, map_name: str, path: Path) -> None:
        """Make a map file measurable under ``map_name`` (recorded relative to the repository)."""
        path = Path(path).resolve()
        self.maps[map_name] = str(path.relative_to(REPO) if path.is_relative_to(REPO) else path)

    def shape(self, map_name: str):
        """(|S|, |A|) of a map."""
        if map_name not in self.shapes:
            from psomdp_core.maps.gridworld import load_map

            model = load_map(REPO / self.maps[map_name]).model
            self.shapes[map_name] = (model.num_states, model.num_actions)
        return self.shapes[map_name]

    def run_alternating(
        self,
        map_name: str,
        kappa: int,
        methods: Sequence[str],
        discount=None,
        timeout=None,
        rounds: Optional[int] = None,
    ) -> list:
        """
        Every method once.

        While every run of a round took under FAST_ROUND_SECONDS, more rounds in the same
        alternation (up to ``rounds``, by default --rounds), so that methods compared at a
        few milliseconds see the same state of a shared machine. Keeps each method's
        fastest solve; ``compared_seconds`` adds the fastest formulate of all these runs
        (the same code for every method — loading the map — so its noise must not decide a
        comparison).
        """
        runs = [(kappa, method) for method in methods]
        return self.run_rounds(map_name, runs, discount, timeout, rounds)

    def run_rounds(
        self,
        map_name: str,
        runs: Sequence[Tuple[object, str]],
        discount=None,
        timeout=None,
        rounds: Optional[int] = None,
        every_round: bool = False,
    ) -> list:
        """
        Every (period, method) of ``runs`` once per round, as :meth:`run_alternating` does.

        With ``every_round``, all the ``rounds`` are played however long the runs take (for
        runs compared with each other on a loaded machine).
        """

        def one_round():
            return [
                self.measure(map_name, kappa, method, discount, timeout) for kappa, method in runs
            ]

        most = self.args.rounds if rounds is None else min(rounds, self.args.rounds)
        played = [one_round()]
        while len(played) < most and (
            every_round
            or all(
                record['status'] == 'ok' and record['total_seconds'] < FAST_ROUND_SECONDS
                for record in played[-1]
            )
        ):
            played.append(one_round())
        finished = [record for record in sum(played, []) if record['status'] == 'ok']
        formulate = min((record['formulate_seconds'] for record in finished), default=None)
        kept = []
        for column in zip(*played):
            done = [record for record in column if record['status'] == 'ok']
            if not done:
                kept.append(self.keep(column[0]))
                continue
            best = min(done, key=lambda record: record['solve_seconds'])
            kept.append(
                self.keep(
                    dict(
                        best,
                        rounds=len(column),
                        round_solve_seconds=[record['solve_seconds'] for record in done],
                        shared_formulate_seconds=formulate,
                        compared_seconds=formulate + best['solve_seconds'],
                    )
                )
            )
        return kept

    def run(self, map_name: str, kappa: int, method: str, discount=None, timeout=None) -> dict:
        return self.keep(self.measure(map_name, kappa, method, discount, timeout))

    def skip(
        self,
        map_name: str,
        kappa: int,
        method: str,
        reason: str,
        message: str,
        timeout=None,
        discount=None,
    ) -> dict:
        """Keep a run that is not started: ``reason`` is short (a table cell), ``message`` full."""
        return self.keep(
            dict(
                self.base_record(map_name, kappa, method, discount, timeout),
                status='skipped',
                skip_reason=reason,
                message=message,
            )
        )

    def base_record(self, map_name, kappa, method, discount, timeout) -> dict:
        return {
            'map_name': map_name,
            'map': self.maps[map_name],
            'kappa': kappa,
            'method': method,
            'discount_override': discount,
            'timeout_seconds': timeout or self.args.timeout,
            'memory_limit_gib': self.args.memory_limit_gib,
        }

    def naive_skip(self, base: dict) -> Optional[dict]:
        """
        Return the skipped record of a naive run that is estimated to exceed the limits.

        A run exceeds them when its estimated peak memory or its estimated solve time is over its
        limit; otherwise there is no record (None).
        """
        shape = (*self.shape(base['map_name']), base['kappa'])
        estimate = self.estimate.peak_mib(*shape)
        base['naive_estimate_mib'] = estimate
        if estimate > self.args.naive_memory_gib * 1024:
            return dict(
                base,
                status='skipped',
                skip_reason=f'est. {estimate / 1024:.1f} GiB',
                message=f'estimated peak {estimate / 1024:.1f} GiB > '
                f'{self.args.naive_memory_gib:g} GiB ({self.estimate.describe()})',
            )
        duration = self.estimate.solve_seconds(base['method'], *shape)
        if duration is not None:
            base['naive_estimate_seconds'] = duration
            if duration > base['timeout_seconds']:
                return dict(
                    base,
                    status='skipped',
                    skip_reason=f'est. {duration:.0f} s',
                    message=f'estimated solve {duration:.0f} s > timeout '
                    f'{base["timeout_seconds"]:g} s '
                    f'({self.estimate.describe_time()})',
                )
        return None

    def measure(self, map_name: str, kappa: int, method: str, discount=None, timeout=None) -> dict:
        """
        Run one measure_one.py child (or skip a naive run bound to fail); return its record.

        Branch and bound at an overridden discount (the slowly discounted runs) is also checked
        for exactness (``--check-exactness``, :mod:`bench.exactness`).
        """
        base = self.base_record(map_name, kappa, method, discount, timeout)
        if method.startswith('naive'):
            skipped = self.naive_skip(base)
            if skipped is not None:
                return skipped
        command = [
            sys.executable,
            str(BENCH / 'measure_one.py'),
            self.maps[map_name],
            str(kappa),
            method,
            '--memory-limit-gib',
            str(self.args.memory_limit_gib),
        ]
        if discount is not None:
            command += ['--discount', str(discount)]
            if method.startswith('bnb') and isinstance(kappa, int):
                command.append('--check-exactness')
        return self.child(command, base)

    def child(self, command: Sequence[str], base: dict) -> dict:
        """
        Return ``base`` with the JSON line that ``command`` prints, or the command's failure.

        The child's last line on stdout is its record; it gets ``base['timeout_seconds']``.
        ``peak_tree_pss_mib`` is the peak memory of the child and its workers together
        (:mod:`bench.tree_memory`).
        """
        timeout = base['timeout_seconds']
        started = time.perf_counter()
        try:
            done, tree_pss = run_sampled(command, timeout, cwd=REPO, env=self.environment)
        except subprocess.TimeoutExpired:
            return dict(
                base,
                status='timeout',
                wall_seconds=time.perf_counter() - started,
                message=f'no result within {timeout:g} s',
            )
        lines = done.stdout.strip().splitlines()
        try:
            record = dict(base, **json.loads(lines[-1]))
        except (IndexError, ValueError):
            record = dict(
                base,
                status='error',
                message=f'exit {done.returncode}, no result; '
                f'stderr: {done.stderr.strip()[-2000:]}',
            )
        record['wall_seconds'] = time.perf_counter() - started
        if tree_pss is not None:
            record['peak_tree_pss_mib'] = tree_pss
        return record

    def keep(self, record: dict) -> dict:
        if record['method'].startswith('naive'):
            self.estimate.calibrate(record)
        self.records.append(record)
        print(progress_line(record), flush=True)
        return record


def progress_line(record: dict) -> str:
    where = f'{record["map_name"]:<14} κ={record["kappa"]:<2} {record["method"]:<8}'
    if record['discount_override'] is not None:
        where += f' γ={record["discount_override"]:g}'
    estimate = (
        f'  [naive estimate {record["naive_estimate_mib"]:.0f} MiB]'
        if 'naive_estimate_mib' in record
        else ''
    )
    if record['status'] != 'ok':
        return f'  {where}  {record["status"].upper()}: {record.get("message", "")}{estimate}'
    rounds = f', fastest of {record["rounds"]} rounds' if record.get('rounds', 1) > 1 else ''
    survivors = ''
    if record['levels']:
        survivors = '  survivors/level ' + ','.join(
            str(level['survivors']) for level in record['levels']
        )
    return (
        f'  {where}  formulate {record["formulate_seconds"]:.4f} s  '
        f'solve {record["solve_seconds"]:.4f} s (median of {record["repeats"]}{rounds})  '
        f'peak {record["peak_rss_mib"]:.0f} MiB  U*(start) {record["start_value"]:.6f}  '
        f'±{record["error_bound"]:.1e}  iters {record["iterations"]}{survivors}{estimate}'
    )
