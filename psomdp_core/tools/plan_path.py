"""
The most likely path of a plan: where the rover is expected to be after each action.

After a check-in in state s the rover runs the κ-sequence π(s) open loop (Definition 1);
its most likely trajectory takes, after each action, the most likely successor of the
state before it under T (ties: the lowest state index). Over several periods the path
follows the plan of the state it is in at each check-in (of that check-in's phase, for a
pass schedule). The rover publishes one period of
it at each check-in (``rover/path``) and ``psomdp plot`` draws it from the start.
"""

from __future__ import annotations

from typing import Sequence, Union
import weakref

import numpy as np
from psomdp_core.model import PSOMDP
from psomdp_core.solvers.operators import entry_rows
from psomdp_core.validation import shown

_SUCCESSORS: 'weakref.WeakKeyDictionary[PSOMDP, np.ndarray]' = weakref.WeakKeyDictionary()


def most_likely_successors(model: PSOMDP) -> np.ndarray:
    """
    Return the (A, S) array of the most likely successor of every state under every action.

    Ties go to the lowest state index. Vectorised over the stored entries: SciPy's sparse
    ``argmax`` took 4 s on a 160 000-state map, at each of the rover's check-ins. Computed once
    per model (the rover draws a path at every check-in); the array is read-only.
    """
    successors = _SUCCESSORS.get(model)
    if successors is None:
        successors = np.stack([_row_argmax(matrix.tocsr()) for matrix in model.transitions])
        successors.flags.writeable = False
        _SUCCESSORS[model] = successors
    return successors


def _row_argmax(matrix) -> np.ndarray:
    """Return the lowest column of each row's largest stored entry (every row stores one)."""
    rows = entry_rows(matrix)
    largest = np.maximum.reduceat(matrix.data, matrix.indptr[:-1])
    candidates = np.where(matrix.data == largest[rows], matrix.indices, matrix.shape[1])
    return np.minimum.reduceat(candidates, matrix.indptr[:-1])


def most_likely_run(model: PSOMDP, state: int, actions: Sequence[int]) -> np.ndarray:
    """
    Return the most likely states of ``actions`` run open loop from ``state``, ``state`` first.

    ValueError names a state outside the model or an action outside [0, A).
    """
    if not 0 <= state < model.num_states:
        raise ValueError(f'state must lie in [0, {model.num_states}), got {state!r}')
    actions = np.asarray(actions, dtype=np.int64)
    if np.any((actions < 0) | (actions >= model.num_actions)):
        listed = shown(actions.tolist())
        raise ValueError(f'actions must lie in [0, {model.num_actions}), got {listed}')
    return np.array([state, *_followed(most_likely_successors(model), state, actions)])


def _followed(successors: np.ndarray, state: int, actions: Sequence[int]) -> list:
    """Return the most likely states after each of ``actions`` from ``state`` (not ``state``)."""
    states = []
    for action in actions:
        state = int(successors[action, state])
        states.append(state)
    return states


def most_likely_path(
    model: PSOMDP, plans: Union[np.ndarray, Sequence[np.ndarray]], state: int, periods: int = 1
) -> np.ndarray:
    """
    Return the states of the most likely path from a check-in in ``state``, ``state`` first.

    ``plans`` (S, L) holds the plan of each state; for a pass schedule it is the sequence of
    the consecutive phases' plans (S, g_i), the first at this check-in, followed cyclically.
    The path runs for at most ``periods`` periods (one plan each) and stops at a check-in it
    has already made in the same state and phase (a goal it stays in, or a loop), so it
    holds 1 + the lengths of the plans run. ValueError names bad plans, a state outside the
    model or fewer than one period.
    """
    phases = [np.asarray(plans)] if isinstance(plans, np.ndarray) else [
        np.asarray(phase_plans) for phase_plans in plans
    ]
    for phase_plans in phases:
        if phase_plans.ndim != 2 or phase_plans.shape[0] != model.num_states:
            raise ValueError(
                f'plans must have shape (S, kappa) with S = {model.num_states}, '
                f'got {phase_plans.shape}'
            )
    if not 0 <= state < model.num_states:
        raise ValueError(f'state must lie in [0, {model.num_states}), got {state!r}')
    if periods < 1:
        raise ValueError(f'periods must be at least 1, got {periods!r}')
    successors = most_likely_successors(model)
    path = [int(state)]
    checked_in = {(0, int(state))}
    for period in range(periods):
        path += _followed(successors, path[-1], phases[period % len(phases)][path[-1]])
        following = ((period + 1) % len(phases), path[-1])
        if following in checked_in:
            break
        checked_in.add(following)
    return np.array(path, dtype=np.int64)
