"""
How much memory a prefix search needs at least.

Branch and bound checks the estimate with :func:`~psomdp_core.solvers.memory.check_memory`.
"""

from __future__ import annotations

from psomdp_core.model import PSOMDP
from psomdp_core.solvers.operators import belief_operators
from psomdp_core.solvers.prefix_search import ENUMERATION_LIMIT


def estimated_search_bytes(model: PSOMDP, lookahead: int, length: int) -> float:
    """
    Return the bytes a search over sequences of ``length`` actions needs at least.

    ``length`` is κ, or a gap of a pass schedule. The estimate counts the (S, A^m) completion
    tables for m ≤ ``lookahead`` (twice, while they are built), the ``length − 1``
    suffix-value tables on the belief supports, one level of one row per state and action in
    three copies (expanded, scored, kept), and the Q-values of the completions scored at once.
    """
    row_bytes = belief_operators(model).row_bytes(length)
    return search_bytes(model.num_states, model.num_actions, lookahead, length, row_bytes)


def search_bytes(
    num_states: int, num_actions: int, lookahead: int, length: int, row_bytes: float
) -> float:
    """
    Return :func:`estimated_search_bytes` for a model of these sizes and belief row size.

    ``row_bytes`` is the size of one belief row in bytes.

    With ``row_bytes`` 0 it is the least any model of these sizes needs.
    """
    tables = 2 * 8.0 * num_states * sum(num_actions**steps for steps in range(lookahead + 1))
    suffix_tables = (length - 1) * num_states * row_bytes * 4.0 / 3.0
    level = 3 * num_states * num_actions * row_bytes
    enumeration = 8.0 * min(ENUMERATION_LIMIT, num_states * num_actions**length)
    return tables + suffix_tables + level + enumeration
