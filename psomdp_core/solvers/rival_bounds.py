"""
Which start states an improvement step must search again: bounds carried between rounds.

After a search with terminal values V, each state s knows an upper bound ``rival(s)`` on the
backup ``Q_V(s, a)`` of every sequence a but the plan it plays next (the search's pruned
upper bounds and its second-best scores). When V becomes V', every backup moves by
``γ^L Σ T^L(s', a, s) (V' − V)(s')``, at most ``γ^L`` times the largest change of V over the
states reachable from s in L steps, so ``rival(s) + γ^L max_{reach} (V' − V)`` bounds them
under V'. Where that is no more than the plan's own value V'(s) plus the slack, no sequence
can beat the plan by more than the slack: s keeps its plan without a search, its backup is
its value, and the step's shortfall (the slack) still covers every state — the certificate is
that of a search over every state. The bound is carried on for the states not searched.
"""

from __future__ import annotations

from typing import Optional

import numpy as np

from psomdp_core.model import PSOMDP
from psomdp_core.solvers.iteration import round_off
from psomdp_core.solvers.operators import belief_operators
from psomdp_core.solvers.prefix_search import PrefixSearchResult
from psomdp_core.solvers.sequences import encode_sequences


class RivalBounds:
    """
    The rival bounds of one phase's plans of ``length`` actions, from round to round.

    :meth:`states_to_search` says which states the next search must visit and
    :meth:`record` keeps what it found.
    """

    def __init__(self, model: PSOMDP, length: int) -> None:
        self.model = model
        self.length = length
        self.terminal_values: Optional[np.ndarray] = None
        self.best_codes = np.zeros(model.num_states, dtype=np.int64)
        self.best_rivals = np.full(model.num_states, np.inf)
        self.plan_rivals = np.full(model.num_states, np.inf)

    def states_to_search(
        self, plan_codes: np.ndarray, values: np.ndarray, terminal_values: np.ndarray, slack: float
    ) -> tuple:
        """
        Return the states to search and every state's rival bound under ``terminal_values``.

        ``plan_codes`` are the plans now played, ``values`` their values. Every state is searched
        the first time.
        """
        if self.terminal_values is None:
            return np.arange(self.model.num_states), self.best_rivals.copy()
        change = terminal_values - self.terminal_values
        largest = belief_operators(self.model).reachable_maxima(change, self.length)
        rivals = np.where(plan_codes == self.best_codes, self.best_rivals, self.plan_rivals)
        rivals = rivals + self.model.discount**self.length * largest + round_off(terminal_values)
        return np.flatnonzero(rivals > values + slack), rivals

    def record(
        self,
        terminal_values: np.ndarray,
        plan_codes: np.ndarray,
        rivals: np.ndarray,
        result: PrefixSearchResult,
    ) -> None:
        """Keep a search's findings; the states it did not visit keep ``rivals``."""
        self.terminal_values = np.array(terminal_values, dtype=np.float64)
        self.best_codes = plan_codes.copy()
        best_codes = encode_sequences(result.best_plans, self.model.num_actions)
        self.best_codes[result.states] = best_codes
        self.best_rivals, self.plan_rivals = rivals.copy(), rivals.copy()
        self.best_rivals[result.states] = result.best_rivals
        self.plan_rivals[result.states] = result.plan_rivals
