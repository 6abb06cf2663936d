"""
Check-in bounds: upper bounds on the value of the rest of a period after any prefix length τ.

Algorithm 1 only refreshes its upper bound at divisors τ of κ. Here a prefix of any
length τ is bounded by an *announced extra check-in right after it* (Section III-A, Lemma 2): the
agent then knows its state s' with m = κ − τ steps to go, and
``W_m(s') = max_{u ∈ A^m} R^{m,γ}(s', u) + γ^m Σ T^m(s'', u, s') U*(s'')`` is the
unannounced-bonus value of Section III-A, Eq. (6). ``W_m`` is bounded in turn by
more extra check-ins: with a check-in after the first j ≤ ``lookahead`` steps,
``W_m ≤ OL_j(W_{m−j})``, ``OL_j(V)(s) = max_{u ∈ A^j} R^{j,γ}(s, u) + γ^j Σ T^j V`` (the
open-loop backup of :func:`~psomdp_core.solvers.composition.backups_by_length`). The bound is
the least of these over j — Eq. (17) over the tail of a period, with B = {1, …,
``lookahead``} — and exact (given the terminal values) whenever m ≤ ``lookahead``.
"""

from __future__ import annotations

from typing import List, Optional

import numpy as np

from psomdp_core.model import PSOMDP
from psomdp_core.solvers.composition import backups_by_length, best_prepended_backups
from psomdp_core.solvers.forked_workers import forked_map, worth_forking


def open_loop_backups(
    model: PSOMDP, max_length: int, terminal_values: np.ndarray
) -> List[np.ndarray]:
    """
    Return the open-loop backups ``[OL_1(V), …, OL_max_length(V)]`` of V, each (S,).

    The longest is maximised by
    :func:`~psomdp_core.solvers.composition.best_prepended_backups`: beyond a small table, the
    (S, A^max_length) table is never held whole.
    """
    if max_length == 0:
        return []
    values = np.asarray(terminal_values, dtype=np.float64).reshape(model.num_states, 1)
    shorter = list(backups_by_length(model, max_length - 1, values))
    longest, _ = best_prepended_backups(model, shorter[-1] if shorter else values)
    return [backups.max(axis=1) for backups in shorter] + [longest]


def tail_upper_bounds(
    model: PSOMDP,
    terminal_upper: np.ndarray,
    horizon: int,
    lookahead: int,
    exact: Optional[List[np.ndarray]] = None,
    workers: int = 1,
) -> np.ndarray:
    """
    Return the (horizon + 1, S) bounds: row m bounds ``W_m`` given ``terminal_upper ≥ U*``.

    Row 0 is ``terminal_upper`` itself. Up to ``lookahead``, row m is ``OL_m(row 0)``: the
    exact ``W_m`` given ``terminal_upper`` (an extra check-in inside those m steps could
    only raise it). Beyond, row m is ``min_{1 ≤ j ≤ lookahead} OL_j(row m − j)`` (Eq. (17)).
    A caller that has rows 1 … min(lookahead, horizon) already, ``open_loop_backups(model,
    min(lookahead, horizon), terminal_upper)``, passes them as ``exact``; it raises ValueError
    if they are not that many rows. The open-loop passes from rows already known run at once,
    on up to ``workers`` forked processes
    (:func:`~psomdp_core.solvers.forked_workers.forked_map`); the bounds do not depend on it.
    """
    bounds = np.empty((horizon + 1, model.num_states))
    bounds[0] = terminal_upper
    if exact is None:
        exact = open_loop_backups(model, min(lookahead, horizon), terminal_upper)
    if len(exact) != min(lookahead, horizon):
        raise ValueError(
            f'exact must hold min(lookahead, horizon) = {min(lookahead, horizon)} rows, '
            f'got {len(exact)}'
        )
    bounds[1: len(exact) + 1] = np.reshape(exact, (len(exact), model.num_states))

    def open_loop_pass(start: int) -> List[np.ndarray]:
        return open_loop_backups(model, min(lookahead, horizon - start), bounds[start])

    passes = {}
    for remaining in range(lookahead + 1, horizon + 1):
        # Every row before this one is known: run the passes from them not yet run.
        starts = [start for start in range(1, remaining) if start not in passes]
        forked = forked_map(open_loop_pass, starts, worth_forking(model.num_states, workers))
        passes.update(zip(starts, forked))
        options = [passes[remaining - j][j - 1] for j in range(1, lookahead + 1)]
        bounds[remaining] = np.min(options, axis=0)
    return bounds
