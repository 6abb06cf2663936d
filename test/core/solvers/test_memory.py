"""The memory check every solver runs before it starts."""

from __future__ import annotations

from psomdp_core.solvers.memory import (
    available_memory_bytes,
    check_memory,
    MemoryRefusalError,
    physical_memory_bytes,
    UNCHECKED_BYTES,
)
import pytest


def test_available_memory_is_positive_and_at_most_physical():
    assert 0 < available_memory_bytes() <= physical_memory_bytes()


def test_a_solve_that_fits_passes():
    check_memory(UNCHECKED_BYTES + 1, 'a small solve')
    check_memory(available_memory_bytes() // 2, 'half the machine')


def test_a_solve_beyond_the_available_memory_is_one_line_naming_estimate_and_limit():
    needed = 4 * physical_memory_bytes()
    with pytest.raises(MemoryRefusalError) as refused:
        check_memory(needed, 'this solve')
    message = str(refused.value)
    assert '\n' not in message
    assert message.startswith(f'this solve needs about {needed / 2**30:.1f} GiB, more than the ')
    assert message.endswith('GiB of memory available on this machine')
