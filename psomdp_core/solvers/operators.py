"""
Belief and value operators of a PSO-MDP, in the layout that suits the model.

A *belief row* is ``T^τ(·, p, s)``, the distribution over states τ steps after a check-in
in s under the action prefix p (Definition 2, Eq. (2)); its reward ``R^{τ,γ}(s, p)``
(Definition 3, Eq. (3)) is kept beside it by the callers. Every product the solvers need
is a method of :class:`BeliefOperators`, and :func:`belief_operators` picks the layout:

* :class:`DenseOperators`: belief rows as an (n, S) float array — fastest on small models;
* :class:`SparseOperators`: belief rows as an (n, S) CSR matrix holding only their
  support. From a check-in, a belief after τ steps lives on the states reachable in τ
  steps (at most (2τ + 1)² cells on a grid, whatever its size), so work and memory per
  row do not grow with |S|. Value tables indexed by (start state, state) are stored on
  the same reachability pattern.

Callers never ask which layout they have: they pass belief rows back to the same
operators. Both layouts are exact; they differ only in speed and memory.
"""

from __future__ import annotations

from functools import cached_property, lru_cache
import inspect
from typing import Callable, Dict, List, Optional, Sequence, Tuple, Union
import weakref

import numpy as np
from psomdp_core.model import PSOMDP
from psomdp_core.solvers.iteration import round_off, ROUNDING
from psomdp_core.solvers.sequences import encode_sequences
import scipy.sparse as sp

DENSE_STATE_LIMIT = 128
"""Models with at most this many states use the dense layout; larger ones the sparse one.
Measured with branch and bound: dense is 3× faster on the 56-state rover map at κ = 8 to
12 and about even at 126 states; sparse is 1.7× faster at 198 grid states (κ = 8) and 3×
on a random 300-state model even where the beliefs cover every state (κ = 4)."""
SUPPORT_SAMPLE = 64
"""How many evenly spaced start states (at most) the sparse layout's row sizes average over
(:meth:`SparseOperators.row_bytes`)."""
EVERY_ACTION_ROWS = 4096
"""Below this many (row, action) pairs, the dense :meth:`DenseOperators.step` steps every
row by every action in one product and picks its own; above it, one product per action is
cheaper."""
DOT_BLOCK_ROWS = 1 << 15
CHUNK_ENTRIES = 1 << 18
"""The entries of the sparse layout's chunks of rows of a backup table that
:func:`~psomdp_core.solvers.composition.best_prepended_backups` maximises (2 MiB of float64):
a chunk stays in cache and reuses memory the process has mapped already, where a whole table
is fresh pages each time. On a 200×200 grid (|A| = 5) the best of the 625-sequence backups
took 0.07 s in chunks against 0.12 s one first action at a time, and 0.09 s against 0.34 s
where the pages were new to the process."""
DENSE_PRODUCT_ENTRIES = 1 << 22
"""The entries up to which the dense layout steps a backup table in one product (32 MiB);
beyond, one first action at a time. Chunks of rows would not help there: a dense product
reads every row of the table whatever rows it steps (naive at κ = 9 on the 6×11 map took 18%
longer in chunks of rows)."""
EXPECTATION_BLOCK_ENTRIES = 1 << 20
"""Expectations :meth:`BeliefOperators.best_expected_columns` computes at once (8 MiB): a
block that stays in cache is 3× faster than the (n, K) product at once on a 200×200 grid."""
COLUMN_BLOCK_ENTRIES = 1 << 22
"""The number of entries of the (S, rows, k) table slices the dense
:meth:`DenseOperators.column_dots` gathers at once (32 MiB)."""
KRYLOV_TOLERANCE = 1e-14
KRYLOV_ITERATIONS = 1000
REFINEMENT_SWEEPS = 4
KRYLOV_CORRECTIONS = 2
RESIDUAL_ULPS = 16
"""The settings of the sparse policy evaluation's iterative solve: BiCGSTAB's relative
tolerance and most iterations, the fixed-point sweeps that refine it, the corrections solved
from its residual, and the residual it must reach (in ulps of the largest value) not to fall
back to the LU."""
CYCLE_SWEEP_LIMIT = 200
"""The most sweeps around a pass schedule's chain that evaluate its plans; past them (slow
discounting over a short cycle) one sparse LU solve does
(:meth:`BeliefOperators.cyclic_policy_values`)."""

Beliefs = Union[np.ndarray, sp.csr_matrix]
ValueTable = Union[np.ndarray, sp.csr_matrix]

_CACHE: 'weakref.WeakKeyDictionary[PSOMDP, BeliefOperators]' = weakref.WeakKeyDictionary()


def belief_operators(model: PSOMDP) -> 'BeliefOperators':
    """Return the operators of ``model`` (built once per model)."""
    operators = _CACHE.get(model)
    if operators is None:
        dense = model.num_states <= DENSE_STATE_LIMIT
        operators = DenseOperators(model) if dense else SparseOperators(model)
        _CACHE[model] = operators
    return operators


def cycle_sweeps_needed(step_discounts: Sequence[float]) -> float:
    """
    Return the sweeps around a cycle discounted by ``Π step_discounts`` = ρ that reach round-off.

    From zero, k sweeps leave an error of about ``ρ^k / (1 − ρ)`` of the values' scale; it is
    within 64 ulps (``ROUNDING``) when k ≥ log(ROUNDING·(1 − ρ)) / log ρ.
    """
    cycle = float(np.prod(step_discounts))
    if cycle == 0.0:
        return 1.0
    return float(np.log(ROUNDING * (1.0 - cycle)) / np.log(cycle))


class BeliefOperators:
    """
    The interface both layouts implement.

    ``model`` is the PSO-MDP they act for (a weak proxy: the operators live as long as their
    model).
    """

    model: PSOMDP

    def point_masses(self, states: np.ndarray) -> Beliefs:
        """Return belief rows, row i certain of ``states[i]`` (τ = 0)."""
        raise NotImplementedError

    def belief_rows(self, distributions: np.ndarray) -> Beliefs:
        """Return the rows (n, S) of distributions over states in this layout."""
        raise NotImplementedError

    def select(self, beliefs: Beliefs, rows: np.ndarray) -> Beliefs:
        """Return the rows ``rows`` (indices or a boolean mask) of ``beliefs``."""
        return beliefs[rows]

    def concatenate(self, parts: Sequence[Beliefs]) -> Beliefs:
        """Return the rows of ``parts`` one after another."""
        raise NotImplementedError

    def replaced(self, beliefs: Beliefs, rows: np.ndarray, new_rows: Beliefs) -> Beliefs:
        """Return ``beliefs`` with rows ``rows`` (indices) replaced by the rows of ``new_rows``."""
        order = np.arange(beliefs.shape[0])
        order[rows] = beliefs.shape[0] + np.arange(len(rows))
        return self.select(self.concatenate([beliefs, new_rows]), order)

    def to_array(self, beliefs: Beliefs) -> np.ndarray:
        """Return ``beliefs`` as an (n, S) array (for inspection; the solvers do not use it)."""
        raise NotImplementedError

    def expected(self, beliefs: Beliefs, values: np.ndarray) -> np.ndarray:
        """Return ``beliefs @ values``: the expectation of ``values`` (S,) or (S, m) per row."""
        return np.asarray(beliefs @ values)

    def best_expected_columns(self, beliefs: Beliefs, table: np.ndarray) -> np.ndarray:
        """
        Return, per row, the first column of ``table`` (S, K) with the largest expectation.

        The expectations are computed ``EXPECTATION_BLOCK_ENTRIES`` at a time and never held
        for every row at once.
        """
        count = beliefs.shape[0]
        rows = max(1, EXPECTATION_BLOCK_ENTRIES // max(1, table.shape[1]))
        columns = np.empty(count, dtype=np.int64)
        for start in range(0, count, rows):
            block = slice(start, start + rows)
            expected = self.expected(self.select(beliefs, block), table)
            columns[block] = np.argmax(expected, axis=1)
        return columns

    def step_rewards(self, beliefs: Beliefs, actions: np.ndarray) -> np.ndarray:
        """Return ``Σ_s beliefs[i, s] R(s, actions[i])``, row i's expected reward of its action."""
        raise NotImplementedError

    def step(self, beliefs: Beliefs, actions: np.ndarray) -> Beliefs:
        """Return every row one step later, row i being ``beliefs[i] T_{actions[i]}``."""
        raise NotImplementedError

    def expand(self, beliefs: Beliefs) -> Beliefs:
        """Return every row after every action: row ``i·A + a`` is ``beliefs[i] T_a``."""
        raise NotImplementedError

    def successor_values(self, values: np.ndarray, states: Optional[slice] = None) -> np.ndarray:
        """
        Return the expected ``values`` one step later from ``states`` under every action.

        The result is ``Σ_{s2} P(s2 | s, a) values[s2, j]`` as an (n, A, m) array for values
        (S, m), or (n, A) for values (S,), computed in one product; ``states`` is a slice of
        n states, None for every state.
        """
        num_actions = self.model.num_actions
        by_state, count = _state_rows(self._by_state, states, self.model.num_states, num_actions)
        successors = np.asarray(by_state @ values)
        return successors.reshape((count, num_actions) + values.shape[1:])

    def successor_chunk_rows(self, rows: int, width: int) -> Optional[int]:
        """
        Return how many of ``rows`` states to step at once, a (S, ``width``) table's backups.

        None: step every state one action at a time. A chunk's entries are those of one
        product, bit for bit (:func:`~psomdp_core.solvers.composition.best_prepended_backups`).
        """
        raise NotImplementedError

    def action_successor_values(
        self, action: int, values: np.ndarray, states: Optional[slice] = None
    ) -> np.ndarray:
        """Return ``T_action @ values`` at ``states`` (a slice; None for every state)."""
        transitions, _ = _state_rows(self._transitions[action], states, self.model.num_states)
        return np.asarray(transitions @ values)

    def policy_transitions(self, choices: np.ndarray) -> Beliefs:
        """Return the belief rows of one step of a policy, row s ``P(· | s, choices[s])``."""
        states = np.arange(self.model.num_states)
        choices = np.asarray(choices, dtype=np.int64)
        return self._by_state[states * self.model.num_actions + choices]

    def policy_values(
        self,
        beliefs: Beliefs,
        rewards: np.ndarray,
        step_discount: float,
        initial: Optional[np.ndarray] = None,
    ) -> np.ndarray:
        """
        Solve ``V = r + γ^L P V`` exactly for a policy whose row s of ``P`` is ``beliefs[s]``.

        It is one (S, S) linear system; return V. ``initial``, the values of plans close to
        these (the previous round's), is where an iterative solve starts.
        """
        raise NotImplementedError

    def cyclic_policy_values(
        self,
        beliefs: Sequence[Beliefs],
        rewards: Sequence[np.ndarray],
        step_discounts: Sequence[float],
        initial: Optional[np.ndarray] = None,
    ) -> np.ndarray:
        """
        Return the values (m, S) of the cyclic chain over (phase, state) of a pass schedule.

        ``V_i = r_i + γ_i P_i V_{i+1 mod m}``, row s of ``P_i`` being ``beliefs[i][s]``, solved
        exactly; one phase is :meth:`policy_values`. A cycle of the chain contracts by
        ``ρ = Π γ_i``: where at most ``CYCLE_SWEEP_LIMIT`` sweeps around it bring the values
        to within their round-off (:func:`cycle_sweeps_needed`), they are swept
        (:meth:`swept_cycle_values`, a few sparse products each); otherwise, or if the
        sweeps fall short, one sparse LU solve of the (m·S, m·S) system. Both are exact to the
        round-off of the values, which the solvers' slack and error bounds already allow for.

        The LU keeps the unknowns in their natural (phase, state) order: elimination then runs
        around the cycle, its fill the composed beliefs of a whole cycle, less than the column
        orderings give (on a 50×50 grid with the gaps 4, 8, 6: 2.3 M entries in L and U and
        0.65 s, against 3.9 M and 1.5 s with SuperLU's default COLAMD; the sweeps take 0.02 s).
        ``initial`` (m, S), values of plans close to these, is where one phase's iterative
        solve starts.
        """
        if len(beliefs) == 1:
            start = None if initial is None else initial[0]
            return self.policy_values(beliefs[0], rewards[0], step_discounts[0], start)[None, :]
        if cycle_sweeps_needed(step_discounts) <= CYCLE_SWEEP_LIMIT:
            swept = self.swept_cycle_values(beliefs, rewards, step_discounts)
            if swept is not None:
                return swept
        num_phases, num_states = len(beliefs), self.model.num_states
        blocks = [[None] * num_phases for _ in range(num_phases)]
        for phase, (rows, discount) in enumerate(zip(beliefs, step_discounts)):
            blocks[phase][phase] = sp.identity(num_states, format='csr')
            following = (phase + 1) % num_phases
            blocks[phase][following] = -discount * sp.csr_matrix(rows)
        # Imported only where used: `psomdp --help` need not import scipy.sparse.linalg.
        from scipy.sparse.linalg import splu

        system = sp.bmat(blocks, format='csc')
        factors = splu(system, permc_spec='NATURAL')
        values = factors.solve(np.concatenate(rewards).astype(np.float64))
        return values.reshape(num_phases, num_states)

    def swept_cycle_values(
        self,
        beliefs: Sequence[Beliefs],
        rewards: Sequence[np.ndarray],
        step_discounts: Sequence[float],
    ) -> Optional[np.ndarray]:
        """
        Return the chain's values by sweeps around the cycle, None if the limit is reached first.

        A sweep computes phase m − 1 from phase 0, then each phase from the next, down to
        phase 0: the map on phase 0 contracts by ρ, so once a sweep changes the values by
        ``δ``, every phase is within ``δ/(1 − ρ)`` of the exact values; the sweeps stop when
        that is within the round-off of the values.
        """
        num_phases = len(beliefs)
        cycle = float(np.prod(step_discounts))
        values = np.zeros((num_phases, self.model.num_states))
        for _ in range(CYCLE_SWEEP_LIMIT):
            previous = values[0].copy()
            for phase in reversed(range(num_phases)):
                following = values[(phase + 1) % num_phases]
                expected = self.expected(beliefs[phase], following)
                values[phase] = rewards[phase] + step_discounts[phase] * expected
            change = float(np.max(np.abs(values[0] - previous)))
            if change / (1.0 - cycle) <= round_off(values):
                return values
        return None

    def prepare_suffix_value_tables(self, length: int, shortest: int, tabulated: int) -> None:
        """
        Build what :meth:`suffix_value_tables` of plans of ``length`` reads of the model once.

        ``shortest`` is as passed to :meth:`suffix_value_tables`, ``tabulated`` is
        ``len(completions) − 1`` there (at least 1; the solver's searches pass their lookahead
        for both).

        Processes forked afterwards inherit it instead of each building its own; the sparse
        layout keeps the patterns of where the states can be
        (:meth:`SparseOperators.reachable`), the dense layout reads nothing.
        """

    def suffix_value_tables(
        self,
        plans: np.ndarray,
        completions: List[np.ndarray],
        start_states: Optional[np.ndarray] = None,
        shortest: int = 1,
    ) -> Dict[int, 'ValueTable']:
        """
        Return, for m = ``shortest`` … L − 1, the table of values of each plan's last m actions.

        ``plans`` (S, L) are every state's plans; the tables hold the rows of ``start_states``
        (default: every state), in that order. Entry [i, s'] of table m is the value from s' of
        the last m actions of the plan of ``start_states[i]`` followed by the terminal values V
        at the check-in, only at the s' a belief row from that state can reach in L − m steps
        (Eq. (20) with that suffix). A row depends on its own plan only, so the tables of a
        block of start states are rows of the tables of every state, bit for bit.

        ``completions[m]`` is the (S, A^m) table of backups of V over every m-sequence
        (``completions[0]`` is V as a column); longer suffixes add one action at a time.
        """
        raise NotImplementedError

    def row_dots(
        self, beliefs: Beliefs, table_rows: np.ndarray, table: 'ValueTable'
    ) -> np.ndarray:
        """Return ``beliefs[i] · table[table_rows[i]]`` for every row i (a suffix value table)."""
        raise NotImplementedError

    def column_dots(
        self, beliefs: Beliefs, table: np.ndarray, columns: np.ndarray
    ) -> np.ndarray:
        """
        Return (n, k): entry [i, j] is ``Σ_x beliefs[i, x] · table[x, columns[i, j]]``.

        ``table`` is (S, K) and ``columns`` (n, k): each row's expectation of its own columns.
        """
        raise NotImplementedError

    def reachable_maxima(self, values: np.ndarray, steps: int) -> np.ndarray:
        """Return, per state s, the largest of ``values`` (S,) where s can be after ``steps``."""
        raise NotImplementedError

    def row_bytes(self, steps: int) -> float:
        """Return the memory of one belief row ``steps`` steps after a check-in, in bytes."""
        raise NotImplementedError


class DenseOperators(BeliefOperators):
    """Belief rows as (n, S) float arrays; T as (A, S, S) and its every-action stacks."""

    def __init__(self, model: PSOMDP) -> None:
        self.model = weakref.proxy(model)  # the cache must not keep its key alive
        self._transitions = model.dense_transitions()
        num_states = model.num_states
        # [T_0 | … | T_{A−1}] (S, A·S) for beliefs; the state-major (S·A, S) stack (row
        # s·A + a is P(· | s, a)) for columns of values, the action-major one for rows.
        self._every_action = np.concatenate(list(self._transitions), axis=1)
        self._by_state = self._transitions.transpose(1, 0, 2).reshape(-1, num_states)
        self._by_action = self._transitions.reshape(-1, num_states)
        self._reach_masks: Dict[int, np.ndarray] = {}

    def point_masses(self, states: np.ndarray) -> np.ndarray:
        beliefs = np.zeros((np.shape(states)[0], self.model.num_states))
        beliefs[np.arange(beliefs.shape[0]), states] = 1.0
        return beliefs

    def belief_rows(self, distributions: np.ndarray) -> np.ndarray:
        return np.array(distributions, dtype=np.float64, ndmin=2)

    def concatenate(self, parts: Sequence[np.ndarray]) -> np.ndarray:
        return np.concatenate(parts)

    def to_array(self, beliefs: np.ndarray) -> np.ndarray:
        return beliefs

    def step_rewards(self, beliefs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        return np.einsum('ns,ns->n', beliefs, self.model.rewards.T[actions])

    def step(self, beliefs: np.ndarray, actions: np.ndarray) -> np.ndarray:
        count = beliefs.shape[0]
        if count * self.model.num_actions <= EVERY_ACTION_ROWS:
            stepped = (beliefs @ self._every_action).reshape(
                count, self.model.num_actions, self.model.num_states
            )
            return stepped[np.arange(count), actions]
        next_beliefs = np.empty_like(beliefs)
        for action in np.flatnonzero(np.bincount(actions, minlength=self.model.num_actions)):
            selected = actions == action
            next_beliefs[selected] = beliefs[selected] @ self._transitions[action]
        return next_beliefs

    def successor_chunk_rows(self, rows: int, width: int) -> Optional[int]:
        # A dense product reads every row of the table whatever rows it steps: every row in
        # one product, or one action at a time.
        fits = rows * self.model.num_actions * width <= DENSE_PRODUCT_ENTRIES
        return rows if fits else None

    def expand(self, beliefs: np.ndarray) -> np.ndarray:
        return (beliefs @ self._every_action).reshape(-1, self.model.num_states)

    def reachable_maxima(self, values: np.ndarray, steps: int) -> np.ndarray:
        """
        Return the maxima of :meth:`BeliefOperators.reachable_maxima`, from a dense 0/1 mask.

        The same states (T has no stored zeros) and maxima as the one-step iteration of
        :meth:`SparseOperators.reachable_maxima`, which on the 24-state rover map at 8 steps
        takes 0.16 ms (most of it the sparse one-step pattern) against these products' 0.02 ms
        (its whole solve at κ = 8 takes about 4 ms).
        """
        if steps not in self._reach_masks:
            # By squaring: the reach of 2j steps is that of j steps twice. float32 counts of at
            # most S ≤ DENSE_STATE_LIMIT paths are exact.
            power = np.any(self._transitions > 0, axis=0).astype(np.float32)
            reach = np.eye(self.model.num_states, dtype=np.float32)
            remaining = steps
            while remaining:
                if remaining & 1:
                    reach = (reach @ power > 0).astype(np.float32)
                remaining >>= 1
                if remaining:
                    power = (power @ power > 0).astype(np.float32)
            self._reach_masks[steps] = reach > 0
        return np.where(self._reach_masks[steps], values, -np.inf).max(axis=1)

    def policy_values(
        self,
        beliefs: np.ndarray,
        rewards: np.ndarray,
        step_discount: float,
        initial: Optional[np.ndarray] = None,
    ) -> np.ndarray:
        system = np.eye(beliefs.shape[0]) - step_discount * beliefs
        return np.linalg.solve(system, rewards)

    def suffix_value_tables(
        self,
        plans: np.ndarray,
        completions: List[np.ndarray],
        start_states: Optional[np.ndarray] = None,
        shortest: int = 1,
    ) -> Dict[int, np.ndarray]:
        model = self.model
        length, num_actions = plans.shape[1], model.num_actions
        starts = np.arange(model.num_states)
        codes = encode_sequences(plans, num_actions)
        tables = {}
        first_built = _first_built_suffix_length(shortest, len(completions) - 1)
        for remaining in range(first_built, length):  # as the sparse layout's, below
            if remaining < len(completions):
                tables[remaining] = completions[remaining][:, codes % num_actions**remaining].T
                continue
            actions = plans[:, length - remaining]
            # successors[i, a, s] = Σ_{s2} P(s2 | s, a) · previous[i, s2], for every state i
            # (small models: one product, whose rows do not depend on which are asked for)
            successors = tables[remaining - 1] @ self._by_action.T
            successors = successors.reshape(model.num_states, num_actions, -1)
            expected = successors[starts, actions]
            tables[remaining] = model.rewards.T[actions] + model.discount * expected
        every_row = start_states is None or len(start_states) == model.num_states
        return {
            remaining: tables[remaining] if every_row else tables[remaining][start_states]
            for remaining in range(shortest, length)
        }

    def row_dots(
        self, beliefs: np.ndarray, table_rows: np.ndarray, table: np.ndarray
    ) -> np.ndarray:
        dots = np.empty(table_rows.shape[0])
        for start in range(0, table_rows.shape[0], DOT_BLOCK_ROWS):
            block = slice(start, start + DOT_BLOCK_ROWS)
            dots[block] = np.einsum('ns,ns->n', beliefs[block], table[table_rows[block]])
        return dots

    def column_dots(
        self, beliefs: np.ndarray, table: np.ndarray, columns: np.ndarray
    ) -> np.ndarray:
        dots = np.empty(columns.shape)
        block_rows = max(1, COLUMN_BLOCK_ENTRIES // (self.model.num_states * columns.shape[1]))
        for start in range(0, columns.shape[0], block_rows):
            block = slice(start, start + block_rows)
            dots[block] = np.einsum('ns,snk->nk', beliefs[block], table[:, columns[block]])
        return dots

    def row_bytes(self, steps: int) -> float:
        return 8.0 * self.model.num_states


class SparseOperators(BeliefOperators):
    """
    Belief rows as (n, S) CSR matrices holding only their support (columns in any order).

    Value tables as canonical CSR matrices on the reachability patterns.
    """

    def __init__(self, model: PSOMDP) -> None:
        self.model = weakref.proxy(model)  # the cache must not keep its key alive
        num_states, num_actions = model.num_states, model.num_actions
        self._transitions = model.transitions
        # [T_0 | … | T_{A−1}] (S, A·S) for beliefs; the action-major (A·S, S) stack (row
        # a·S + s is P(· | s, a)) for one action per row; its state-major order for values.
        self._every_action = sp.hstack(model.transitions, format='csr')
        self._by_action = sp.vstack(model.transitions, format='csr')
        state_major = np.arange(num_actions)[None, :] * num_states + np.arange(num_states)[:, None]
        self._by_state = self._by_action[state_major.ravel()]
        self._support: Dict[int, sp.csr_matrix] = {}
        self._row_bytes: Dict[int, float] = {}

    def point_masses(self, states: np.ndarray) -> sp.csr_matrix:
        return _point_masses(np.asarray(states, dtype=np.int64), self.model.num_states)

    def belief_rows(self, distributions: np.ndarray) -> sp.csr_matrix:
        return sp.csr_matrix(np.array(distributions, dtype=np.float64, ndmin=2))

    def concatenate(self, parts: Sequence[sp.csr_matrix]) -> sp.csr_matrix:
        return sp.vstack(parts, format='csr')

    def to_array(self, beliefs: sp.csr_matrix) -> np.ndarray:
        return beliefs.toarray()

    def step_rewards(self, beliefs: sp.csr_matrix, actions: np.ndarray) -> np.ndarray:
        rows = entry_rows(beliefs)
        weights = beliefs.data * self.model.rewards[beliefs.indices, actions[rows]]
        return np.bincount(rows, weights, minlength=beliefs.shape[0])

    def step(self, beliefs: sp.csr_matrix, actions: np.ndarray) -> sp.csr_matrix:
        # Column s of row i moves to column actions[i]·S + s: one product with the
        # action-major stack then applies each row's own action.
        num_states = self.model.num_states
        actions = np.asarray(actions, dtype=np.int64)
        shifted_columns = beliefs.indices + num_states * actions[entry_rows(beliefs)]
        shifted = sp.csr_matrix(
            (beliefs.data, shifted_columns, beliefs.indptr),
            shape=(beliefs.shape[0], self.model.num_actions * num_states),
        )
        return shifted @ self._by_action

    def successor_chunk_rows(self, rows: int, width: int) -> Optional[int]:
        # A sparse product reads only the rows of the successors: chunks of rows.
        return max(1, CHUNK_ENTRIES // (self.model.num_actions * max(1, width)))

    def expand(self, beliefs: sp.csr_matrix) -> sp.csr_matrix:
        # One product per action, stacked action-major (row a·n + i), then the rows
        # reordered to i·A + a; column order within a row does not matter to any operator.
        count, num_actions = beliefs.shape[0], self.model.num_actions
        stacked = sp.vstack([beliefs @ matrix for matrix in self._transitions], format='csr')
        order = (np.arange(num_actions)[None, :] * count + np.arange(count)[:, None]).ravel()
        return stacked[order]

    def policy_values(
        self,
        beliefs: sp.csr_matrix,
        rewards: np.ndarray,
        step_discount: float,
        initial: Optional[np.ndarray] = None,
    ) -> np.ndarray:
        """
        Solve ``V = r + γ^L P V`` by BiCGSTAB, refined by fixed-point sweeps; else sparse LU.

        The solution is accepted when its residual ``‖r + γ^L P V − V‖∞`` is at most
        ``RESIDUAL_ULPS`` ulps of the largest value (the LU's own residual is about that; both
        are within the round-off the solvers' slack and error bounds allow for). Short of it,
        up to ``KRYLOV_CORRECTIONS`` times, the error is solved for from the residual (iterative
        refinement, ``(I − γ^L P) δ = residual``): one BiCGSTAB stopping at about 5e-14 of
        the values' scale leaves residuals of about 5e-10 on a 200×200 grid at γ = 0.99, κ = 8,
        a few times the bar. The LU's fill grows fast with the composed beliefs' reach: 6 to 18 s
        against 0.3 s for BiCGSTAB there. The first BiCGSTAB starts from ``initial``.
        """
        # Imported only where used: `psomdp --help` need not import scipy.sparse.linalg.
        from scipy.sparse.linalg import bicgstab, splu

        rewards = np.asarray(rewards, dtype=np.float64)
        beliefs = sp.csr_matrix(beliefs)
        system = (sp.identity(beliefs.shape[0], format='csr') - step_discount * beliefs).tocsr()
        values = np.zeros(rewards.shape[0])
        residual, start = rewards, initial
        for _ in range(1 + KRYLOV_CORRECTIONS):
            correction, _ = bicgstab(
                system,
                residual,
                x0=start,
                atol=0.0,
                maxiter=KRYLOV_ITERATIONS,
                **{_relative_tolerance_keyword(bicgstab): KRYLOV_TOLERANCE},
            )
            values, start = values + correction, None
            for _ in range(REFINEMENT_SWEEPS):
                values = rewards + step_discount * (beliefs @ values)
            residual = rewards + step_discount * (beliefs @ values) - values
            if not np.all(np.isfinite(values)):
                break
            scale = float(np.max(np.abs(values), initial=0.0)) + 1.0
            if np.max(np.abs(residual), initial=0.0) <= (
                RESIDUAL_ULPS * np.finfo(np.float64).eps * scale
            ):
                return values
        return splu(system.tocsc()).solve(rewards)

    @cached_property
    def _one_step(self) -> sp.csr_matrix:
        """Return the (S, S) pattern of one step under any action (built on first use)."""
        return _pattern(sum(self.model.transitions))

    def reachable(self, steps: int) -> sp.csr_matrix:
        """Return the (S, S) pattern of where each state can be after exactly ``steps`` steps."""
        if steps not in self._support:
            self._support[steps] = (
                _point_masses(np.arange(self.model.num_states), self.model.num_states)
                if steps == 0
                else _pattern(self.reachable(steps - 1) @ self._one_step)
            )
        return self._support[steps]

    def reachable_maxima(self, values: np.ndarray, steps: int) -> np.ndarray:
        """
        Return the maxima of :meth:`BeliefOperators.reachable_maxima`, one step at a time.

        One step at a time: where s can be after m steps is where its successors can be after
        m − 1, so the maxima after m steps are the largest of the successors' after m − 1
        (every state has a successor). That is ``steps`` gathers of the one-step pattern,
        never the pattern of ``steps`` steps (on a 200×200 grid at 8 steps, 0.015 s against
        0.74 s).
        """
        pattern = self._one_step
        maxima = np.array(values, dtype=np.float64)
        for _ in range(steps):
            maxima = np.maximum.reduceat(maxima[pattern.indices], pattern.indptr[:-1])
        return maxima

    def prepare_suffix_value_tables(self, length: int, shortest: int, tabulated: int) -> None:
        first_built = _first_built_suffix_length(shortest, tabulated)
        if length > first_built:
            self.reachable(length - first_built)

    def suffix_value_tables(
        self,
        plans: np.ndarray,
        completions: List[np.ndarray],
        start_states: Optional[np.ndarray] = None,
        shortest: int = 1,
    ) -> Dict[int, sp.csr_matrix]:
        model = self.model
        if start_states is not None:
            plans = plans[start_states]
        length, num_states, num_actions = plans.shape[1], model.num_states, model.num_actions
        codes = encode_sequences(plans, num_actions)
        stacked = self._by_action
        tables = {}
        # Tables shorter than the completions are gathered from them; a longer one needs the
        # one before it.
        first_built = _first_built_suffix_length(shortest, len(completions) - 1)
        for remaining in range(first_built, length):
            pattern = self.reachable(length - remaining)
            if start_states is not None:
                pattern = pattern[start_states]
            starts, columns = entry_rows(pattern), pattern.indices
            if remaining < len(completions):
                values = completions[remaining][columns, codes[starts] % num_actions**remaining]
            else:
                # value(s, s') = R(s', a) + γ Σ_{s2} T_a(s', s2) · previous(s, s2), a the
                # plan's action κ − remaining of s; every s2 lies on the previous pattern.
                actions = plans[starts, length - remaining]
                stacked_rows = actions * num_states + columns
                first = stacked.indptr[stacked_rows]
                counts = stacked.indptr[stacked_rows + 1] - first
                entries = _concatenated_ranges(first, counts)
                owners = np.repeat(np.arange(stacked_rows.shape[0]), counts)
                previous = _gather(tables[remaining - 1], starts[owners], stacked.indices[entries])
                weights = stacked.data[entries] * previous
                expected = np.bincount(owners, weights, minlength=stacked_rows.shape[0])
                values = model.rewards[columns, actions] + model.discount * expected
            stored = (values, pattern.indices, pattern.indptr)
            tables[remaining] = sp.csr_matrix(stored, shape=pattern.shape)
        return {remaining: tables[remaining] for remaining in range(shortest, length)}

    def row_dots(
        self, beliefs: sp.csr_matrix, table_rows: np.ndarray, table: sp.csr_matrix
    ) -> np.ndarray:
        return np.asarray(beliefs.multiply(table[table_rows]).sum(axis=1)).ravel()

    def column_dots(
        self, beliefs: sp.csr_matrix, table: np.ndarray, columns: np.ndarray
    ) -> np.ndarray:
        rows = entry_rows(beliefs)
        gathered = table[beliefs.indices[:, None], columns[rows]]
        gathered *= beliefs.data[:, None]
        dots = np.empty(columns.shape)
        for column in range(columns.shape[1]):
            dots[:, column] = np.bincount(rows, gathered[:, column], minlength=columns.shape[0])
        return dots

    def row_bytes(self, steps: int) -> float:
        if steps not in self._row_bytes:
            self._row_bytes[steps] = 12.0 * self._average_support(steps) + 8.0
        return self._row_bytes[steps]

    def _average_support(self, steps: int) -> float:
        """
        Return the mean number of states reachable in ``steps`` steps from a check-in.

        The mean is over up to :data:`SUPPORT_SAMPLE` evenly spaced start states; it estimates
        a belief row's support (:meth:`row_bytes`).
        """
        num_states = self.model.num_states
        starts = np.unique(np.linspace(0, num_states - 1, SUPPORT_SAMPLE).astype(np.int64))
        reach = _point_masses(starts, num_states)
        for _ in range(steps):
            reach = _pattern(reach @ self._one_step)
        return reach.nnz / starts.shape[0]


@lru_cache(maxsize=None)
def _relative_tolerance_keyword(krylov_solver: Callable) -> str:
    """
    Return the keyword of a SciPy Krylov solver's relative tolerance: ``rtol``, else ``tol``.

    ``rtol`` came with SciPy 1.12; Ubuntu 24.04, the platform of ROS 2 Jazzy, ships 1.11, where
    the solve raised TypeError (unexpected keyword argument 'rtol').
    """
    return 'rtol' if 'rtol' in inspect.signature(krylov_solver).parameters else 'tol'


def consecutive_bounds(states: Optional[slice], num_states: int) -> Tuple[int, int]:
    """
    Return the first and past-the-last state of ``states``, a slice of consecutive states.

    None is every state. ValueError for a stepped slice.
    """
    if states is None:
        return 0, num_states
    if states.step not in (None, 1):
        raise ValueError(f'states must be a slice of consecutive states, got {states!r}')
    start, stop, _ = states.indices(num_states)
    return start, max(start, stop)


def _state_rows(
    matrix: ValueTable, states: Optional[slice], num_states: int, rows_per_state: int = 1
) -> Tuple[ValueTable, int]:
    """
    Return the rows of ``matrix`` (``rows_per_state`` per state) of ``states``, and their count.

    A slice of every state (or None) is the whole matrix. The rows of a CSR matrix are a view
    of its entries, not a copy (scipy's slice copies them: building the check-in bounds of
    half a 200×200 map at κ = 8 spent 0.08 s of 0.5 s there).
    """
    start, stop = consecutive_bounds(states, num_states)
    if stop - start == num_states:
        return matrix, num_states
    first, last = start * rows_per_state, stop * rows_per_state
    if not sp.isspmatrix_csr(matrix):
        return matrix[first:last], stop - start
    entries = slice(matrix.indptr[first], matrix.indptr[last])
    pointers = matrix.indptr[first: last + 1] - entries.start
    window = sp.csr_matrix(
        (matrix.data[entries], matrix.indices[entries], pointers),
        shape=(last - first, matrix.shape[1]),
        copy=False,
    )
    return window, stop - start


def _first_built_suffix_length(shortest: int, tabulated: int) -> int:
    """
    Return the shortest suffix whose table :meth:`SparseOperators.suffix_value_tables` builds.

    Tables from ``shortest`` up are returned; one longer than the ``tabulated`` ≥ 1 completion
    tables is built from the one before it, so the first built is at most ``tabulated`` long.
    """
    return max(1, min(shortest, tabulated))


def _point_masses(states: np.ndarray, num_states: int) -> sp.csr_matrix:
    count = states.shape[0]
    return sp.csr_matrix((np.ones(count), states, np.arange(count + 1)), shape=(count, num_states))


def _pattern(matrix: sp.spmatrix) -> sp.csr_matrix:
    """Return the nonzero pattern of ``matrix`` as a canonical CSR matrix of ones."""
    matrix = sp.csr_matrix(matrix)
    matrix.sum_duplicates()  # sorted column indices, no duplicates
    return sp.csr_matrix((np.ones(matrix.nnz), matrix.indices, matrix.indptr), shape=matrix.shape)


def entry_rows(matrix: sp.csr_matrix) -> np.ndarray:
    """Return the row of each stored entry of a CSR matrix."""
    return np.repeat(np.arange(matrix.shape[0]), np.diff(matrix.indptr))


def _concatenated_ranges(starts: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Return ``concatenate([arange(b, b + c) for b, c in zip(starts, counts)])``, vectorised."""
    offsets = np.cumsum(counts) - counts
    return np.repeat(starts - offsets, counts) + np.arange(int(counts.sum()))


def _gather(table: sp.csr_matrix, rows: np.ndarray, columns: np.ndarray) -> np.ndarray:
    """Return ``table[rows[k], columns[k]]`` of a canonical CSR matrix, 0 where none is stored."""
    stored = entry_rows(table).astype(np.int64) * table.shape[1] + table.indices
    wanted = rows.astype(np.int64) * table.shape[1] + columns
    if stored.shape[0] == 0:
        return np.zeros(wanted.shape[0])
    positions = np.minimum(np.searchsorted(stored, wanted), stored.shape[0] - 1)
    return np.where(stored[positions] == wanted, table.data[positions], 0.0)
