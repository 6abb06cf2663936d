"""
The plans of every (phase, state) with their compositions, as branch and bound iterates on them.

The compositions ``T^{g_i}`` and ``R^{g_i,γ}`` of each phase's plans (Definitions 2–3) are
kept beside the plans, so that evaluating is one linear solve and switching recomposes only
the plans that switched.
"""

from __future__ import annotations

from typing import List, Optional

import numpy as np

from psomdp_core.model import PSOMDP
from psomdp_core.solvers.composition import compose_rows
from psomdp_core.solvers.iteration import Improvement
from psomdp_core.solvers.operators import belief_operators, Beliefs


class ComposedPlans:
    """
    Each phase's current plans (S, g_i) with their compositions ``T^{g_i}`` and ``R^{g_i,γ}``.

    Branch and bound's policy iteration evaluates them (the cyclic chain over (phase,
    state)) and switches them in place; the seeding builds the first ones.
    """

    def __init__(self, model: PSOMDP, plans: List[np.ndarray]) -> None:
        self.model = model
        self.plans = plans
        states = np.arange(model.num_states)
        compositions = [compose_rows(model, states, phase_plans) for phase_plans in plans]
        self.beliefs = [beliefs for beliefs, _ in compositions]
        self.rewards = [rewards for _, rewards in compositions]
        self.step_discounts = [model.discount**gap for gap in model.schedule]
        self.values: Optional[np.ndarray] = None

    def evaluate(self) -> np.ndarray:
        """
        Return the exact values (m, S) of the current plans.

        The solve starts from the values of the last evaluation (plans switch in few states
        from one round to the next).
        """
        self.values = belief_operators(self.model).cyclic_policy_values(
            self.beliefs, self.rewards, self.step_discounts, self.values
        )
        return self.values

    def switch(self, improving: np.ndarray, improvement: Improvement) -> None:
        """Switch to ``improvement``'s plans where ``improving`` (m, S) is True."""
        for phase, switching in enumerate(improving):
            if switching.any():
                self.beliefs[phase] = _switched(
                    self.model,
                    self.plans[phase],
                    self.beliefs[phase],
                    self.rewards[phase],
                    switching,
                    improvement.best_choices[phase],
                )


def _switched(
    model: PSOMDP,
    plans: np.ndarray,
    beliefs: Beliefs,
    rewards: np.ndarray,
    switching: np.ndarray,
    new_plans: np.ndarray,
) -> Beliefs:
    """
    Switch ``plans`` to ``new_plans`` where ``switching``, and return the updated beliefs.

    ``rewards`` become the switched plans' ``R^{L,γ}`` (``plans`` and ``rewards`` change in
    place). In the returned rows, the beliefs ``T^L`` of the switched plans replace theirs,
    and the others are kept.
    """
    states = np.flatnonzero(switching)
    plans[states] = new_plans[states]
    new_beliefs, rewards[states] = compose_rows(model, states, plans[states])
    return belief_operators(model).replaced(beliefs, states, new_beliefs)
