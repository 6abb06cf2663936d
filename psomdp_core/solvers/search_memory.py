"""
How much memory a prefix search needs at least.

Branch and bound checks the estimate with :func:`~psomdp_core.solvers.memory.check_memory`.
"""

from __future__ import annotations

from psomdp_core.model import PSOMDP
from psomdp_core.solvers.operators import belief_operators
from psomdp_core.solvers.prefix_search import ENUMERATION_LIMIT


def estimated_search_bytes(model: PSOMDP, lookahead: int) -> float:
    """
    Memory a search needs at least.

    The (S, A^m) completion tables for m ≤ ``lookahead`` (twice, while they are built), the κ −
    1 suffix-value tables on the belief supports, and one level of one row per state and
    action, three copies (expanded, scored, kept), and the Q-values of the completions scored
    at once.
    """
    row_bytes = belief_operators(model).row_bytes(model.kappa)
    return search_bytes(model.num_states, model.num_actions, model.kappa, lookahead, row_bytes)


def search_bytes(
    num_states: int, num_actions: int, kappa: int, lookahead: int, row_bytes: float
) -> float:
    """
    :func:`estimated_search_bytes` of a model of these sizes whose belief rows take ``row_bytes``.

    With ``row_bytes`` 0, the least any model of these sizes needs.
    """
    tables = 2 * 8.0 * num_states * sum(num_actions**length for length in range(lookahead + 1))
    suffix_tables = (kappa - 1) * num_states * row_bytes * 4.0 / 3.0
    level = 3 * num_states * num_actions * row_bytes
    enumeration = 8.0 * min(ENUMERATION_LIMIT, num_states * num_actions**kappa)
    return tables + suffix_tables + level + enumeration
