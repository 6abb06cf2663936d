"""
Composed transitions T^τ and discounted rewards R^{τ,γ} (Section II, Definitions 2–3).

Two views of the same recursion:

* forward, for explicit rows (a start state and an action prefix each): a row holds the
  belief ``T^τ(·, prefix, s)`` of Eq. (2), in the layout of
  :func:`~psomdp_core.solvers.operators.belief_operators`, and the reward ``R^{τ,γ}(s, prefix)``
  of Eq. (3); :func:`extend_rows` / :func:`expand_rows` append one action (Algorithm 1,
  lines 5–6);
* backward, for *every* sequence at once: :func:`backup_all_sequences` returns
  ``R^{L,γ}(s, u) + γ^L Σ_{s'} T^L(s', u, s) V(s')`` for all ``u ∈ A^L`` without ever
  forming ``T^L`` (the argument of the max in Eq. (4)).
"""

from __future__ import annotations

from typing import Iterator, Optional, Tuple

import numpy as np

from psomdp_core.model import PSOMDP
from psomdp_core.solvers.operators import belief_operators, Beliefs, consecutive_bounds
from psomdp_core.validation import validated_indices


def extend_rows(
    model: PSOMDP, beliefs: Beliefs, rewards: np.ndarray, depth: int, actions: np.ndarray
) -> Tuple[Beliefs, np.ndarray]:
    """
    Append ``actions[i]`` to row i of a depth-``depth`` composition.

    ``R^{τ+1,γ}(s, p a) = R^{τ,γ}(s, p) + γ^τ Σ_{s'} T^τ(s', p, s) R(s', a)`` and
    ``T^{τ+1}(·, p a, s) = T^τ(·, p, s) T_a`` (Eqs. (2)–(3) one step further; Eq. (9) with
    one action after the prefix). Return the extended beliefs and rewards.
    """
    operators = belief_operators(model)
    actions = np.asarray(actions, dtype=np.int64)
    step_rewards = operators.step_rewards(beliefs, actions)
    return operators.step(beliefs, actions), rewards + model.discount**depth * step_rewards


def expand_rows(
    model: PSOMDP, beliefs: Beliefs, rewards: np.ndarray, depth: int
) -> Tuple[Beliefs, np.ndarray]:
    """
    Return every row extended by every action; row ``i * A + a`` is row i followed by ``a``.

    With rows sorted by (state, prefix code), the result stays sorted by
    (state, prefix code · A + a), the codes of the extended prefixes.
    """
    operators = belief_operators(model)
    step_rewards = operators.expected(beliefs, model.rewards)
    next_rewards = rewards[:, None] + model.discount**depth * step_rewards
    return operators.expand(beliefs), next_rewards.ravel()


def compose_rows(
    model: PSOMDP, start_states: np.ndarray, sequences: np.ndarray
) -> Tuple[Beliefs, np.ndarray]:
    """
    Return ``T^L(·, u_i, s_i)`` and ``R^{L,γ}(s_i, u_i)`` for sequences (n, L).

    ``T^L`` comes as belief rows (n, S) in the operators' layout, ``R^{L,γ}`` as an (n,) array.
    ValueError unless ``sequences`` is (n, L) for the n ``start_states``.
    """
    start_states = np.asarray(start_states, dtype=np.int64)
    sequences = np.asarray(sequences, dtype=np.int64)
    if sequences.ndim != 2 or sequences.shape[0] != start_states.shape[0]:
        raise ValueError(
            f'sequences must be (n, L) for the n = {start_states.shape[0]} start states, '
            f'got shape {sequences.shape}'
        )
    beliefs = belief_operators(model).point_masses(start_states)
    rewards = np.zeros(start_states.shape[0])
    for depth in range(sequences.shape[1]):
        beliefs, rewards = extend_rows(model, beliefs, rewards, depth, sequences[:, depth])
    return beliefs, rewards


def compose_sequences(
    model: PSOMDP, start_states: np.ndarray, sequences: np.ndarray
) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return ``T^L(·, u_i, s_i)`` as an (n, S) array and ``R^{L,γ}(s_i, u_i)`` (n,).

    The sequences ``u_i`` are the rows (n, L) of ``sequences``. It is :func:`compose_rows` with
    dense belief rows whatever the model's layout, for inspection; states and actions must be
    integer indices of the model's (ValueError naming the first that is not: a negative one
    read from the end, a float was truncated).
    """
    start_states = validated_indices(start_states, model.num_states, 'start state')
    sequences = validated_indices(sequences, model.num_actions, 'sequence action')
    beliefs, rewards = compose_rows(model, start_states, sequences)
    return belief_operators(model).to_array(beliefs), rewards


def prepend_every_action(
    model: PSOMDP, backups: np.ndarray, states: Optional[slice] = None
) -> np.ndarray:
    """
    Return ``G_{k+1}`` (S, A^{k+1}), the backups one action longer, from ``G_k`` (S, A^k).

    ``G_{k+1}(s, a u) = R(s, a) + γ Σ_{s'} T(s', a, s) G_k(s', u)``; only its n rows
    ``states`` (a slice of consecutive states), (n, A^{k+1}), if given.
    """
    prepended = belief_operators(model).successor_values(backups, states)
    prepended *= model.discount
    prepended += model.rewards[_rows(states), :, None]
    return prepended.reshape(prepended.shape[0], model.num_actions * backups.shape[1])


def backup_all_sequences(model: PSOMDP, length: int, terminal_values: np.ndarray) -> np.ndarray:
    """
    Return the (S, A^L) backups ``R^{L,γ}(s, u) + γ^L Σ_{s'} T^L(s', u, s) V(s')``, L = ``length``.

    Column ``code`` holds the sequence with that code (first action most significant).
    """
    backups = np.asarray(terminal_values, dtype=np.float64).reshape(model.num_states, 1)
    for _ in range(length):
        backups = prepend_every_action(model, backups)
    return backups


def backups_by_length(
    model: PSOMDP, max_length: int, terminal_values: np.ndarray
) -> Iterator[np.ndarray]:
    """Yield ``G_1, …, G_max_length``, the backups of :func:`backup_all_sequences` by length."""
    backups = np.asarray(terminal_values, dtype=np.float64).reshape(model.num_states, 1)
    for _ in range(max_length):
        backups = prepend_every_action(model, backups)
        yield backups


def best_sequence_backups(
    model: PSOMDP, length: int, terminal_values: np.ndarray
) -> Tuple[np.ndarray, np.ndarray]:
    """
    Return, per state, the largest backup over all ``u ∈ A^length`` and its first maximiser's code.

    Beyond a small table, the (S, A^length) table is never held
    (:func:`best_prepended_backups`).
    """
    if length == 0:
        return np.asarray(terminal_values, dtype=np.float64).copy(), np.zeros(
            model.num_states, dtype=np.int64
        )
    return best_prepended_backups(model, backup_all_sequences(model, length - 1, terminal_values))


def best_prepended_backups(
    model: PSOMDP, backups: np.ndarray, states: Optional[slice] = None
) -> Tuple[np.ndarray, np.ndarray]:
    """
    Per state, the largest entry of ``G_{k+1}`` and the code of the first maximiser, from ``G_k``.

    ``G_{k+1}`` is :func:`prepend_every_action` of ``backups`` (S, A^k), at the states
    ``states`` (a slice of n states; None for every state). Beyond a small table it is computed
    in chunks of states (the sparse layout, ``operators.CHUNK_ENTRIES`` entries or one state
    at a time) or one first action at a time (the dense layout, beyond
    ``operators.DENSE_PRODUCT_ENTRIES``), as
    :meth:`~psomdp_core.solvers.operators.BeliefOperators.successor_chunk_rows` says; every
    entry is that of the whole table, bit for bit.
    """
    first, stop = consecutive_bounds(states, model.num_states)
    operators = belief_operators(model)
    chunk_rows = operators.successor_chunk_rows(stop - first, backups.shape[1])
    if chunk_rows is None:
        return _best_by_first_action(model, backups, states, stop - first)
    if chunk_rows >= stop - first:
        return _row_maxima(prepend_every_action(model, backups, states))
    starts = range(first, stop, chunk_rows)
    chunks = [slice(start, min(stop, start + chunk_rows)) for start in starts]
    parts = [_row_maxima(prepend_every_action(model, backups, chunk)) for chunk in chunks]
    best, codes = zip(*parts)
    return np.concatenate(best), np.concatenate(codes)


def _best_by_first_action(
    model: PSOMDP, backups: np.ndarray, states: Optional[slice], count: int
) -> Tuple[np.ndarray, np.ndarray]:
    """Return :func:`best_prepended_backups` at ``count`` states, one first action at a time."""
    block = backups.shape[1]
    chosen = _rows(states)
    best = np.full(count, -np.inf)
    best_codes = np.zeros(count, dtype=np.int64)
    operators = belief_operators(model)
    for action in range(model.num_actions):
        prepended = operators.action_successor_values(action, backups, states)
        prepended *= model.discount
        prepended += model.rewards[chosen, action, None]
        values, columns = _row_maxima(prepended)
        better = values > best
        best[better] = values[better]
        best_codes[better] = action * block + columns[better]
    return best, best_codes


def _row_maxima(table: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
    """Return each row's largest entry and the column of its first occurrence."""
    columns = table.argmax(axis=1)
    return table[np.arange(columns.shape[0]), columns], columns


def _rows(states: Optional[slice]) -> slice:
    """Return the slice of the rows of ``states``: every row for None."""
    return slice(None) if states is None else states
