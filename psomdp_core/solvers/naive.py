"""The naive solver: the composite-action MDP of Definition 4, solved directly."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from psomdp_core.model import PSOMDP
from psomdp_core.progress import ProgressCallback
from psomdp_core.solution import Solution
from psomdp_core.solvers.sequence_mdp import sequence_family, solve_sequence_family
from psomdp_core.validation import validated_count, validated_tolerance

ALGORITHMS = ('policy_iteration', 'value_iteration')


@dataclass(frozen=True)
class NaiveSolver:
    """
    Solve Eqs. (4) and (5) over all |A|^κ sequences (Section II, Definition 4).

    ``algorithm`` is Howard's policy iteration (exact; the default) or value iteration.
    Backups stream over the first action, so ``T^κ`` is never stored and peak memory is
    about ``3·|S|·|A|^(κ−1)`` floats (0.6·|S|·|A|^κ, measured on the 6×11 map at κ = 8, 9).
    ``keep_q_values`` returns the final Q-value of every
    (state, sequence) pair in ``Solution.kept`` (|S|·|A|^κ rows); otherwise only each
    state's chosen sequence is kept. ``warm_start_sweeps`` value-iteration sweeps from 0
    choose the first policy of policy iteration (cheap where a sweep is, e.g. |A| actions).
    """

    tolerance: float = 1e-9
    algorithm: str = 'policy_iteration'
    keep_q_values: bool = False
    warm_start_sweeps: int = 0

    def __post_init__(self) -> None:
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f'algorithm must be one of {ALGORITHMS}, got {self.algorithm!r}')
        validated_tolerance(self.tolerance)
        validated_count('warm_start_sweeps', self.warm_start_sweeps, minimum=0)

    def solve(self, model: PSOMDP, progress: Optional[ProgressCallback] = None) -> Solution:
        """Solve ``model``; ``progress`` gets a report per policy-iteration round."""
        family = sequence_family(model, model.kappa)
        return solve_sequence_family(self, family, f'naive {self.algorithm}', progress)
