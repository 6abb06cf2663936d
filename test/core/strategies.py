"""Hypothesis strategies for small random PSO-MDPs."""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hypothesis import HealthCheck, settings
from hypothesis import strategies as st

from common import MAPS_DIRECTORY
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
        draw(st.lists(st.integers(0, 3), min_size=num_actions * num_states**2, max_size=num_actions * num_states**2)),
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
    """A random PSO-MDP; ``max_actions`` counts the no-op, ``noop`` None means maybe one.

    ``max_sequences`` caps A^κ (for a drawn κ) so that brute force over sequences stays cheap.
    """
    with_noop = draw(st.booleans()) if noop is None else bool(noop)
    num_states = draw(st.integers(1, max_states))
    num_actions = draw(st.integers(2 if with_noop else 1, max_actions))
    if kappa is None:
        kappa = draw(st.integers(min_kappa, max_kappa))
        while max_sequences is not None and kappa > min_kappa and num_actions**kappa > max_sequences:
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
    return psomdps(**{"max_states": 3, "max_actions": 2, "max_kappa": 3, **kwargs})


def small_psomdps(**kwargs):
    """Up to 4 states, 3 actions, κ ≤ 4 with at most 81 sequences."""
    return psomdps(**{"max_states": 4, "max_actions": 3, "max_kappa": 4, "max_sequences": 81, **kwargs})




def map_world(name: str, kappa: int = None, discount: float = None):
    """The shipped map ``config/maps/<name>.yaml`` as a GridWorld (Helper A's loader)."""
    from psomdp_core.gridworld import load_map

    return load_map(MAPS_DIRECTORY / f"{name}.yaml", kappa=kappa, discount=discount)


def map_model(name: str, kappa: int = None, discount: float = None) -> PSOMDP:
    """The shipped map's PSOMDP."""
    return map_world(name, kappa, discount).model


def suffixes(data, model, min_length: int = 1) -> list:
    """Draw an action suffix of length min_length..κ−1 for ``model``."""
    length = data.draw(st.integers(min_length, model.kappa - 1), label="suffix length")
    return data.draw(
        st.lists(st.integers(0, model.num_actions - 1), min_size=length, max_size=length), label="suffix"
    )


def coin_flip_model(kappa: int, discount: float = 0.9) -> PSOMDP:
    """Information with a price: state 0 moves to 1 or 2 with probability 1/2 each (any
    action); in state 1 action 0 pays 1, in state 2 action 1 pays 1, all else 0; states 1
    and 2 return to 0. An agent that sees state 1 or 2 earns 1; a blind one earns 1/2."""
    T = np.zeros((2, 3, 3))
    T[:, 0, 1] = T[:, 0, 2] = 0.5
    T[:, 1, 0] = T[:, 2, 0] = 1.0
    R = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    return PSOMDP(T, R, kappa=kappa, discount=discount)


def trivial_model(kappa: int) -> PSOMDP:
    """Two states, one action that stays put with reward 0: for argument checks."""
    return PSOMDP(np.array([np.eye(2)]), np.zeros((2, 1)), kappa=kappa, discount=0.5)


def large_sparse_model(num_states: int = 300, num_actions: int = 3, kappa: int = 2, seed: int = 0) -> PSOMDP:
    """A random model with three successors per (state, action), given as scipy sparse
    matrices and large enough that the solvers take their sparse code paths."""
    import scipy.sparse as sp

    rng = np.random.default_rng(seed)
    matrices = []
    for _ in range(num_actions):
        rows = np.repeat(np.arange(num_states), 3)
        columns = rng.integers(0, num_states, size=rows.shape[0])
        weights = rng.random(rows.shape[0]) + 0.1
        matrix = sp.csr_matrix((weights, (rows, columns)), shape=(num_states, num_states))
        matrices.append(sp.diags(1.0 / np.asarray(matrix.sum(axis=1)).ravel()) @ matrix)
    rewards = rng.normal(size=(num_states, num_actions))
    return PSOMDP(matrices, rewards, kappa=kappa, discount=0.9)


def random_grid_text(size: int, seed: int, obstacles: float = 0.15) -> str:
    """A seeded size×size map: ``obstacles`` of the cells blocked, the start in the middle
    of the left edge, the goal in the middle of the right edge."""
    rng = np.random.default_rng(seed)
    cells = np.where(rng.random((size, size)) < obstacles, "#", ".")
    cells[size // 2, 0], cells[size // 2, size - 1] = "S", "G"
    return "\n".join("".join(row) for row in cells)


def write_random_grid_map(path: Path, size: int, seed: int, kappa: int) -> Path:
    """A map file of :func:`random_grid_text` with the default noise and rewards, γ = 0.95."""
    grid = "\n".join("  " + line for line in random_grid_text(size, seed).splitlines())
    path.write_text(
        f"name: grid_{size}\ncell_size: 1.0\ngrid: |\n{grid}\n"
        "noise: {stay: 0.05, drift_left: 0.075, drift_right: 0.075}\n"
        "rewards: {goal: 100.0, step: -1.0, collision: -10.0}\n"
        f"discount: 0.95\nkappa: {kappa}\n"
    )
    return path


def write_local_sparse_archive(
    path: Path, num_states: int, num_actions: int, kappa: int, seed: int
) -> Path:
    """A random model archive (.npz, dense T): states on a ring, each (state, action) with up
    to three successors at most two steps around it, so beliefs stay local."""
    rng = np.random.default_rng(seed)
    transitions = np.zeros((num_actions, num_states, num_states))
    for action in range(num_actions):
        for offset in rng.integers(-2, 3, size=3):
            successors = (np.arange(num_states) + offset) % num_states
            transitions[action, np.arange(num_states), successors] += rng.random(num_states) + 0.1
    transitions /= transitions.sum(axis=2, keepdims=True)
    rewards = rng.normal(size=(num_states, num_actions))
    np.savez(path, T=transitions, R=rewards, kappa=kappa, discount=0.9)
    return path
