"""Check-in bounds: argument checks (their values are tested through the solvers)."""

from __future__ import annotations

import numpy as np
from psomdp_core.model import PSOMDP
from psomdp_core.solvers.tail_bounds import tail_upper_bounds
import pytest
import scipy.sparse as sp


def test_tail_bounds_refuse_a_wrong_number_of_exact_rows():
    swap = np.array([[0.0, 1.0], [1.0, 0.0]])
    transitions = [sp.csr_matrix(swap), sp.identity(2, format='csr')]
    model = PSOMDP(transitions, np.zeros((2, 2)), kappa=2, discount=0.9)
    with pytest.raises(ValueError, match='exact must hold min'):
        tail_upper_bounds(model, np.zeros(2), horizon=3, lookahead=2, exact=[np.zeros(2)])
