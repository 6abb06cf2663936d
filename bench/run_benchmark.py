#!/usr/bin/env python3
"""`make bench`: the paper's Fig. 4 (time to formulate and solve vs κ) redrawn with our solvers.

Every measurement is bench/measure_one.py in its own process (one map, κ, method and
discount), run one after another with OPENBLAS/OMP/MKL_NUM_THREADS=1 so that timings on a
small shared machine are stable. Where naive and branch and bound both take under a second,
they run in alternating rounds (naive, B&B, naive, B&B, …; --rounds) and each method's
fastest round is kept, so that both see the same state of the machine. Phases:

1. rover_6x11 and rover_4x7, κ = 4..9: naive and branch and bound. Naive is skipped where
   its estimated peak memory exceeds --naive-memory-gib (the estimate is printed).
2. Branch and bound alone on rover_6x11 from κ = 10 upward until a run takes more than
   --extension-seconds (but at least up to κ = 12), or up to the longest period whose
   sequences have 64-bit codes (κ = 27 with 5 actions; psomdp_core.sequences).
3. Slowly discounted models (γ ≥ 0.99): the counterexample map, and rover_6x11 with the
   discount overridden to 0.99; naive by policy iteration and by value iteration, and
   branch and bound.

Every (map, κ, discount) solved by more than one method must agree on the values to within
the larger of the two error bounds plus 1e-9; otherwise (or when a run fails) the exit
status is 1. Writes bench/results.json, bench/fig4.png and the README section
"## Benchmark" (between its bench markers). --quick (κ ≤ 7, no extension, fewer slow
models) writes to a temporary directory and leaves the README alone unless --out/--readme say otherwise.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import shlex
import subprocess
import sys
import tempfile
import time
from pathlib import Path

BENCH = Path(__file__).resolve().parent
REPO = BENCH.parent
sys.path.insert(0, str(REPO))

MAPS = {
    "rover_6x11": "config/maps/rover_6x11.yaml",
    "rover_4x7": "config/maps/rover_4x7.yaml",
    "counterexample": "config/maps/counterexample.yaml",
}
PAPER_MAPS = ("rover_6x11", "rover_4x7")
EXTENSION_MAP = "rover_6x11"
THREAD_VARIABLES = ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS")
AGREEMENT_SLACK = 1e-9
FAST_ROUND_SECONDS = 1.0
BEGIN_MARKER = "<!-- bench:begin -->"
END_MARKER = "<!-- bench:end -->"
README_HEADING = "## Benchmark"
README_INTRO = f"""{README_HEADING}

`make bench` (not part of `make test`; about 12 minutes on the 2-core machine below) redraws the
paper's Fig. 4 — time to formulate and solve a navigation PSO-MDP vs the check-in period κ —
with this package's solvers, into `bench/fig4.png`, and writes every measurement (times, peak
memory, values, error bounds, surviving prefixes per level, machine) to `bench/results.json`.
Each run is `bench/measure_one.py MAP KAPPA METHOD [--discount G]` in its own process with
`OPENBLAS_NUM_THREADS=OMP_NUM_THREADS=MKL_NUM_THREADS=1`; runs under a second are repeated
and the median is reported, and where naive and B&B both take under a second they run in
alternating rounds (`--rounds`, 5 by default: naive, B&B, naive, …, each its own process) and
each method's fastest solve is reported, so that millisecond comparisons see the same state
of this shared machine. Both methods formulate with the same code (loading the map into a
`PSOMDP`, the "formulate s" column: the fastest of all runs of the pair), so the naive and
B&B columns are that shared formulate time plus each method's own solve time. "naive" is
policy iteration on the composite-action MDP over all |A|^κ sequences (Definition 4), "naive
VI" the same MDP by value iteration, "B&B" the branch and bound solver. Each child has a timeout and a 16 GiB address-space cap; naive is skipped where
its estimated peak (printed, calibrated on the smaller κ) exceeds 16 GiB. Wherever two methods
solved the same model their values must agree to within the larger error bound plus 1e-9, or
the benchmark fails. `.venv/bin/python bench/run_benchmark.py --quick` (κ ≤ 7, no extension)
is for development and writes to a temporary directory.

The tables below are rewritten by every full run.
"""


# ----------------------------------------------------------------------------- machine


def meminfo_mib(field: str) -> float:
    for line in Path("/proc/meminfo").read_text().splitlines():
        if line.startswith(field + ":"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def cpu_model() -> str:
    for line in Path("/proc/cpuinfo").read_text().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


def machine_info() -> dict:
    import numpy
    import scipy

    return {
        "nproc": os.cpu_count(),
        "usable_cpus": len(os.sched_getaffinity(0)),
        "cpu": cpu_model(),
        "memory_total_mib": meminfo_mib("MemTotal"),
        "memory_available_mib_at_start": meminfo_mib("MemAvailable"),
        "load_average_at_start": list(os.getloadavg()),
        "platform": platform.platform(),
        "python": platform.python_version(),
        "numpy": numpy.__version__,
        "scipy": scipy.__version__,
    }


def machine_line(machine: dict) -> str:
    return (
        f"{machine['nproc']} cores ({machine['cpu']}), {machine['memory_total_mib'] / 1024:.1f} GiB memory, "
        f"{machine['platform']}, Python {machine['python']}, NumPy {machine['numpy']}, SciPy {machine['scipy']}"
    )


# ----------------------------------------------------------------------------- runs


class NaiveMemoryEstimate:
    """Naive's peak ≈ baseline + factor · |S|·|A|^(κ−1) · 8 bytes (its streamed backup arrays).

    The factor starts at ``default_factor`` and is replaced by the largest ratio measured on
    naive runs whose arrays are at least ``calibration_mib`` (the smaller κ run first).
    """

    def __init__(self, default_factor: float = 3.0, calibration_mib: float = 4.0) -> None:
        self.factor = default_factor
        self.baseline_mib = 64.0
        self.calibration_mib = calibration_mib
        self.calibrated_from = []
        self._ratios = []

    @staticmethod
    def array_mib(num_states: int, num_actions: int, kappa: int) -> float:
        return num_states * num_actions ** (kappa - 1) * 8 / 1024.0**2

    def peak_mib(self, num_states: int, num_actions: int, kappa: int) -> float:
        return self.baseline_mib + self.factor * self.array_mib(num_states, num_actions, kappa)

    def calibrate(self, record: dict) -> None:
        if record.get("status") != "ok":
            return
        array = self.array_mib(record["num_states"], record["num_actions"], record["kappa"])
        self.baseline_mib = record["rss_before_solve_mib"]
        if array < self.calibration_mib:
            return
        self._ratios.append((record["peak_rss_mib"] - record["rss_before_solve_mib"]) / array)
        source = f"{record['map_name']} κ={record['kappa']}"
        if record["discount_override"] is not None:
            source += f" γ={record['discount_override']:g}"
        self.calibrated_from.append(source)
        self.factor = max(self._ratios)

    def describe(self) -> str:
        source = ", ".join(self.calibrated_from) if self.calibrated_from else "default, not yet calibrated"
        return (
            f"naive peak ≈ {self.baseline_mib:.0f} MiB + {self.factor:.2f} × |S|·|A|^(κ−1)·8 B "
            f"(factor from {source})"
        )


class Runner:
    """Runs measure_one.py children one at a time and keeps their records."""

    def __init__(self, args) -> None:
        self.args = args
        self.records = []
        self.environment = dict(os.environ, **{name: "1" for name in THREAD_VARIABLES})
        self.estimate = NaiveMemoryEstimate()
        self.shapes = {}

    def shape(self, map_name: str):
        if map_name not in self.shapes:
            from psomdp_core.gridworld import load_map

            model = load_map(REPO / MAPS[map_name]).model
            self.shapes[map_name] = (model.num_states, model.num_actions)
        return self.shapes[map_name]

    def run_alternating(self, map_name: str, kappa: int, methods, discount=None) -> list:
        """Every method once; while every run of a round took under FAST_ROUND_SECONDS, more
        rounds in the same alternation (up to --rounds), so that methods compared at a few
        milliseconds see the same state of a shared machine. Keeps each method's fastest
        solve; ``compared_seconds`` adds the fastest formulate of all these runs (the same
        code for every method — loading the map — so its noise must not decide a comparison)."""
        rounds = [[self.measure(map_name, kappa, method, discount) for method in methods]]
        while len(rounds) < self.args.rounds and all(
            record["status"] == "ok" and record["total_seconds"] < FAST_ROUND_SECONDS for record in rounds[-1]
        ):
            rounds.append([self.measure(map_name, kappa, method, discount) for method in methods])
        finished = [record for record in sum(rounds, []) if record["status"] == "ok"]
        formulate = min((record["formulate_seconds"] for record in finished), default=None)
        kept = []
        for column in zip(*rounds):
            done = [record for record in column if record["status"] == "ok"]
            if not done:
                kept.append(self.keep(column[0]))
                continue
            best = min(done, key=lambda record: record["solve_seconds"])
            kept.append(self.keep(dict(
                best, rounds=len(column), round_solve_seconds=[record["solve_seconds"] for record in done],
                shared_formulate_seconds=formulate, compared_seconds=formulate + best["solve_seconds"],
            )))
        return kept

    def run(self, map_name: str, kappa: int, method: str, discount=None, timeout=None) -> dict:
        return self.keep(self.measure(map_name, kappa, method, discount, timeout))

    def measure(self, map_name: str, kappa: int, method: str, discount=None, timeout=None) -> dict:
        timeout = timeout or self.args.timeout
        base = {"map_name": map_name, "map": MAPS[map_name], "kappa": kappa, "method": method,
                "discount_override": discount, "timeout_seconds": timeout,
                "memory_limit_gib": self.args.memory_limit_gib}
        if method.startswith("naive"):
            estimate = self.estimate.peak_mib(*self.shape(map_name), kappa)
            base["naive_estimate_mib"] = estimate
            if estimate > self.args.naive_memory_gib * 1024:
                return dict(base, status="skipped",
                            message=f"estimated peak {estimate / 1024:.1f} GiB > {self.args.naive_memory_gib:g} GiB "
                                    f"({self.estimate.describe()})")
        command = [sys.executable, str(BENCH / "measure_one.py"), MAPS[map_name], str(kappa), method,
                   "--memory-limit-gib", str(self.args.memory_limit_gib)]
        if discount is not None:
            command += ["--discount", str(discount)]
        started = time.perf_counter()
        try:
            done = subprocess.run(command, cwd=REPO, env=self.environment, capture_output=True, text=True,
                                  timeout=timeout)
        except subprocess.TimeoutExpired:
            return dict(base, status="timeout", wall_seconds=time.perf_counter() - started,
                        message=f"no result within {timeout:g} s")
        lines = done.stdout.strip().splitlines()
        try:
            record = dict(base, **json.loads(lines[-1]))
        except (IndexError, ValueError):
            record = dict(base, status="error",
                          message=f"exit {done.returncode}, no result; stderr: {done.stderr.strip()[-2000:]}")
        record["wall_seconds"] = time.perf_counter() - started
        return record

    def keep(self, record: dict) -> dict:
        if record["method"].startswith("naive"):
            self.estimate.calibrate(record)
        self.records.append(record)
        print(progress_line(record), flush=True)
        return record


def progress_line(record: dict) -> str:
    where = f"{record['map_name']:<14} κ={record['kappa']:<2} {record['method']:<8}"
    if record["discount_override"] is not None:
        where += f" γ={record['discount_override']:g}"
    estimate = f"  [naive estimate {record['naive_estimate_mib']:.0f} MiB]" if "naive_estimate_mib" in record else ""
    if record["status"] != "ok":
        return f"  {where}  {record['status'].upper()}: {record.get('message', '')}{estimate}"
    rounds = f", fastest of {record['rounds']} rounds" if record.get("rounds", 1) > 1 else ""
    survivors = ""
    if record["levels"]:
        survivors = "  survivors/level " + ",".join(str(level["survivors"]) for level in record["levels"])
    return (
        f"  {where}  formulate {record['formulate_seconds']:.4f} s  solve {record['solve_seconds']:.4f} s"
        f" (median of {record['repeats']}{rounds})  peak {record['peak_rss_mib']:.0f} MiB"
        f"  U*(start) {record['start_value']:.6f}  ±{record['error_bound']:.1e}  iters {record['iterations']}"
        f"{survivors}{estimate}"
    )


def run_paper_grid(runner: Runner, kappas) -> None:
    print(f"Phase 1: {', '.join(PAPER_MAPS)}, κ = {kappas[0]}..{kappas[-1]}, naive and branch and bound")
    for map_name in PAPER_MAPS:
        for kappa in kappas:
            runner.run_alternating(map_name, kappa, ("naive", "bnb"))
    print(f"  {runner.estimate.describe()}")


def longest_codable_kappa(num_actions: int, ceiling: int) -> int:
    """The largest κ ≤ ``ceiling`` whose action sequences have 64-bit codes."""
    from psomdp_core.sequences import check_codable

    for kappa in range(ceiling, 0, -1):
        try:
            check_codable(num_actions, kappa)
            return kappa
        except ValueError:
            continue
    return 0


def run_extension(runner: Runner, first: int, at_least: int) -> None:
    limit = runner.args.extension_seconds
    last = longest_codable_kappa(runner.shape(EXTENSION_MAP)[1], runner.args.max_kappa)
    print(f"Phase 2: branch and bound alone on {EXTENSION_MAP} from κ = {first} until a run exceeds {limit:g} s "
          f"(at least κ = {at_least}, at most κ = {last}: --max-kappa or the longest period with 64-bit "
          f"sequence codes)")
    for kappa in range(first, last + 1):
        record = runner.run(EXTENSION_MAP, kappa, "bnb", timeout=runner.args.extension_timeout)
        if record["status"] != "ok":
            if kappa >= at_least:
                break
            continue
        if record["total_seconds"] > limit and kappa >= at_least:
            break


def run_slow_discount(runner: Runner, cases) -> None:
    print("Phase 3: slowly discounted models (naive by policy iteration and by value iteration, branch and bound)")
    for map_name, discount, kappas in cases:
        for kappa in kappas:
            runner.run_alternating(map_name, kappa, ("naive", "bnb"), discount)
            runner.run(map_name, kappa, "naive-vi", discount, timeout=runner.args.vi_timeout)


# ----------------------------------------------------------------------------- checks


def model_key(record: dict):
    return (record["map_name"], record["kappa"], record["discount"])


def compare_pairs(records) -> list:
    """Every pair of methods that solved the same model: max |ΔU*| against the allowed error."""
    groups = {}
    for record in records:
        if record["status"] == "ok":
            groups.setdefault(model_key(record), []).append(record)
    comparisons = []
    for (map_name, kappa, discount), group in groups.items():
        for index, first in enumerate(group):
            for second in group[index + 1:]:
                difference = max(abs(a - b) for a, b in zip(first["values"], second["values"]))
                allowed = max(first["error_bound"], second["error_bound"]) + AGREEMENT_SLACK
                comparisons.append({
                    "map_name": map_name, "kappa": kappa, "discount": discount,
                    "methods": [first["method"], second["method"]],
                    "max_abs_difference": difference, "allowed": allowed, "agree": difference <= allowed,
                })
    return comparisons


def find(records, map_name, kappa, method, discount_override=None):
    for record in records:
        if (record["map_name"], record["kappa"], record["method"], record["discount_override"]) == (
            map_name, kappa, method, discount_override
        ):
            return record
    return None


def seconds(record):
    """Formulate + solve; for methods measured side by side, with their shared formulate time."""
    if not record or record["status"] != "ok":
        return None
    return record.get("compared_seconds", record["total_seconds"])


def evaluate_targets(records, kappas) -> list:
    targets = []
    slower = []
    for map_name in PAPER_MAPS:
        for kappa in kappas:
            naive, bnb = (seconds(find(records, map_name, kappa, method)) for method in ("naive", "bnb"))
            if naive is None or bnb is None or bnb >= naive:
                slower.append(f"{map_name} κ={kappa}")
    ratios = [
        seconds(find(records, map_name, kappa, "naive")) / seconds(find(records, map_name, kappa, "bnb"))
        for map_name in PAPER_MAPS for kappa in kappas
        if seconds(find(records, map_name, kappa, "naive")) and seconds(find(records, map_name, kappa, "bnb"))
    ]
    targets.append({
        "target": f"B&B faster than naive at every κ = {kappas[0]}..{kappas[-1]} on both maps",
        "met": not slower,
        "detail": (f"smallest naive/B&B ratio {min(ratios):.1f}×" if ratios else "no pairs")
        + (f"; not faster at {', '.join(slower)}" if slower else ""),
    })
    naive8, bnb8 = (seconds(find(records, EXTENSION_MAP, 8, method)) for method in ("naive", "bnb"))
    targets.append({
        "target": "B&B ≥ 10× faster than naive at κ = 8 on 6×11",
        "met": bool(naive8 and bnb8 and naive8 / bnb8 >= 10),
        "detail": f"{naive8:.3f} s / {bnb8:.3f} s = {naive8 / bnb8:.0f}×" if naive8 and bnb8 else "not measured",
    })
    record12 = find(records, EXTENSION_MAP, 12, "bnb")
    met12 = bool(seconds(record12) and record12["total_seconds"] < 60 and record12["peak_rss_mib"] < 4096)
    targets.append({
        "target": "κ = 12 on 6×11 exactly in < 60 s and < 4 GiB peak",
        "met": met12,
        "detail": (f"{record12['total_seconds']:.3f} s, {record12['peak_rss_mib']:.0f} MiB peak, "
                   f"error bound {record12['error_bound']:.1e}") if seconds(record12) else "not measured",
    })
    naive9 = find(records, EXTENSION_MAP, 9, "naive")
    targets.append({
        "target": "naive reaches κ = 9 on 6×11",
        "met": bool(seconds(naive9)),
        "detail": (f"{seconds(naive9):.2f} s, {naive9['peak_rss_mib']:.0f} MiB peak"
                   if seconds(naive9) else (naive9["status"] if naive9 else "not run")),
    })
    return targets


# ----------------------------------------------------------------------------- outputs


def cell_seconds(record) -> str:
    if record is None:
        return "—"
    if record["status"] == "ok":
        return f"{seconds(record):#.3g}"
    if record["status"] == "skipped":
        return f"skipped (est. {record['naive_estimate_mib'] / 1024:.1f} GiB)"
    if record["status"] == "timeout":
        return f"timeout (> {record['timeout_seconds']:g} s)"
    if record["status"] == "memory":
        return f"out of memory ({record['memory_limit_gib']:g} GiB cap)"
    return record["status"]


def cell_peak(record) -> str:
    return f"{record['peak_rss_mib']:.0f}" if record and record["status"] == "ok" else "—"


def cell_value(*records) -> str:
    for record in records:
        if record and record["status"] == "ok":
            return f"{record['start_value']:.4f}"
    return "—"


def cell_ratio(numerator, denominator) -> str:
    top, bottom = seconds(numerator), seconds(denominator)
    return f"{top / bottom:.1f}×" if top and bottom else "—"


def main_table(records) -> str:
    rows = ["| map | κ | formulate s | naive s | B&B s | naive / B&B | naive peak MiB | B&B peak MiB | U*(start) |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for map_name in PAPER_MAPS:
        kappas = sorted({r["kappa"] for r in records if r["map_name"] == map_name and r["discount_override"] is None})
        for kappa in kappas:
            naive, bnb = (find(records, map_name, kappa, method) for method in ("naive", "bnb"))
            formulate = min((r.get("shared_formulate_seconds", r["formulate_seconds"]) for r in (naive, bnb)
                             if r and r["status"] == "ok"), default=None)
            formulate = "—" if formulate is None else f"{formulate:.4f}"
            rows.append(f"| {map_name} | {kappa} | {formulate} | {cell_seconds(naive)} | {cell_seconds(bnb)} | "
                        f"{cell_ratio(naive, bnb)} | {cell_peak(naive)} | {cell_peak(bnb)} | {cell_value(bnb, naive)} |")
    return "\n".join(rows)


def slow_table(records) -> str:
    rows = ["| map | γ | κ | naive (PI) s | naive VI s | B&B s | naive / B&B | PI iters | VI sweeps | B&B iters "
            "| U*(start) |",
            "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    keys = sorted({(r["map_name"], r["discount_override"], r["kappa"]) for r in records
                   if r["method"] == "naive-vi"}, key=lambda key: (key[0], key[1] or 0, key[2]))
    for map_name, discount, kappa in keys:
        naive, vi, bnb = (find(records, map_name, kappa, method, discount) for method in ("naive", "naive-vi", "bnb"))
        gamma = next((r["discount"] for r in (naive, vi, bnb) if r and r["status"] == "ok"), discount)
        iterations = [str(r["iterations"]) if r and r["status"] == "ok" else "—" for r in (naive, vi, bnb)]
        rows.append(f"| {map_name} | {gamma:g} | {kappa} | {cell_seconds(naive)} | {cell_seconds(vi)} | "
                    f"{cell_seconds(bnb)} | {cell_ratio(naive, bnb)} | {' | '.join(iterations)} | "
                    f"{cell_value(bnb, naive, vi)} |")
    return "\n".join(rows)


def survivors_table(records) -> str:
    rows = ["| κ | B&B iterations | survivors per searched prefix length, the last one κ (last improvement step) | max per state |",
            "| ---: | ---: | --- | ---: |"]
    for record in records:
        if (record["map_name"], record["method"], record["discount_override"], record["status"]) == (
            EXTENSION_MAP, "bnb", None, "ok"
        ):
            survivors = ", ".join(str(level["survivors"]) for level in record["levels"])
            widest = max(level["max_survivors_per_state"] for level in record["levels"])
            rows.append(f"| {record['kappa']} | {record['iterations']} | {survivors} | {widest} |")
    return "\n".join(rows)


def targets_list(targets) -> str:
    return "\n".join(f"- {'met' if t['met'] else '**not met**'}: {t['target']} — {t['detail']}" for t in targets)


def readme_block(results: dict) -> str:
    records = results["runs"]
    codable = results["settings"].get("longest_codable_kappa")
    disagreements = [c for c in results["comparisons"] if not c["agree"]]
    agreement = (f"All {len(results['comparisons'])} pairs of methods that solved the same model agree "
                 f"(largest difference {max((c['max_abs_difference'] for c in results['comparisons']), default=0):.1e})."
                 if not disagreements else f"**{len(disagreements)} pairs disagree** — see bench/results.json.")
    return "\n".join([
        BEGIN_MARKER,
        f"Latest run: `{results['command']}`, {results['finished'][:16].replace('T', ' ')} UTC, "
        f"{results['duration_seconds'] / 60:.1f} min in all, on {machine_line(results['machine'])} "
        f"(load average {results['machine']['load_average_at_start'][0]:.1f} at the start; shared machine).",
        "",
        f"Time to formulate and solve (s; formulate shared by both methods, runs under 1 s: median of repeats, "
        f"fastest of alternating rounds), peak RSS and the start cell's "
        f"value; κ ≥ 10 on rover_6x11 is branch and bound alone (until a run exceeds "
        f"{results['settings']['extension_seconds']:g} s, runs out of memory"
        + (f", or reaches κ = {codable}, the longest period whose sequences have 64-bit codes)."
           if codable else ")."),
        "",
        main_table(records),
        "",
        "![Fig. 4 redrawn](bench/fig4.png)",
        "",
        "Slowly discounted models (rover_6x11 with `--discount 0.99`, and the counterexample map, γ = 0.99):",
        "",
        slow_table(records),
        "",
        f"Branch and bound on {EXTENSION_MAP}: surviving prefixes per level.",
        "",
        survivors_table(records),
        "",
        "Targets:",
        "",
        targets_list(results["targets"]),
        "",
        agreement,
        f"Naive memory estimate used for skipping: {results['settings']['naive_memory_estimate']}.",
        END_MARKER,
    ])


def update_readme(path: Path, block: str) -> None:
    """Replace the block between the bench markers; add the whole section if it is missing."""
    text = path.read_text(encoding="utf-8") if path.exists() else ""
    begin, end = text.find(BEGIN_MARKER), text.find(END_MARKER)
    if begin >= 0 and end > begin:
        text = text[:begin] + block + text[end + len(END_MARKER):]
    else:
        section = README_INTRO + "\n" + block + "\n"
        heading = text.find(README_HEADING + "\n")
        if heading >= 0:
            following = text.find("\n## ", heading + len(README_HEADING))
            tail = text[following + 1:] if following >= 0 else ""
            text = text[:heading] + section + ("\n" + tail if tail else "")
        else:
            text = (text.rstrip("\n") + "\n\n" if text.strip() else "") + section
    temporary = path.with_name(path.name + ".bench-tmp")
    temporary.write_text(text, encoding="utf-8")
    os.replace(temporary, path)


def draw_figure(results: dict, path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    records = results["runs"]
    figure, axes = plt.subplots(1, 2, figsize=(11, 4.3))
    for axis, map_name, title in zip(axes, PAPER_MAPS, ("6×11 grid", "4×7 grid")):
        def series(method, chosen):
            points = sorted((r["kappa"], seconds(r)) for r in records
                            if r["map_name"] == map_name and r["method"] == method
                            and r["discount_override"] is None and r["status"] == "ok" and chosen(r["kappa"]))
            return [p[0] for p in points], [p[1] for p in points]

        paper = results["settings"]["kappas"]
        axis.plot(*series("naive", lambda k: True), "o-", color="tab:red", label="naive (composite-action MDP)")
        axis.plot(*series("bnb", lambda k: k in paper), "s-", color="tab:blue", label="branch and bound")
        extension = series("bnb", lambda k: k >= paper[-1])
        if len(extension[0]) > 1:
            axis.plot(*extension, "s--", color="tab:blue", mfc="none", label="branch and bound alone")
            limit = results["settings"]["extension_seconds"]
            axis.axhline(limit, color="grey", lw=0.8, ls=":", label=f"{limit:g} s: end of the extension")
        notes = [f"{record['method']} κ={record['kappa']}: {cell_seconds(record)}" for record in records
                 if record["map_name"] == map_name and record["discount_override"] is None
                 and record["status"] in ("skipped", "timeout", "memory")]
        if notes:
            axis.text(0.98, 0.03, "\n".join(notes), transform=axis.transAxes, fontsize=7, ha="right", va="bottom",
                      bbox={"boxstyle": "round", "facecolor": "white", "alpha": 0.8})
        axis.set_yscale("log")
        axis.xaxis.set_major_locator(MaxNLocator(integer=True))
        axis.set_xlabel("check-in period κ")
        axis.set_ylabel("time to formulate and solve (s)")
        axis.set_title(title)
        axis.grid(True, which="both", alpha=0.3)
        axis.legend(fontsize=8, loc="upper left")
    machine = results["machine"]
    figure.suptitle(f"PSO-MDP solve time vs κ — {machine['nproc']} cores, "
                    f"{machine['memory_total_mib'] / 1024:.0f} GiB, 1 BLAS thread, {results['finished'][:10]}",
                    fontsize=10)
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


# ----------------------------------------------------------------------------- main


def command_line(argv) -> str:
    if os.environ.get("MAKELEVEL") and not argv:
        return "make bench"
    return " ".join(["python", "bench/run_benchmark.py", *map(shlex.quote, argv)])


def parse_args(argv):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="κ ≤ 7, no extension, fewer slow models; temporary output")
    parser.add_argument("--out", type=Path, default=None, help="where results.json and fig4.png go (default bench/)")
    parser.add_argument("--readme", type=Path, default=None, help="README to update (default README.md; not with --quick)")
    parser.add_argument("--no-readme", action="store_true", help="do not touch the README")
    parser.add_argument("--redraw", action="store_true", help="only redo fig4.png and the README from results.json")
    parser.add_argument("--timeout", type=float, default=900.0, help="seconds per child run (default 900)")
    parser.add_argument("--rounds", type=int, default=5,
                        help="alternating naive / B&B rounds for pairs under a second (default 5; the fastest is kept)")
    parser.add_argument("--vi-timeout", type=float, default=60.0, help="seconds per naive value-iteration run")
    parser.add_argument("--extension-seconds", type=float, default=120.0, help="stop the κ ≥ 10 runs after one this slow")
    parser.add_argument("--extension-timeout", type=float, default=300.0, help="seconds per κ ≥ 10 run")
    parser.add_argument("--max-kappa", type=int, default=40, help="last κ of the extension in any case")
    parser.add_argument("--naive-memory-gib", type=float, default=16.0, help="skip naive above this estimated peak")
    parser.add_argument("--memory-limit-gib", type=float, default=16.0, help="address-space cap of every child")
    args = parser.parse_args(argv)
    if args.out is None:
        args.out = Path(tempfile.gettempdir()) / "psomdp-bench-quick" if args.quick else BENCH
    if args.readme is None and not args.quick:
        args.readme = REPO / "README.md"
    if args.no_readme:
        args.readme = None
    return args


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = parse_args(argv)
    if args.redraw:
        return write_outputs(json.loads((args.out / "results.json").read_text(encoding="utf-8")), args)
    kappas = list(range(4, 8 if args.quick else 10))
    slow_cases = ([("counterexample", None, (2, 3, 4)), ("rover_6x11", 0.99, (4, 6))] if args.quick else
                  [("counterexample", None, (2, 3, 4, 6, 8)), ("rover_6x11", 0.99, (4, 6, 8))])
    started_clock, started = time.perf_counter(), datetime.datetime.now(datetime.timezone.utc)
    machine = machine_info()
    print(f"psomdp benchmark: {command_line(argv)}")
    print(f"  machine: {machine_line(machine)}; load average {machine['load_average_at_start'][0]:.2f}")
    print(f"  children run one at a time with {'='.join(THREAD_VARIABLES)}=1, a {args.memory_limit_gib:g} GiB "
          f"address-space cap and a {args.timeout:g} s timeout (value iteration {args.vi_timeout:g} s, "
          f"extension {args.extension_timeout:g} s)")
    runner = Runner(args)
    run_paper_grid(runner, kappas)
    if not args.quick:
        run_extension(runner, kappas[-1] + 1, 12)
    run_slow_discount(runner, slow_cases)

    records = runner.records
    comparisons = compare_pairs(records)
    finished = datetime.datetime.now(datetime.timezone.utc)
    machine["load_average_at_end"] = list(os.getloadavg())
    results = {
        "command": command_line(argv),
        "started": started.isoformat(timespec="seconds"),
        "finished": finished.isoformat(timespec="seconds"),
        "duration_seconds": time.perf_counter() - started_clock,
        "machine": machine,
        "settings": {
            "quick": args.quick, "kappas": kappas, "thread_environment": {name: "1" for name in THREAD_VARIABLES},
            "timeout_seconds": args.timeout, "vi_timeout_seconds": args.vi_timeout,
            "extension_seconds": args.extension_seconds, "extension_timeout_seconds": args.extension_timeout,
            "memory_limit_gib": args.memory_limit_gib, "naive_memory_gib": args.naive_memory_gib,
            "rounds": args.rounds, "fast_round_seconds": FAST_ROUND_SECONDS,
            "longest_codable_kappa": longest_codable_kappa(runner.shape(EXTENSION_MAP)[1], args.max_kappa),
            "naive_memory_estimate": runner.estimate.describe(), "agreement_slack": AGREEMENT_SLACK,
        },
        "targets": evaluate_targets(records, kappas),
        "comparisons": comparisons,
        "runs": records,
    }
    return write_outputs(results, args)


def write_outputs(results: dict, args) -> int:
    """results.json, fig4.png and the README block; the exit status (1 on disagreement or failed runs)."""
    comparisons, records = results["comparisons"], results["runs"]
    args.out.mkdir(parents=True, exist_ok=True)
    (args.out / "results.json").write_text(json.dumps(results, indent=1) + "\n", encoding="utf-8")
    draw_figure(results, args.out / "fig4.png")
    if args.readme is not None:
        update_readme(args.readme, readme_block(results))

    print("Targets:")
    print(targets_list(results["targets"]))
    failures = [c for c in comparisons if not c["agree"]]
    errors = [r for r in records if r["status"] == "error"]
    for comparison in failures:
        print(f"DISAGREEMENT {comparison['map_name']} κ={comparison['kappa']} γ={comparison['discount']}: "
              f"{' vs '.join(comparison['methods'])} differ by {comparison['max_abs_difference']:.3e} "
              f"> {comparison['allowed']:.3e}")
    for record in errors:
        print(f"ERROR {record['map_name']} κ={record['kappa']} {record['method']}: {record['message']}")
    print(f"{len(comparisons)} value comparisons, {len(failures)} disagreements, {len(errors)} failed runs; "
          f"{results['duration_seconds']:.0f} s. Wrote {args.out / 'results.json'}, {args.out / 'fig4.png'}"
          + (f", {args.readme}" if args.readme else ""))
    return 1 if failures or errors else 0


if __name__ == "__main__":
    sys.exit(main())
