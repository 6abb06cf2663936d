"""Lower bounds from restricted action sets (Section IV)."""

from __future__ import annotations

from typing import Sequence

from psomdp_core.model import PSOMDP
from psomdp_core.solution import LOWER_BOUND_NAME, Solution
from psomdp_core.solvers.sequence_mdp import (
    sequence_family,
    SequenceMDPSettings,
    solve_sequence_families,
)
from psomdp_core.validation import validated_actions, validated_count


def restricted_suffix_lower_bound(
    model: PSOMDP, suffix: Sequence[int], settings: SequenceMDPSettings = SequenceMDPSettings()
) -> Solution:
    """
    Solve the PSO-MDP restricted to sequences ending in ``suffix`` (Eq. (20) [lowerbound:qvalue]).

    Only the prefix of length τ = κ − |suffix| is free. Its values are feasible, hence
    ``≤ U*`` (Lemma 7 [lemma:lb:states], Eq. (22)), and its Q-values bound the Q-values of
    every sequence sharing the prefix from below (Theorem 6 [thm:lb:ext]). ``settings`` say
    how the restricted process is solved. A suffix of κ or more actions, or with an action
    outside [0, A), raises ValueError.
    """
    suffix = validated_actions(suffix, model.num_actions, 'suffix')
    if len(suffix) >= model.kappa:
        raise ValueError(
            f'suffix must be shorter than kappa {model.kappa}, got {len(suffix)} actions'
        )
    family = sequence_family(model, model.kappa - len(suffix), suffix)
    return solve_sequence_families(settings, [family], f'{LOWER_BOUND_NAME} suffix={suffix}')


def dilatory_lower_bound(
    model: PSOMDP, tau: int, settings: SequenceMDPSettings = SequenceMDPSettings()
) -> Solution:
    """
    Solve the dilatory process (Section IV-A): τ planned actions, then no-ops until the check-in.

    It is the restricted-suffix bound with the suffix of κ − τ no-ops. ValueError is raised if
    the model has no no-op action or τ is not an integer in 1..κ.
    """
    if model.noop is None:
        raise ValueError('the dilatory lower bound needs a no-op action (the model has none)')
    if validated_count('tau', tau) > model.kappa:
        raise ValueError(
            f'tau must be an integer in 1..{model.kappa} for kappa {model.kappa}, got {tau}'
        )
    return restricted_suffix_lower_bound(model, (model.noop,) * (model.kappa - tau), settings)
