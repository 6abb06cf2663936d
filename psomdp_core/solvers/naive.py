"""The naive solver: the composite-action MDP of Definition 4, solved directly."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Optional

from psomdp_core.model import PSOMDP
from psomdp_core.progress import ProgressCallback
from psomdp_core.solution import Solution
from psomdp_core.solvers.sequence_mdp import (
    sequence_family,
    SequenceMDPSettings,
    solve_sequence_families,
)


@dataclass(frozen=True)
class NaiveSolver(SequenceMDPSettings):
    """
    Solve Eqs. (4) and (5) over all |A|^κ sequences (Section II, Definition 4).

    With a pass schedule, phase i maximises over all |A|^{g_i} sequences against the values
    of phase i + 1 (:mod:`psomdp_core.solvers.iteration`). The settings are those of
    :class:`~psomdp_core.solvers.sequence_mdp.SequenceMDPSettings`: policy iteration (exact;
    the default) or value iteration, the tolerance, whether to keep every Q-value, and the
    warm-start sweeps. Backups are maximised in chunks (of states, or of first actions), so
    ``T^κ`` is never stored and peak memory is at most about ``3·|S|·|A|^(κ−1)`` floats
    (0.6·|S|·|A|^κ, measured on the 6×11 map at κ = 8, 9; 1.3·|S|·|A|^(κ−1) on a 100×100 grid
    at κ = 6).
    """

    def solve(self, model: PSOMDP, progress: Optional[ProgressCallback] = None) -> Solution:
        """
        Solve ``model``; ``progress`` gets a report per policy-iteration round.

        Before any work it raises MemoryRefusalError (a ValueError) if the solve would not fit
        in the available memory, and ValueError if the sequences do not fit in 64-bit codes.
        """
        families = [sequence_family(model, gap) for gap in model.schedule]
        return solve_sequence_families(self, families, f'naive {self.algorithm}', progress)
