"""
The periodically state-observed MDP ⟨S, A, T, R, κ⟩ with discount γ (Definition 1).

The period may also be a pass schedule: gaps g_0, …, g_{m−1} between consecutive check-ins,
repeating cyclically (κ is the schedule [κ]).
"""

from __future__ import annotations

from functools import cached_property
import hashlib
import numbers
from typing import Iterable, Mapping, Optional, Sequence, Union

import numpy as np
from psomdp_core.validation import (
    as_float,
    is_real,
    REAL_KINDS,
    shown,
    single_period,
    validated_discount,
    validated_period,
)
import scipy.sparse as sp

ROW_SUM_TOLERANCE = 1e-9
VALUE_LIMIT = 1e300
"""The largest ``max |R| / (1 − γ)``, the bound on every value |V|, a model may have: the solvers
add and subtract values, and values near the float64 maximum 1.8e308 overflowed to inf and
came back as U* = nan with an error bound of nan (a goal reward of 1e306 at γ = 0.9999)."""
FINGERPRINT_BLOCK_ROWS = 512
DENSE_FINGERPRINT_STATES = 2048

TransitionInput = Union[np.ndarray, Sequence[sp.spmatrix]]


class PSOMDP:
    """
    A PSO-MDP: states are disclosed only every ``kappa`` steps (Section II, Definition 1).

    Or by a pass schedule: ``schedule`` = (g_0, …, g_{m−1}) are the ticks between
    consecutive check-ins, repeating cyclically, check-in i of a cycle being *phase* i and
    the start phase 0. Exactly one of ``kappa`` and ``schedule`` is given; ``kappa=K`` is
    the schedule (K,). The ``kappa`` property reads the period back; it exists only for a
    schedule of one gap.

    ``transitions[a]`` is the S×S CSR matrix with ``transitions[a][s, s2] = P(s2 | s, a)``
    (the paper's ``T(s2, a, s)``); ``rewards[s, a]`` is ``R(s, a)``; ``discount`` is γ of
    Eq. (1), required (its default None only lets it follow ``kappa``). ``noop`` names an
    action that keeps every state in place (the paper's a_⊥, Section IV-A) when there is one.
    Its reward is read from ``rewards`` like any other action's: 0 in a non-drift PSO-MDP, but
    an absorbing goal may pay for waiting.

    Construction validates everything and raises ``ValueError`` naming the bad value (the
    rewards too large for their discount among them: ``max |R| / (1 − γ)`` must not exceed
    ``VALUE_LIMIT``). The products the solvers need live in :mod:`psomdp_core.solvers.operators`.
    """

    def __init__(
        self,
        transitions: TransitionInput,
        rewards: np.ndarray,
        kappa: Optional[int] = None,
        discount: Optional[float] = None,
        noop: Optional[int] = None,
        state_names: Optional[Sequence[str]] = None,
        action_names: Optional[Sequence[str]] = None,
        schedule: Optional[Sequence[int]] = None,
    ) -> None:
        self.transitions = _validated_transitions(transitions)
        self.num_actions = len(self.transitions)
        self.num_states = self.transitions[0].shape[0]
        self.rewards = _validated_rewards(rewards, self.num_states, self.num_actions)
        self.schedule = validated_period(kappa, schedule)
        self.discount = validated_discount(discount)
        _check_value_range(self.rewards, self.discount)
        self.state_names = _validated_names(state_names, self.num_states, 'state', 's')
        self.action_names = _validated_names(action_names, self.num_actions, 'action', 'a')
        self.noop = self._validated_noop(noop)

    def _validated_noop(self, noop: Optional[int]) -> Optional[int]:
        if noop is None:
            return None
        integral = isinstance(noop, numbers.Integral) and not isinstance(noop, bool)
        if not integral or not 0 <= noop < self.num_actions:
            raise ValueError(
                f'noop must be an action index in [0, {self.num_actions}), got {shown(noop)}'
            )
        matrix = self.transitions[noop]  # canonical: one entry per stored (row, column)
        rows = np.repeat(np.arange(self.num_states), np.diff(matrix.indptr))
        on_diagonal = rows == matrix.indices
        deviations = np.abs(matrix.data - on_diagonal)
        has_diagonal = np.zeros(self.num_states, dtype=bool)
        has_diagonal[rows[on_diagonal]] = True
        if not np.all(has_diagonal) or np.any(deviations > ROW_SUM_TOLERANCE):
            raise ValueError(
                f'noop action {self.action_names[noop]!r} (index {noop}) must keep every state '
                'in place with probability 1'
            )
        return int(noop)

    @property
    def kappa(self) -> int:
        """Return the check-in period κ; raise ValueError if the schedule has several gaps."""
        return single_period(self.schedule, 'model')

    @property
    def num_phases(self) -> int:
        """Return the number m of gaps in the schedule (1 for a period κ)."""
        return len(self.schedule)

    @property
    def max_gap(self) -> int:
        """Return the longest gap of the schedule: the longest plan a check-in starts."""
        return max(self.schedule)

    def period_label(self) -> str:
        """Return ``'kappa K'`` for a period, ``'checkin_schedule [g_0, …]'`` for a schedule."""
        if self.num_phases == 1:
            return f'kappa {self.kappa}'
        return f'checkin_schedule {list(self.schedule)}'

    def with_kappa(self, kappa: int) -> 'PSOMDP':
        """Return the same dynamics with another check-in period."""
        return self._replaced(kappa=kappa, schedule=None)

    def with_schedule(self, schedule: Sequence[int]) -> 'PSOMDP':
        """Return the same dynamics with another pass schedule."""
        return self._replaced(schedule=schedule)

    def with_discount(self, discount: float) -> 'PSOMDP':
        """Return the same dynamics with another discount factor."""
        return self._replaced(discount=discount)

    def _replaced(self, **changes) -> 'PSOMDP':
        arguments = {
            'transitions': self.transitions,
            'rewards': self.rewards,
            'schedule': self.schedule,
            'discount': self.discount,
            'noop': self.noop,
            'state_names': self.state_names,
            'action_names': self.action_names,
        }
        arguments.update(changes)
        return PSOMDP(**arguments)

    def dense_transitions(self) -> np.ndarray:
        """Return T as a dense (A, S, S) array, ``T[a, s, s2] = P(s2 | s, a)``."""
        return np.stack([matrix.toarray() for matrix in self.transitions])

    @cached_property
    def stacked_transitions(self) -> sp.csr_matrix:
        """T stacked as one (A·S, S) CSR matrix: row ``a·S + s`` is ``P(· | s, a)``."""
        return sp.vstack(self.transitions, format='csr')

    def fingerprint(self) -> str:
        """
        Return a hash of T, R and γ, and of a schedule of several gaps: the problem's identity.

        κ does not enter (a schedule of one gap hashes as it always has, so that policy files
        keep their fingerprints; they record κ beside it); a schedule of m > 1 gaps does. T
        enters as the bytes of the dense (A, S, S) array up to ``DENSE_FINGERPRINT_STATES``
        states (as policy files have always recorded it), and above as its canonical CSR
        arrays (hashing 2.9 GB of mostly zeros took 3.6 s on a 100×100 map). It is computed
        once per model (a model does not change; its matrices are its own copies): the nodes
        ask for it at every request and map, 0.1 s each on a 1502-state map.
        """
        return self._fingerprint

    @cached_property
    def _fingerprint(self) -> str:
        """Return :meth:`fingerprint`'s hash, computed on first use."""
        digest = hashlib.sha256()
        digest.update(np.asarray([self.num_states, self.num_actions], dtype=np.int64).tobytes())
        for matrix in self.transitions:
            if self.num_states <= DENSE_FINGERPRINT_STATES:
                for start in range(0, self.num_states, FINGERPRINT_BLOCK_ROWS):
                    block = matrix[start: start + FINGERPRINT_BLOCK_ROWS]
                    digest.update(block.toarray().tobytes())
            else:  # canonical: sorted indices, no duplicates or stored zeros (validation)
                for array in (matrix.indptr, matrix.indices):
                    digest.update(np.ascontiguousarray(array, dtype=np.int64).tobytes())
                digest.update(np.ascontiguousarray(matrix.data, dtype=np.float64).tobytes())
        digest.update(np.ascontiguousarray(self.rewards, dtype=np.float64).tobytes())
        digest.update(np.float64(self.discount).tobytes())
        if self.num_phases > 1:
            digest.update(b'checkin_schedule')
            digest.update(np.asarray(self.schedule, dtype=np.int64).tobytes())
        return digest.hexdigest()

    def __repr__(self) -> str:
        period = (
            f'kappa={self.kappa}' if self.num_phases == 1 else f'schedule={list(self.schedule)}'
        )
        return (
            f'PSOMDP(states={self.num_states}, actions={self.num_actions}, {period}, '
            f'discount={self.discount}, noop={self.noop})'
        )


def _entry_row(matrix: sp.csr_matrix, entry: int) -> int:
    """Return the row of a CSR matrix's stored entry ``entry`` (for an error message)."""
    return int(np.searchsorted(matrix.indptr, entry, side='right') - 1)


def _validated_transitions(transitions: TransitionInput) -> tuple:
    if isinstance(transitions, np.ndarray):
        if transitions.ndim != 3:
            raise ValueError(
                f'transitions must have shape (A, S, S), got shape {transitions.shape}'
            )
        matrices = [transitions[a] for a in range(transitions.shape[0])]
    elif isinstance(transitions, Iterable) and not isinstance(transitions, (str, bytes, Mapping)):
        matrices = list(transitions)
    else:
        raise ValueError(
            'transitions must be an (A, S, S) array or a sequence of A (S, S) matrices, got '
            f'{type(transitions).__name__}'
        )
    if not matrices:
        raise ValueError('transitions must contain at least one action')
    checked = []
    for action, matrix in enumerate(matrices):
        matrix = _probability_matrix(matrix, f'transitions[{action}]')
        if matrix.shape[0] == 0:
            raise ValueError(f'transitions[{action}] must have at least one state, got (0, 0)')
        if checked and matrix.shape != checked[0].shape:
            raise ValueError(
                f'transitions[{action}] has shape {matrix.shape}, but '
                f'transitions[0] has {checked[0].shape}'
            )
        data = matrix.data
        if not np.all(np.isfinite(data)):
            entry = int(np.argmin(np.isfinite(data)))
            row = _entry_row(matrix, entry)
            raise ValueError(
                f'transitions[{action}][{row}, {matrix.indices[entry]}] is not finite: '
                f'{shown(data[entry])}'
            )
        if np.any(data < 0):
            row = _entry_row(matrix, int(np.argmax(data < 0)))
            raise ValueError(f'transitions[{action}] has a negative probability in row {row}')
        sums = np.asarray(matrix.sum(axis=1)).ravel()
        bad = np.flatnonzero(np.abs(sums - 1.0) > ROW_SUM_TOLERANCE)
        if bad.size:
            raise ValueError(
                f'transitions[{action}] row {int(bad[0])} sums to {shown(sums[bad[0]])}, not 1 '
                f'(tolerance {ROW_SUM_TOLERANCE})'
            )
        matrix.sum_duplicates()
        matrix.eliminate_zeros()
        checked.append(matrix)
    return tuple(checked)


def _probability_matrix(matrix: object, name: str) -> sp.csr_matrix:
    """
    Return ``matrix`` as a square float64 CSR matrix of its own; ValueError naming ``name`` else.

    A copy, always: a caller's float64 CSR matrix was taken as it was, so validation removed
    its explicit zeros and the caller's later changes changed the model (its fingerprint, not
    the solvers' cached operators).
    """
    if not sp.issparse(matrix):
        matrix = _real_array(matrix, name)
    if matrix.dtype.kind not in REAL_KINDS:
        raise ValueError(f'{name} must hold real probabilities, got a {matrix.dtype} matrix')
    if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1]:
        raise ValueError(f'{name} must be square (S, S), got shape {matrix.shape}')
    return sp.csr_matrix(matrix, dtype=np.float64, copy=True)


def _real_array(values: object, name: str) -> np.ndarray:
    """Return ``values`` as a numpy array of real numbers; ValueError naming ``name`` otherwise."""
    try:
        array = np.asarray(values)
    except (TypeError, ValueError) as error:  # ragged nesting
        raise ValueError(f'{name} must be an array of real numbers: {error}') from None
    if array.dtype == object and all(is_real(value) for value in array.flat):
        # Python ints beyond 64 bits, Fractions, Decimals: as floats (too large ones: ±inf).
        return np.array([as_float(value) for value in array.flat]).reshape(array.shape)
    if array.dtype.kind not in REAL_KINDS:
        raise ValueError(
            f'{name} must hold real numbers, got {type(values).__name__} of dtype {array.dtype}'
        )
    return array


def _check_value_range(rewards: np.ndarray, discount: float) -> None:
    """Raise ValueError if the values of ``rewards`` at ``discount`` may exceed ``VALUE_LIMIT``."""
    if rewards.size:
        state, action = np.unravel_index(np.argmax(np.abs(rewards)), rewards.shape)
        check_reward_range(rewards[state, action], discount, f'rewards[{state}, {action}]')


def check_reward_range(reward: float, discount: float, name: str) -> None:
    """
    Raise ValueError naming ``name`` if a reward of ``reward`` is too large for ``discount``.

    Too large: values may reach ``|reward| / (1 − γ)`` > ``VALUE_LIMIT``.
    """
    largest = abs(float(reward))
    if largest > VALUE_LIMIT * (1.0 - discount):
        raise ValueError(
            f'{name} = {shown(reward)} is too large for discount {shown(discount)}: values '
            f'reach |R| / (1 − γ) = {largest / (1.0 - discount):.3g}, beyond the '
            f'{VALUE_LIMIT:.0e} the solvers allow (scale the rewards down)'
        )


def _validated_rewards(rewards: np.ndarray, num_states: int, num_actions: int) -> np.ndarray:
    rewards = _real_array(rewards, 'rewards').astype(np.float64)
    if rewards.shape != (num_states, num_actions):
        raise ValueError(
            f'rewards must have shape (S, A) = ({num_states}, {num_actions}), got {rewards.shape}'
        )
    if not np.all(np.isfinite(rewards)):
        state, action = np.argwhere(~np.isfinite(rewards))[0]
        raise ValueError(
            f'rewards[{state}, {action}] is not finite: {shown(rewards[state, action])}'
        )
    rewards.setflags(write=False)
    return rewards


def _validated_names(names: Optional[Sequence[str]], count: int, kind: str, prefix: str) -> tuple:
    if names is None:
        return tuple(f'{prefix}{index}' for index in range(count))
    if isinstance(names, (str, bytes)) or not isinstance(names, Iterable):
        raise ValueError(f'{kind}_names must be a sequence of {count} names, got {shown(names)}')
    names = tuple(str(name) for name in names)
    if len(names) != count:
        raise ValueError(f'{kind}_names must have {count} entries, got {len(names)}')
    return names
