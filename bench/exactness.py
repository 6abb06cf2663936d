"""
An exactness check of a periodic solution that shares no code with the solvers.

Only the model's own arrays (``transitions[a]`` S×S CSR, ``rewards`` (S, A), ``discount``,
``kappa``) enter, through scipy.sparse products written out here, so a bug in the solvers'
composition, evaluation or search cannot hide behind shared code. Two checks, as issue #17
asked of the real-scale maps:

* **the values are those of the plans**: one application of the plans' κ-step operator,
  ``r + γ^κ P V − V`` (``P``, ``r`` composed here step by step), bounds ``‖V − V^π‖∞`` by
  its largest entry over ``1 − γ^κ``;
* **no κ-sequence gains** at sampled states: every one of the |A|^κ sequences is backed up
  against V from each sampled state (the backups of a sequence's suffixes are needed only
  at the states a state reaches in the prefix before it, so this costs about |A|^κ per
  state, not |S|·|A|^κ). If ``‖V − U*‖∞ ≤ ε`` no sequence beats V(s) by more than
  ``(1 + γ^κ)ε``; a larger gain disproves the error bound.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np
import scipy.sparse as sp

SAMPLED_STATES = 32
"""States checked for a gaining sequence, the start state among them."""


def plan_value_residual(model, plans: np.ndarray, values: np.ndarray) -> float:
    """Return ``‖r + γ^κ P V − V‖∞`` for the κ-step plans (S, κ) and their values (S,)."""
    num_states = model.num_states
    rows = np.arange(num_states)
    beliefs = sp.identity(num_states, format='csr')
    rewards = np.zeros(num_states)
    for step in range(plans.shape[1]):
        actions = plans[:, step]
        # Row i's expected reward of its action, then its belief one action later.
        rewards += model.discount**step * np.asarray(beliefs @ model.rewards)[rows, actions]
        beliefs = _stepped(model, beliefs, actions)
    backed_up = rewards + model.discount ** plans.shape[1] * (beliefs @ values)
    return float(np.max(np.abs(backed_up - values)))


def _stepped(model, beliefs: sp.csr_matrix, actions: np.ndarray) -> sp.csr_matrix:
    """Return every row one step later, row i after ``actions[i]``."""
    stepped = sp.csr_matrix(beliefs.shape)
    for action in range(model.num_actions):
        taking = sp.diags((actions == action).astype(np.float64))
        stepped = stepped + taking @ beliefs @ model.transitions[action]
    return stepped.tocsr()


def largest_sequence_gain(model, values: np.ndarray, states: Sequence[int], length: int) -> float:
    """
    Return ``max_s max_u Q_V(s, u) − V(s)`` over ``states`` and every u of ``length`` actions.

    ``Q_V(s, u) = R^{L,γ}(s, u) + γ^L Σ T^L(s, u, s') V(s')``, computed backwards: the
    backups of the last m actions only at the states reachable in exactly L − m steps.
    """
    one_step = sum(abs(matrix) for matrix in model.transitions).tocsr()
    largest = -np.inf
    for state in states:
        reach = [np.array([state])]
        for _ in range(length):
            reach.append(np.unique(one_step[reach[-1]].indices))
        backups = np.asarray(values, dtype=np.float64)[reach[length]][:, None]  # (states, 1)
        for remaining in range(1, length + 1):
            here, there = reach[length - remaining], reach[length - remaining + 1]
            prepended = [
                model.rewards[here, action][:, None]
                + model.discount * (model.transitions[action][here][:, there] @ backups)
                for action in range(model.num_actions)
            ]
            backups = np.concatenate(prepended, axis=1)  # first action most significant
        largest = max(largest, float(backups.max()) - float(values[state]))
    return largest


def exactness_record(model, solution, start_state: int, seed: int = 0) -> dict:
    """Return both checks of a periodic ``solution`` of ``model`` (its plans, values, bound)."""
    values, plans = solution.values, solution.plans
    contraction = model.discount**model.kappa
    generator = np.random.default_rng(seed)
    others = np.setdiff1d(np.arange(model.num_states), [start_state])
    drawn = generator.choice(others, min(SAMPLED_STATES - 1, others.size), replace=False)
    sampled = [start_state, *drawn]
    gain = largest_sequence_gain(model, values, sampled, model.kappa)
    residual = plan_value_residual(model, plans, values)
    allowed_gain = (1.0 + contraction) * float(solution.error_bound)
    plan_value_error = residual / (1.0 - contraction)
    return {
        'sampled_states': len(sampled),
        'largest_sequence_gain': gain,
        'allowed_gain': allowed_gain,
        'plan_value_error': plan_value_error,
        'holds': bool(gain <= allowed_gain and plan_value_error <= solution.error_bound),
    }
