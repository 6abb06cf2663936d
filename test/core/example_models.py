"""
Example models and map files for the core tests.

Shipped maps, hand-built models with known values, and seeded random models large enough for the
sparse code paths.
"""

from __future__ import annotations

from pathlib import Path

from common import MAPS_DIRECTORY
import numpy as np
from psomdp_core.model import PSOMDP


def map_world(name: str, kappa: int = None, discount: float = None):
    """Return the shipped map ``config/maps/<name>.yaml`` as a GridWorld (Helper A's loader)."""
    from psomdp_core.maps.gridworld import load_map

    return load_map(MAPS_DIRECTORY / f'{name}.yaml', kappa=kappa, discount=discount)


def map_model(name: str, kappa: int = None, discount: float = None) -> PSOMDP:
    """Return the shipped map's PSOMDP."""
    return map_world(name, kappa, discount).model


def coin_flip_model(kappa: int, discount: float = 0.9) -> PSOMDP:
    """
    Information with a price: state 0 moves to 1 or 2 with probability 1/2 each (any action).

    In state 1 action 0 pays 1, in state 2 action 1 pays 1, all else 0; states 1 and 2 return
    to 0. An agent that sees state 1 or 2 earns 1; a blind one earns 1/2.
    """
    T = np.zeros((2, 3, 3))
    T[:, 0, 1] = T[:, 0, 2] = 0.5
    T[:, 1, 0] = T[:, 2, 0] = 1.0
    R = np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]])
    return PSOMDP(T, R, kappa=kappa, discount=discount)


def two_state_model(kappa: int) -> PSOMDP:
    """
    Return a two-state, two-action model with check-ins every ``kappa`` steps.

    Action 0 moves state 0 to state 1 and pays 1 there; action 1 stays and pays 1 in state 1.

    Whatever κ, U* = 1/(1 − γ) in both states: from state 0, (0, 1, 1, …) earns 1 every tick.
    """
    transitions = np.array([[[0.0, 1.0], [0.0, 1.0]], [[1.0, 0.0], [0.0, 1.0]]])
    return PSOMDP(transitions, np.array([[1.0, 0.0], [0.0, 1.0]]), kappa=kappa, discount=0.9)


def trivial_model(kappa: int) -> PSOMDP:
    """Two states, one action that stays put with reward 0: for argument checks."""
    return PSOMDP(np.array([np.eye(2)]), np.zeros((2, 1)), kappa=kappa, discount=0.5)


def large_sparse_model(
    num_states: int = 300, num_actions: int = 3, kappa: int = 2, seed: int = 0
) -> PSOMDP:
    """
    Return a random model with three successors per (state, action), as scipy sparse matrices.

    It is large enough that the solvers take their sparse code paths.
    """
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
    """
    Return a seeded size×size map.

    ``obstacles`` of the cells blocked, the start in the middle of the left edge, the goal in
    the middle of the right edge.
    """
    rng = np.random.default_rng(seed)
    cells = np.where(rng.random((size, size)) < obstacles, '#', '.')
    cells[size // 2, 0], cells[size // 2, size - 1] = 'S', 'G'
    return '\n'.join(''.join(row) for row in cells)


def write_random_grid_map(path: Path, size: int, seed: int, kappa: int) -> Path:
    """
    Return a map file of :func:`random_grid_text`, written at ``path``.

    The map has the default noise and rewards, and γ = 0.95.
    """
    grid = '\n'.join('  ' + line for line in random_grid_text(size, seed).splitlines())
    path.write_text(
        f'name: grid_{size}\ncell_size: 1.0\ngrid: |\n{grid}\n'
        'noise: {stay: 0.05, drift_left: 0.075, drift_right: 0.075}\n'
        'rewards: {goal: 100.0, step: -1.0, collision: -10.0}\n'
        f'discount: 0.95\nkappa: {kappa}\n'
    )
    return path


def write_local_sparse_archive(
    path: Path, num_states: int, num_actions: int, kappa: int, seed: int
) -> Path:
    """
    Return a random model archive (.npz, dense T).

    States on a ring, each (state, action) with up to three successors at most two steps around
    it, so beliefs stay local.
    """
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
