"""Hypothesis strategies for small random PSO-MDPs."""

from __future__ import annotations

from hypothesis import HealthCheck, settings, strategies as st
import numpy as np
from psomdp_core.model import PSOMDP

# Every property test in these modules: modest example counts keep the suite fast.
FAST = settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
THOROUGH = settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])

# Coarse values make exact ties between sequences common, which is where pruning and
# argmax bookkeeping go wrong; fine values exercise the general case.
COARSE_REWARDS = st.sampled_from([-1.0, -0.5, 0.0, 0.5, 1.0])
FINE_REWARDS = st.floats(min_value=-1.0, max_value=1.0, allow_nan=False, allow_infinity=False)
# Map-sized rewards (goal 100, collision −1000) exercise absolute-vs-relative tolerances.
REWARD_SCALES = st.sampled_from([1.0, 1.0, 1000.0])
DISCOUNTS = st.one_of(
    st.just(0.0),
    st.sampled_from([0.5, 0.9, 0.95]),
    st.floats(min_value=0.0, max_value=0.95, allow_nan=False),
)


@st.composite
def transition_arrays(draw, num_actions: int, num_states: int) -> np.ndarray:
    """Row-stochastic (A, S, S) with many exact zeros (integer weights 0..3)."""
    weights = np.array(
        draw(
            st.lists(
                st.integers(0, 3),
                min_size=num_actions * num_states**2,
                max_size=num_actions * num_states**2,
            )
        ),
        dtype=np.float64,
    ).reshape(num_actions, num_states, num_states)
    for a in range(num_actions):
        for s in range(num_states):
            if weights[a, s].sum() == 0:
                weights[a, s, draw(st.integers(0, num_states - 1))] = 1.0
    return weights / weights.sum(axis=2, keepdims=True)


@st.composite
def psomdps(
    draw,
    max_states: int = 3,
    max_actions: int = 2,
    min_kappa: int = 1,
    max_kappa: int = 3,
    noop=None,
    kappa=None,
    max_sequences: int = None,
) -> PSOMDP:
    """
    Return a random PSO-MDP; ``max_actions`` counts the no-op, ``noop`` None means maybe one.

    ``max_sequences`` caps A^κ (for a drawn κ) so that brute force over sequences stays cheap.
    """
    with_noop = draw(st.booleans()) if noop is None else bool(noop)
    num_states = draw(st.integers(1, max_states))
    num_actions = draw(st.integers(2 if with_noop else 1, max_actions))
    if kappa is None:
        kappa = draw(st.integers(min_kappa, max_kappa))
        while (
            max_sequences is not None and kappa > min_kappa and num_actions**kappa > max_sequences
        ):
            kappa -= 1
    moving = num_actions - 1 if with_noop else num_actions
    T = draw(transition_arrays(moving, num_states))
    rewards = np.array(
        draw(
            st.lists(
                st.one_of(COARSE_REWARDS, FINE_REWARDS),
                min_size=num_states * moving,
                max_size=num_states * moving,
            )
        )
    ).reshape(num_states, moving) * draw(REWARD_SCALES)
    noop_index = None
    if with_noop:
        noop_index = draw(st.integers(0, moving))
        T = np.insert(T, noop_index, np.eye(num_states), axis=0)
        rewards = np.insert(rewards, noop_index, 0.0, axis=1)
    return PSOMDP(T, rewards, kappa=kappa, discount=draw(DISCOUNTS), noop=noop_index)


def tiny_psomdps(**kwargs):
    """Small enough for brute force over all policies: S ≤ 3, A ≤ 2, κ ≤ 3."""
    return psomdps(**{'max_states': 3, 'max_actions': 2, 'max_kappa': 3, **kwargs})


def small_psomdps(**kwargs):
    """Up to 4 states, 3 actions, κ ≤ 4 with at most 81 sequences."""
    return psomdps(
        **{'max_states': 4, 'max_actions': 3, 'max_kappa': 4, 'max_sequences': 81, **kwargs}
    )


def suffixes(data, model, min_length: int = 1) -> list:
    """Draw an action suffix of length min_length..κ−1 for ``model``."""
    length = data.draw(st.integers(min_length, model.kappa - 1), label='suffix length')
    return data.draw(
        st.lists(st.integers(0, model.num_actions - 1), min_size=length, max_size=length),
        label='suffix',
    )
