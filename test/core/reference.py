"""
Brute-force reference implementations of the paper's equations, for tests only.

Nothing here imports psomdp_core: a model enters only through the attributes of a
``PSOMDP`` (``dense_transitions()``, ``rewards``, ``kappa``, ``discount``, ``noop``), so a
bug in the solvers cannot hide behind shared code. Everything is written for clarity on
tiny models, not for speed:

* ``composition_by_paths`` transcribes Definitions 2–3 literally, summing over every
  state path in S^d;
* ``composite_by_propagation`` builds the whole composite action process (Definition 4)
  by pushing point distributions through T one action at a time;
* U* comes from exact policy evaluation of *every* deterministic policy
  (``brute_force_optimum``), from policy iteration with linear solves, and from value
  iteration in extended precision;
* the bounds transcribe Eqs. (6), (8), (12), (17), (19) and (20) of the paper (labels
  ub:checkin:unannounced, upperbound:qvalue:ub, upperbound:announced:U,
  bounds:ub:qvalues:mod, bounds:ub:qvalues:BL:S and lowerbound:qvalue);
* a pass schedule (``model.schedule``) is the MDP over (phase, state) pairs whose actions in
  phase i are the g_i-sequences: its values come from extended-precision value iteration
  over every sequence of every phase, and the plans' values from one dense linear solve of
  the cyclic chain.

Sequences of length L are indexed in ``itertools.product(range(A), repeat=L)`` order,
i.e. as base-A numbers with the first action most significant.
"""

from __future__ import annotations

import itertools
from typing import Dict, Iterable, Sequence, Tuple

import numpy as np

# Every reference value below is exact up to float64 rounding of a linear solve or to the
# stopping error of extended-precision value iteration, both far below this.
REFERENCE_ERROR = 1e-11

BRUTE_FORCE_POLICY_LIMIT = 4096


def model_arrays(model) -> Tuple[np.ndarray, np.ndarray, float, int]:
    """(T (A,S,S), R (S,A), γ, κ) of a PSOMDP as plain float arrays."""
    return (
        np.array(model.dense_transitions(), dtype=np.float64),
        np.array(model.rewards, dtype=np.float64),
        float(model.discount),
        int(model.kappa),
    )


def all_sequences(num_actions: int, length: int) -> list:
    """Every action sequence of ``length``, in code order."""
    return list(itertools.product(range(num_actions), repeat=length))


def sequence_index(sequence: Sequence[int], num_actions: int) -> int:
    """Position of ``sequence`` in ``all_sequences`` order."""
    index = 0
    for action in sequence:
        index = index * num_actions + int(action)
    return index


# ----------------------------------------------------------------------------------------
# Composition (Definitions 2 and 3)


def path_probability(
    T: np.ndarray, start: int, actions: Sequence[int], path: Sequence[int]
) -> float:
    """∏_i T(s_{i+1}, a_i, s_i) along s_0 = start, s_1.. = path."""
    probability = 1.0
    previous = start
    for action, state in zip(actions, path):
        probability *= T[action, previous, state]
        previous = state
    return probability


def composition_by_paths(
    T: np.ndarray, R: np.ndarray, gamma: float, start: int, sequence: Sequence[int]
):
    """T^L(·, seq, s) and R^{L,γ}(s, seq) by summing over every state path (Eqs. 2–3)."""
    num_states = T.shape[1]
    length = len(sequence)
    belief = np.zeros(num_states)
    for path in itertools.product(range(num_states), repeat=length):
        final = path[-1] if length else start
        belief[final] += path_probability(T, start, sequence, path)
    reward = 0.0
    for d in range(length):
        inner = 0.0
        for path in itertools.product(range(num_states), repeat=d):
            state_d = path[-1] if d else start
            inner += R[state_d, sequence[d]] * path_probability(T, start, sequence[:d], path)
        reward += gamma**d * inner
    return belief, reward


def composite_by_propagation(T: np.ndarray, R: np.ndarray, gamma: float, length: int):
    """
    Return the composite action process for sequences of ``length``: P (S, n, S), r (S, n).

    ``P[s, i]`` = T^L(·, seq_i, s) and ``r[s, i]`` = R^{L,γ}(s, seq_i) for n = A^L.
    """
    num_actions, num_states, _ = T.shape
    beliefs = np.eye(num_states)[:, None, :]
    rewards = np.zeros((num_states, 1))
    for d in range(length):
        expected = np.einsum('spk,ka->spa', beliefs, R)
        rewards = (rewards[:, :, None] + gamma**d * expected).reshape(num_states, -1)
        beliefs = np.einsum('spk,akj->spaj', beliefs, T).reshape(num_states, -1, num_states)
    return beliefs, rewards


def composite_by_paths(T: np.ndarray, R: np.ndarray, gamma: float, length: int):
    """``composite_by_propagation`` through ``composition_by_paths`` (tiny models only)."""
    num_actions, num_states, _ = T.shape
    sequences = all_sequences(num_actions, length)
    P = np.zeros((num_states, len(sequences), num_states))
    r = np.zeros((num_states, len(sequences)))
    for s in range(num_states):
        for i, sequence in enumerate(sequences):
            P[s, i], r[s, i] = composition_by_paths(T, R, gamma, s, sequence)
    return P, r


def sequence_outcome(
    T: np.ndarray, R: np.ndarray, gamma: float, start: int, sequence: Sequence[int]
):
    """T^L(·, seq, s) and R^{L,γ}(s, seq) for one sequence, one action at a time."""
    belief = np.zeros(T.shape[1])
    belief[start] = 1.0
    reward = 0.0
    for d, action in enumerate(sequence):
        reward += gamma**d * float(belief @ R[:, action])
        belief = belief @ T[action]
    return belief, reward


# ----------------------------------------------------------------------------------------
# Solving a composite MDP  Q(s,i) = r(s,i) + g Σ P(s'|s,i) max_j Q(s',j)


def evaluate_choice(P: np.ndarray, r: np.ndarray, g: float, choice: Sequence[int]) -> np.ndarray:
    """Exact value of the stationary policy picking column ``choice[s]`` in state s."""
    states = np.arange(r.shape[0])
    choice = np.asarray(choice)
    return np.linalg.solve(np.eye(r.shape[0]) - g * P[states, choice], r[states, choice])


def q_from_values(P: np.ndarray, r: np.ndarray, g: float, values: np.ndarray) -> np.ndarray:
    """R + g P V (S, n)."""
    return r + g * np.einsum('snk,k->sn', P, values)


def brute_force_optimum(P: np.ndarray, r: np.ndarray, g: float) -> np.ndarray:
    """U* as the elementwise max over the exact values of every deterministic policy."""
    num_states, n = r.shape
    if n**num_states > BRUTE_FORCE_POLICY_LIMIT:
        raise ValueError(f'{n}^{num_states} policies is too many to enumerate')
    best = np.full(num_states, -np.inf)
    for choice in itertools.product(range(n), repeat=num_states):
        best = np.maximum(best, evaluate_choice(P, r, g, choice))
    return best


def policy_iteration(P: np.ndarray, r: np.ndarray, g: float) -> np.ndarray:
    """U* by Howard's policy iteration with exact linear-solve evaluation."""
    choice = np.argmax(r, axis=1)
    for _ in range(10_000):
        values = evaluate_choice(P, r, g, choice)
        q = q_from_values(P, r, g, values)
        current = q[np.arange(r.shape[0]), choice]
        improvable = q.max(axis=1) > current + 1e-13 * (1.0 + np.abs(current))
        if not improvable.any():
            return values
        choice = np.where(improvable, np.argmax(q, axis=1), choice)
    raise RuntimeError('policy iteration did not converge')


def value_iteration(P: np.ndarray, r: np.ndarray, g: float, target: float = 1e-14) -> np.ndarray:
    """U* by value iteration in extended precision, stopped when the error is below ``target``."""
    P = np.asarray(P, dtype=np.longdouble)
    r = np.asarray(r, dtype=np.longdouble)
    g = np.longdouble(g)
    values = np.zeros(r.shape[0], dtype=np.longdouble)
    while True:
        updated = (r + g * np.einsum('snk,k->sn', P, values)).max(axis=1)
        change = np.max(np.abs(updated - values))
        values = updated
        if g == 0 or change * g / (1 - g) <= target:
            return values.astype(np.float64)


def optimal_values(P: np.ndarray, r: np.ndarray, g: float) -> np.ndarray:
    """U* by brute force over policies where feasible, else by policy iteration."""
    if r.shape[1] ** r.shape[0] <= BRUTE_FORCE_POLICY_LIMIT:
        return brute_force_optimum(P, r, g)
    return policy_iteration(P, r, g)


def sequence_backups(
    T: np.ndarray, R: np.ndarray, gamma: float, length: int, values: np.ndarray
) -> np.ndarray:
    """
    (S, A^L): R^{L,γ}(s, u) + γ^L Σ T^L(s'|s, u) V(s') for every u, by backward recursion.

    Builds G_{k+1}(s, a u) = R(s, a) + γ Σ_{s'} T(s'|s, a) G_k(s', u) from G_0 = V; cheap
    enough for the maps, where the forward composite of every sequence is not.
    """
    backups = np.asarray(values, dtype=np.float64)[:, None]
    for _ in range(length):
        backups = np.concatenate(
            [R[:, [a]] + gamma * T[a] @ backups for a in range(T.shape[0])], axis=1
        )
    return backups


def certified_distance_to_optimum(model, values: np.ndarray) -> float:
    """Return an upper bound on ‖values − U*‖∞ from the Bellman residual of Eq. (4)."""
    T, R, gamma, kappa = model_arrays(model)
    backups = sequence_backups(T, R, gamma, kappa, values)
    return float(np.max(np.abs(backups.max(axis=1) - values))) / (1.0 - gamma**kappa)


def bellman_residual(P: np.ndarray, r: np.ndarray, g: float, values: np.ndarray) -> float:
    """‖max_i Q(·, i) − V‖∞ for Q = r + g P V; ‖V − U*‖∞ ≤ residual / (1 − g)."""
    return float(np.max(np.abs(q_from_values(P, r, g, values).max(axis=1) - values)))


# ----------------------------------------------------------------------------------------
# The PSO-MDP and its plans


def composite(model, length: int = None):
    """(P, r, γ^L) of the composite action process with sequences of ``length`` (default κ)."""
    T, R, gamma, kappa = model_arrays(model)
    length = kappa if length is None else length
    P, r = composite_by_propagation(T, R, gamma, length)
    return P, r, gamma**length


def optimal_psomdp_values(model) -> np.ndarray:
    """U* of the PSO-MDP (Eq. (4))."""
    return optimal_values(*composite(model))


def optimal_q_values(model) -> np.ndarray:
    """Q*(s, a) (S, A^κ) of Eq. (4)."""
    P, r, g = composite(model)
    return q_from_values(P, r, g, optimal_values(P, r, g))


def evaluate_plans(model, plans: np.ndarray) -> np.ndarray:
    """Exact discounted value of repeating ``plans[s]`` after every check-in in state s."""
    T, R, gamma, kappa = model_arrays(model)
    plans = np.asarray(plans)
    num_states = T.shape[1]
    P = np.zeros((num_states, num_states))
    r = np.zeros(num_states)
    for s in range(num_states):
        P[s], r[s] = sequence_outcome(T, R, gamma, s, plans[s])
    return np.linalg.solve(np.eye(num_states) - gamma ** plans.shape[1] * P, r)


# ----------------------------------------------------------------------------------------
# Pass schedules: U_i(s) = max_σ R^{g_i,γ}(s, σ) + γ^{g_i} Σ T^{g_i}(s'|s, σ) U_{i+1 mod m}(s')


def schedule_values(model, target: float = 1e-13) -> np.ndarray:
    """(m, S) U_i of the schedule by value iteration in extended precision over every sequence."""
    T = np.array(model.dense_transitions(), dtype=np.float64)
    R = np.array(model.rewards, dtype=np.float64)
    gamma = float(model.discount)
    schedule = tuple(int(gap) for gap in model.schedule)
    phases = []
    for gap in schedule:
        P, r = composite_by_propagation(T, R, gamma, gap)
        phases.append((np.asarray(P, np.longdouble), np.asarray(r, np.longdouble), gamma**gap))
    contraction = gamma ** min(schedule)
    values = np.zeros((len(schedule), T.shape[1]), dtype=np.longdouble)
    while True:
        following = [values[(phase + 1) % len(schedule)] for phase in range(len(schedule))]
        updated = np.stack(
            [
                (r + g * np.einsum('snk,k->sn', P, after)).max(axis=1)
                for (P, r, g), after in zip(phases, following)
            ]
        )
        change = np.max(np.abs(updated - values))
        values = updated
        if change * contraction / (1 - contraction) <= target:
            return values.astype(np.float64)


def evaluate_schedule_plans(model, phase_plans: Sequence[np.ndarray]) -> np.ndarray:
    """(m, S) exact values of playing ``phase_plans[i][s]`` after a check-in of phase i in s."""
    T = np.array(model.dense_transitions(), dtype=np.float64)
    R = np.array(model.rewards, dtype=np.float64)
    gamma = float(model.discount)
    num_phases, num_states = len(phase_plans), T.shape[1]
    system = np.eye(num_phases * num_states)
    rewards = np.zeros(num_phases * num_states)
    for phase, plans in enumerate(phase_plans):
        following = (phase + 1) % num_phases
        for s in range(num_states):
            belief, reward = sequence_outcome(T, R, gamma, s, plans[s])
            row = phase * num_states + s
            columns = slice(following * num_states, (following + 1) * num_states)
            system[row, columns] -= gamma ** len(plans[s]) * belief
            rewards[row] = reward
    return np.linalg.solve(system, rewards).reshape(num_phases, num_states)


# ----------------------------------------------------------------------------------------
# Upper bounds (Section III)


def extra_checkin_values(model, period: int) -> np.ndarray:
    """Eq. (19): an MDP over sequences of length ℓ = ``period``."""
    return optimal_values(*composite(model, period))


def extra_checkin_q_values(model, period: int) -> np.ndarray:
    r"""\bar Q(s, a_{0:ℓ}) (S, A^ℓ) of Eq. (19)."""
    P, r, g = composite(model, period)
    return q_from_values(P, r, g, optimal_values(P, r, g))


def composable_levels(kappa: int, checkin_times: Iterable[int]) -> list:
    """Return the m ∈ {1..κ} reachable as sums of elements of B (with repetition), in order."""
    times = sorted(set(checkin_times))
    reachable = {0}
    for m in range(1, kappa + 1):
        if any(ell <= m and (m - ell) in reachable for ell in times):
            reachable.add(m)
    return sorted(reachable - {0})


def is_composable(kappa: int, checkin_times: Iterable[int]) -> bool:
    """Return the paper's condition: every ℓ ∈ B extends, by elements of B, to a stride of κ."""
    times = set(checkin_times)
    levels = set(composable_levels(kappa, times)) | {0}
    return bool(times) and all(1 <= ell <= kappa and (kappa - ell) in levels for ell in times)


def general_upper_values(model, checkin_times: Iterable[int], target: float = 1e-13) -> np.ndarray:
    r"""
    max_a \bar Q_{[0]}(s, a) of Eq. (17) by value iteration.

    ``V[m]`` is the value with m steps left to the regular check-in (m = κ is the paper's
    [0]); \bar Q_m(s, a_{0:m}) is the min over ℓ ∈ B, ℓ ≤ m, of
    R^ℓ(s, a_{0:ℓ}) + γ^ℓ Σ T^ℓ(s'|s, a_{0:ℓ}) V[m − ℓ] with V[0] ≡ V[κ]. A level m that no
    sum of elements of B reaches has value +∞, so the ℓ leading there never attains the min.
    """
    T, R, gamma, kappa = model_arrays(model)
    times = sorted(set(checkin_times))
    num_actions, num_states = T.shape[0], T.shape[1]
    levels = composable_levels(kappa, times)
    if kappa not in levels:
        raise ValueError(f'B = {times} cannot compose κ = {kappa}')
    steps = {ell: composite_by_propagation(T, R, gamma, ell) for ell in times}
    values: Dict[int, np.ndarray] = {m: np.zeros(num_states) for m in levels}
    while True:
        updated = {}
        for m in levels:
            candidates = []
            for ell in times:
                rest = m - ell
                if rest < 0 or (rest and rest not in values):
                    continue
                P, r = steps[ell]
                following = values[kappa if rest == 0 else rest]
                term = r + gamma**ell * np.einsum('snk,k->sn', P, following)
                candidates.append(np.repeat(term, num_actions ** (m - ell), axis=1))
            updated[m] = np.min(candidates, axis=0).max(axis=1)
        change = max(np.max(np.abs(updated[m] - values[m])) for m in levels)
        values = updated
        if gamma == 0 or change * gamma / (1 - gamma) <= target:
            return values[kappa]


def bonus_checkin_values(model, tau: int, optimal: np.ndarray) -> np.ndarray:
    """U*_{U,[τ]}(s) of Eq. (6): the value at the bonus check-in."""
    T, R, gamma, kappa = model_arrays(model)
    P, r = composite_by_propagation(T, R, gamma, kappa - tau)
    return q_from_values(P, r, gamma ** (kappa - tau), optimal).max(axis=1)


def open_loop_backup(
    T: np.ndarray, R: np.ndarray, gamma: float, length: int, values: np.ndarray
) -> np.ndarray:
    """
    Return max_u R^{L,γ}(s, u) + γ^L Σ T^L(s'|s, u) V(s') over every u ∈ A^L (S,).

    Eq. (15) with ``values`` for U*: the value of L blind steps, each sequence's belief pushed
    forward on its own (``composite_by_propagation``).
    """
    P, r = composite_by_propagation(T, R, gamma, length)
    return q_from_values(P, r, gamma**length, values).max(axis=1)


def observed_backup(
    T: np.ndarray, R: np.ndarray, gamma: float, length: int, values: np.ndarray
) -> np.ndarray:
    """Return the value of the same L steps with a check-in after every one: L Bellman backups."""
    for _ in range(length):
        values = np.max([R[:, a] + gamma * T[a] @ values for a in range(T.shape[0])], axis=0)
    return np.asarray(values, dtype=np.float64)


def checkin_bound_rows(
    T: np.ndarray, R: np.ndarray, gamma: float, horizon: int, lookahead: int, values: np.ndarray
) -> np.ndarray:
    """
    Return W̄_0 … W̄_horizon (horizon + 1, S): Eq. (17)'s recursion over the tail of a period.

    W̄_0 = V; W̄_m is the open-loop backup of V up to m = ``lookahead``, beyond it the least,
    over an extra check-in after j ≤ ``lookahead`` steps, of the open-loop backup of W̄_{m−j}.
    """
    rows = [np.asarray(values, dtype=np.float64)]
    for m in range(1, horizon + 1):
        if m <= lookahead:
            rows.append(open_loop_backup(T, R, gamma, m, values))
        else:
            rows.append(
                np.min(
                    [
                        open_loop_backup(T, R, gamma, j, rows[m - j])
                        for j in range(1, lookahead + 1)
                    ],
                    axis=0,
                )
            )
    return np.array(rows)


def announced_q_values(model, tau: int, optimal: np.ndarray) -> np.ndarray:
    """Q*_1(s, a_{0:τ}) (S, A^τ) of Eq. (8)."""
    T, R, gamma, kappa = model_arrays(model)
    P, r = composite_by_propagation(T, R, gamma, tau)
    return q_from_values(P, r, gamma**tau, bonus_checkin_values(model, tau, optimal))


def announced_start_values(model, tau: int, optimal: np.ndarray) -> np.ndarray:
    """U*_{[τ]}(s) of Eq. (12), from the regular check-in in s."""
    return announced_q_values(model, tau, optimal).max(axis=1)


def unannounced_start_values(
    model, tau: int, optimal: np.ndarray, plans: np.ndarray
) -> np.ndarray:
    """Q*_1(s, â_{0:τ}) for â = plans[s]: the value from s of a surprise check-in at τ."""
    num_actions = model.num_actions
    q = announced_q_values(model, tau, optimal)
    columns = [sequence_index(plans[s][:tau], num_actions) for s in range(q.shape[0])]
    return q[np.arange(q.shape[0]), columns]


# ----------------------------------------------------------------------------------------
# Lower bounds (Section IV)


def restricted_suffix_q_values(model, suffix: Sequence[int]) -> np.ndarray:
    r"""\underline Q(s, (a suffix)) (S, A^τ) of Eq. (20), τ = κ − len(suffix)."""
    P, r, g = composite(model)
    suffix = tuple(int(a) for a in suffix)
    num_actions = model.num_actions
    prefix_length = model.kappa - len(suffix)
    columns = [
        sequence_index(prefix + suffix, num_actions)
        for prefix in all_sequences(num_actions, prefix_length)
    ]
    P, r = P[:, columns], r[:, columns]
    return q_from_values(P, r, g, optimal_values(P, r, g))


def restricted_suffix_values(model, suffix: Sequence[int]) -> np.ndarray:
    r"""\underline U(s) of Eq. (22)."""
    return restricted_suffix_q_values(model, suffix).max(axis=1)


def dilatory_values(model, tau: int) -> np.ndarray:
    """
    Return the dilatory process: τ free actions, then no-ops until the check-in.

    Uses the paper's shortcut T^κ = T^τ, R^{κ,γ} = R^{τ,γ} (discounting by γ^κ), so it is
    an independent computation from ``restricted_suffix_values(model, (noop,)*(κ−τ))``.
    """
    T, R, gamma, kappa = model_arrays(model)
    P, r = composite_by_propagation(T, R, gamma, tau)
    return optimal_values(P, r, gamma**kappa)


# ----------------------------------------------------------------------------------------
# Checking a Solution against exact values


def value_scale(values) -> float:
    """1 + max |value|: tolerances below are relative to this."""
    return 1.0 + float(np.abs(np.asarray(values)).max())


def assert_certified(solution, exact, max_error: float = None) -> None:
    """
    Assert ``exact`` lies within ``solution.values ± error_bound`` (up to REFERENCE_ERROR).

    When ``max_error`` is given, also assert the error bound is at most ``max_error`` (relative to
    the value scale).
    """
    exact = np.asarray(exact)
    margin = REFERENCE_ERROR * value_scale(exact)
    assert np.all(solution.certified_lower <= exact + margin), (
        solution.values - exact,
        solution.error_bound,
    )
    assert np.all(exact <= solution.certified_upper + margin), (
        solution.values - exact,
        solution.error_bound,
    )
    if max_error is not None:
        assert 0.0 <= solution.error_bound <= max_error * value_scale(exact), solution.error_bound


# ----------------------------------------------------------------------------------------
# Exactness of a solution on models too large for brute-force policies


def assert_exact_plan_values(model, solution, states: Sequence[int]) -> None:
    """
    Assert the values are those of the returned plans, and no sequence beats them at ``states``.

    The first check is a dense linear solve of the plans' exact values. The second is a brute-force
    backup over all |A|^κ sequences: at ``states`` no κ-sequence beats the values by more than the
    certified Bellman gap ``(1 − γ^κ)·error_bound``, which with the first check certifies
    ``|values − U*| ≤ error_bound`` there.
    """
    T, R, gamma, kappa = model_arrays(model)
    exact = evaluate_plans(model, solution.plans)
    margin = REFERENCE_ERROR * value_scale(exact)
    tolerance = margin + solution.error_bound
    np.testing.assert_allclose(solution.values, exact, rtol=0.0, atol=tolerance)
    best = sequence_backups(T, R, gamma, kappa, exact)[np.asarray(states)].max(axis=1)
    allowed = (1.0 - gamma**kappa) * solution.error_bound + margin
    assert np.all(best <= exact[states] + allowed), (best - exact[states]).max()
