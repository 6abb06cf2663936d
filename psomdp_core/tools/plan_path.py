"""
The most likely path of a plan: where the rover is expected to be after each action.

After a check-in in state s the rover runs the κ-sequence π(s) open loop (Definition 1);
its most likely trajectory takes, after each action, the most likely successor of the
state before it under T (ties: the lowest state index). Over several periods the path
follows the plan of the state it is in at each check-in. The rover publishes one period of
it at each check-in (``rover/path``) and ``psomdp plot`` draws it from the start.
"""

from __future__ import annotations

import numpy as np
from psomdp_core.model import PSOMDP


def most_likely_successors(model: PSOMDP) -> np.ndarray:
    """Return (A, S) array: the most likely successor of every state under every action."""
    return np.stack([np.asarray(matrix.argmax(axis=1)).ravel() for matrix in model.transitions])


def most_likely_path(model: PSOMDP, plans: np.ndarray, state: int, periods: int = 1) -> np.ndarray:
    """
    States of the most likely path from a check-in in ``state``, ``state`` first.

    ``plans`` (S, κ) holds the plan of each state. The path runs for at most ``periods``
    periods (κ actions each) and stops at a check-in state it has already checked in at
    (a goal it stays in, or a loop): 1 + κ·(periods run) states.
    """
    plans = np.asarray(plans)
    if plans.ndim != 2 or plans.shape[0] != model.num_states:
        raise ValueError(
            f'plans must have shape (S, kappa) with S = {model.num_states}, got {plans.shape}'
        )
    if not 0 <= state < model.num_states:
        raise ValueError(f'state must lie in [0, {model.num_states}), got {state!r}')
    if periods < 1:
        raise ValueError(f'periods must be at least 1, got {periods!r}')
    successors = most_likely_successors(model)
    path = [int(state)]
    checked_in = {int(state)}
    for _ in range(periods):
        checkin = path[-1]
        for action in plans[checkin]:
            path.append(int(successors[action, path[-1]]))
        if path[-1] in checked_in:
            break
        checked_in.add(path[-1])
    return np.array(path, dtype=np.int64)
