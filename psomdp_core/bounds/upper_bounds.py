"""
Upper bounds from extra check-ins (Section III).

Every function here solves a relaxation in which the agent learns its state more often
than every κ steps; the values bound U* from above (Theorem 4, Eq. (17) [bounds:ub:qvalues:mod]).
"""

from __future__ import annotations

import numbers
from typing import Iterable, Tuple

import numpy as np

from psomdp_core.model import PSOMDP
from psomdp_core.solution import BOUND_NAMES, KeptSequences, Solution, UPPER_BOUND_NAME
from psomdp_core.solvers.composition import (
    backup_all_sequences,
    best_sequence_backups,
    compose_rows,
)
from psomdp_core.solvers.iteration import round_off
from psomdp_core.solvers.memory import check_memory
from psomdp_core.solvers.operators import belief_operators
from psomdp_core.solvers.sequence_mdp import (
    sequence_family,
    SequenceMDPSettings,
    solve_sequence_families,
)
from psomdp_core.solvers.sequences import decode_sequences
from psomdp_core.validation import (
    shown,
    validated_count,
    validated_plans,
    validated_tolerance,
    validated_values,
)


def extra_checkin_upper_bound(
    model: PSOMDP, period: int, settings: SequenceMDPSettings = SequenceMDPSettings()
) -> Solution:
    """
    Return the upper bound of extra check-ins every ``period`` = ℓ steps, ℓ a divisor of κ.

    It solves Eq. (19) [bounds:ub:qvalues:BL:S], B = {ℓ}: the composite-action MDP with
    |A|^ℓ actions, whose values are ≥ U*. ``period`` = 1 is the omniscient relaxation,
    ``period`` = κ is U* itself. ``settings`` say how the relaxation is solved. A period
    that does not divide κ raises ValueError.
    """
    period = validated_count('period', period)
    if model.kappa % period:
        raise ValueError(
            f'period {period} does not divide kappa '
            f'{model.kappa}: B = {{{period}}} is not composable'
        )
    return solve_sequence_families(
        settings, [sequence_family(model, period)], f'{UPPER_BOUND_NAME} B={{{period}}}'
    )


def omniscient_upper_bound(
    model: PSOMDP, settings: SequenceMDPSettings = SequenceMDPSettings()
) -> Solution:
    """Return the bound of B = {1}, the fully observable MDP: the loosest one (Eq. (19), ℓ = 1)."""
    return extra_checkin_upper_bound(model, 1, settings)


def validated_checkin_times(kappa: int, checkin_times: Iterable[int]) -> Tuple[int, ...]:
    """
    Return B sorted, after checking that ∅ ≠ B ⊆ {1, …, κ−1} and that B is composable.

    B is composable when, for every ℓ ∈ B, κ − ℓ is a sum of elements of B, so that extra
    check-ins can be chained into a stride of κ (Section III-C). Repetition is allowed, as
    the paper's own example B = {ℓ} for a divisor ℓ of κ needs (its formula writes a subset of
    B). Any other B raises ValueError.
    """
    if isinstance(checkin_times, (str, bytes)) or not isinstance(checkin_times, Iterable):
        raise ValueError(f'B must be a set of extra check-in times, got {shown(checkin_times)}')
    given = tuple(checkin_times)
    for time in given:
        if isinstance(time, bool) or not isinstance(time, numbers.Integral):
            raise ValueError(f'extra check-in times must be integers, got {shown(time)}')
    times = tuple(sorted({int(time) for time in given}))
    if not times:
        raise ValueError('the set B of extra check-in times must not be empty')
    if times[0] < 1 or times[-1] >= kappa:
        raise ValueError(
            f'extra check-in times must lie in 1..{kappa - 1} for '
            f'kappa {kappa}, got B = {set(times)}'
        )
    reachable = np.zeros(kappa + 1, dtype=bool)
    reachable[0] = True
    for total in range(1, kappa + 1):
        reachable[total] = any(time <= total and reachable[total - time] for time in times)
    bad = [time for time in times if not reachable[kappa - time]]
    if bad:
        raise ValueError(
            f'B = {set(times)} is not composable for kappa {kappa}: '
            f'{kappa} - {bad[0]} is no sum of elements of B'
        )
    return times


def general_upper_bound(
    model: PSOMDP,
    checkin_times: Iterable[int],
    tolerance: float = 1e-9,
    max_iterations: int = 100000,
) -> Solution:
    """
    Return the upper bound of Eq. (17) [bounds:ub:qvalues:mod] for a composable set B.

    ``Ū_m`` is the value with m steps left until the regular check-in (``Ū_κ`` at a regular
    check-in). An adversary picks, per action sequence, the extra check-in ``ℓ ∈ B`` that
    gives the smallest value; options that cannot reach the next regular check-in through
    B are dropped (an empty min is +∞). Value iteration starts from the omniscient values,
    a super-solution, so every iterate is itself a valid upper bound and the iterates
    decrease; the reported error bound is the distance to the fixed point, its round-off
    included (``round_off/(1 − c)``, as :func:`~psomdp_core.solvers.iteration.value_iteration`
    counts it: without it a model of rewards near 1e12 at γ = 0.999 got a certified upper
    bound 58 below U*). It stops once the certified error is within ``tolerance`` or a sweep
    changes the bounds by no more than their round-off (at γ = 0.9999 the absolute tolerance
    was never reached: RuntimeError after 100 000 sweeps); the error bound then reports what
    the round-off allows, which may exceed ``tolerance``. It raises ValueError for a set B
    that is not composable and RuntimeError if value iteration has not converged after
    ``max_iterations`` sweeps.
    """
    times = validated_checkin_times(model.kappa, checkin_times)
    tolerance = validated_tolerance(tolerance)
    kappa = model.kappa
    options = _checkin_options(kappa, times)
    longest = max(time for choices in options.values() for time, _ in choices)
    check_backup_memory(model, longest, f'the general upper bound B={set(times)}')
    omniscient = omniscient_upper_bound(model)
    start = omniscient.certified_upper + round_off(omniscient.certified_upper)
    bounds = {remaining: start.copy() for remaining in options}
    contraction = model.discount ** times[0]
    for iteration in range(1, max_iterations + 1):
        updated = {
            remaining: _adversarial_backup(model, choices, bounds)[0]
            for remaining, choices in options.items()
        }
        lowered = {
            remaining: np.minimum(bounds[remaining], updated[remaining]) for remaining in options
        }
        change = max(
            float(np.max(bounds[remaining] - lowered[remaining])) for remaining in options
        )
        bounds = lowered
        rounding = max(round_off(values) for values in bounds.values())
        if contraction / (1.0 - contraction) * change <= tolerance or change <= rounding:
            break
    else:
        raise RuntimeError(f'general upper bound did not converge in {max_iterations} iterations')
    values, codes, length = _adversarial_backup(model, options[kappa], bounds)
    states = np.arange(model.num_states)
    return Solution.periodic(
        bounds[kappa],
        decode_sequences(codes, length, model.num_actions),
        KeptSequences(states, codes, values, length),
        iterations=iteration,
        error_bound=(contraction * change + rounding) / (1.0 - contraction),
        solver=f'{UPPER_BOUND_NAME} B={set(times)}',
    )


def _checkin_options(kappa: int, times: Tuple[int, ...]) -> dict:
    """
    Return the extra check-ins open at each number of steps left to the regular check-in.

    The result maps ``remaining`` to pairs ``(ℓ, next_remaining)``: from ``remaining`` steps
    left, an extra check-in after ℓ ∈ B steps leaves ``next_remaining`` steps (κ when it is
    the regular check-in). Only the numbers of steps left from which a chain of check-ins
    reaches the regular check-in are kept.
    """
    options = {}
    for remaining in range(1, kappa + 1):
        candidates = (
            [time for time in times if time <= remaining] if remaining < kappa else list(times)
        )
        pairs = [(time, kappa if time == remaining else remaining - time) for time in candidates]
        options[remaining] = pairs
    alive = {kappa}
    changed = True
    while changed:
        changed = False
        for remaining, pairs in options.items():
            if remaining not in alive and any(target in alive for _, target in pairs):
                alive.add(remaining)
                changed = True
    return {
        remaining: [(time, target) for time, target in pairs if target in alive]
        for remaining, pairs in options.items()
        if remaining in alive
    }


def _adversarial_backup(
    model: PSOMDP, choices: list, bounds: dict
) -> Tuple[np.ndarray, np.ndarray, int]:
    """
    Return ``max_a min_ℓ (R^ℓ + γ^ℓ T^ℓ Ū_next)`` with its argmax.

    The maximum is over sequences as long as the longest ℓ; that length is returned third.
    """
    length = max(time for time, _ in choices)
    worst = None
    for time, target in choices:
        backups = np.repeat(
            backup_all_sequences(model, time, bounds[target]),
            model.num_actions ** (length - time),
            axis=1,
        )
        worst = backups if worst is None else np.minimum(worst, backups)
    codes = np.argmax(worst, axis=1)
    return worst[np.arange(model.num_states), codes], codes, length


def bonus_checkin_values(model: PSOMDP, tau: int, optimal_values: np.ndarray) -> np.ndarray:
    """
    Return ``U_{U,[τ]}(s)``, the value of learning the state s at offset τ (Eq. (6)).

    Eq. (6) [ub:checkin:unannounced] is the value of the best κ − τ remaining actions from s,
    followed by ``optimal_values`` at the regular check-in. It raises ValueError unless
    1 ≤ τ < κ.
    """
    _validated_offset(model, tau)
    optimal_values = validated_values(optimal_values, model.num_states, 'optimal_values')
    check_backup_memory(model, model.kappa - tau - 1, f'the bonus check-in values at tau={tau}')
    return best_sequence_backups(model, model.kappa - tau, optimal_values)[0]


def unannounced_checkin_value(model: PSOMDP, tau: int, optimal: Solution) -> np.ndarray:
    """
    Return the value at a regular check-in of an unannounced bonus check-in τ steps later.

    The agent plays its optimal plan ``π̂(s)`` for τ steps, is surprised by the bonus
    check-in and replans: ``R^τ(s, π̂_{0:τ}) + γ^τ Σ T^τ(s', π̂_{0:τ}, s) U_{U,[τ]}(s')``, which
    is ≥ U*(s) (Lemma 1) for an optimal plan. The bonus values are those of the certified
    upper values ``optimal.certified_upper`` (U* + its error bound), but the first τ actions
    are the plan's own: for an inexact solution the value can lie below U* by as much as its
    plans fall short of optimal (on rover_6x11 at κ = 6, a value iteration of error bound 794
    gave values up to 61 below U*; the announced value stays above it).
    """
    bonus = bonus_checkin_values(model, tau, _validated_optimal(model, optimal).certified_upper)
    beliefs, rewards = compose_rows(model, np.arange(model.num_states), optimal.plans[:, :tau])
    return rewards + model.discount**tau * belief_operators(model).expected(beliefs, bonus)


def announced_checkin_value(model: PSOMDP, tau: int, optimal: Solution) -> np.ndarray:
    """
    Return the value of an extra check-in announced τ steps ahead (Lemmas 2–3, Eq. (12)).

    The agent chooses its first τ actions knowing the check-in will come (Eq. (12)
    [upperbound:announced:U], the best of Eq. (8)'s Q-values):
    ``max_{a ∈ A^τ} R^τ(s, a) + γ^τ Σ T^τ(s', a, s) U_{U,[τ]}(s')``. It is computed from the
    certified upper values ``optimal.certified_upper``, so that it is ≥ U* for an inexact
    solution too (a value-iteration solution of error bound 880 gave values 717 below U*).
    """
    bonus = bonus_checkin_values(model, tau, _validated_optimal(model, optimal).certified_upper)
    check_backup_memory(model, tau - 1, f'the announced check-in value at tau={tau}')
    return best_sequence_backups(model, tau, bonus)[0]


BACKUP_TABLES = 3
"""The (S, |A|^ℓ) float64 tables a backup over every ℓ-sequence holds at once at most (the
adversarial backup of Eq. (17): one choice's backups, repeated to the longest, and the
minimum)."""


def check_backup_memory(model: PSOMDP, length: int, what: str) -> None:
    """
    Raise MemoryRefusalError before any work if backups over every ``length``-sequence won't fit.

    A best backup over every ℓ-sequence holds the tables of ℓ − 1 (its last action is
    maximised in chunks: :func:`~psomdp_core.solvers.composition.best_sequence_backups`), so
    its callers ask for ℓ − 1.

    A general upper bound for B = {20} on a 20 × 20 map built tables until numpy ran out of
    memory, 15 GiB of a shared machine into it.
    """
    entries = float(model.num_states) * float(model.num_actions) ** length
    check_memory(
        BACKUP_TABLES * 8.0 * entries,
        f'{what}: backups of all {model.num_actions}^{length} sequences on '
        f'{model.num_states} states',
    )


def _validated_optimal(model: PSOMDP, optimal: Solution) -> Solution:
    """
    Return ``optimal`` if it solves ``model``; raise ValueError otherwise.

    It must be a solver's solution, not a bound's (a lower bound's values are not U*). Its
    plans must be κ-sequences of the model's actions whose values on ``model`` are its
    values, within what its error bound allows a greedy plan (``ε (1 + 2c/(1 − c))``, c = γ^κ)
    plus their round-off: a solution of another map, κ or discount is refused (its values
    were taken as this model's U*, giving "upper bounds" below U*).
    """
    if not isinstance(optimal, Solution):
        raise ValueError(f'optimal must be a Solution of the model, got {type(optimal).__name__}')
    if optimal.solver.startswith(BOUND_NAMES):
        raise ValueError(
            f"optimal must be a solver's solution of the model, got the {optimal.solver}, "
            'whose values bound U* (a dilatory lower bound gave "upper bounds" 952 below U*)'
        )
    states, kappa = model.num_states, model.kappa
    shapes = [plans.shape for plans in optimal.phase_plans]
    if shapes != [(states, kappa)]:
        raise ValueError(
            f'optimal must solve a model of {states} states and kappa {kappa}: its plans have '
            f'shapes {shapes}'
        )
    plans = validated_plans(optimal.plans, states, kappa, model.num_actions)
    if not np.all(np.isfinite(optimal.values)):
        state = int(np.argmin(np.isfinite(optimal.values)))
        raise ValueError(
            f'optimal.values[{state}] is not finite: {shown(optimal.values[state])}'
        )
    if not np.isfinite(optimal.error_bound):
        raise ValueError(f'optimal.error_bound is not finite: {shown(optimal.error_bound)}')
    beliefs, rewards = compose_rows(model, np.arange(states), plans)
    contraction = model.discount**kappa
    earned = belief_operators(model).policy_values(beliefs, rewards, contraction)
    off = float(np.max(np.abs(earned - optimal.values)))
    allowed = optimal.error_bound * (1.0 + 2.0 * contraction / (1.0 - contraction))
    allowed += round_off(earned) / (1.0 - contraction)
    if not off <= allowed:
        raise ValueError(
            f'optimal does not solve this model: its plans earn values up to {off:.6g} away '
            f'from its values here (its error bound allows {allowed:.3g}); was it solved for '
            'another map, kappa or discount?'
        )
    return optimal


def _validated_offset(model: PSOMDP, tau: int) -> None:
    if model.kappa < 2:
        raise ValueError(
            f'an extra check-in needs kappa >= 2: a period of {model.kappa} step has no offset '
            'strictly inside it'
        )
    if validated_count('tau', tau) >= model.kappa:
        raise ValueError(
            f'tau must be an integer in 1..{model.kappa - 1} for kappa {model.kappa}, got {tau}'
        )
