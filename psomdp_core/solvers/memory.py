"""How much memory a solve may use, and the check that refuses one that would not fit."""

from __future__ import annotations

import os
from pathlib import Path

MEMINFO = Path('/proc/meminfo')
UNCHECKED_BYTES = 256 * 2**20
"""Estimates up to this size are not checked (reading the kernel's figures costs as much as a
small solve)."""


def physical_memory_bytes() -> int:
    """Return the machine's physical memory in bytes."""
    return os.sysconf('SC_PAGE_SIZE') * os.sysconf('SC_PHYS_PAGES')


def available_memory_bytes() -> int:
    """
    Return the bytes a new allocation can get without swapping.

    That is ``MemAvailable`` of /proc/meminfo where the kernel reports it, else the physical
    memory.
    """
    try:
        for line in MEMINFO.read_text().splitlines():
            if line.startswith('MemAvailable:'):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return physical_memory_bytes()


class MemoryRefusalError(ValueError):
    """Raised before any work when a solve's memory estimate exceeds the available memory."""


def check_memory(needed_bytes: float, what: str) -> None:
    """
    Raise MemoryRefusalError unless ``needed_bytes`` fits in the available memory.

    The error is one line naming the estimate and the limit. Up to :data:`UNCHECKED_BYTES`, the
    check always passes.
    """
    if needed_bytes <= UNCHECKED_BYTES:
        return
    available = available_memory_bytes()
    if needed_bytes > available:
        raise MemoryRefusalError(
            f'{what} needs about {needed_bytes / 2**30:.1f} GiB, more than the '
            f'{available / 2**30:.1f} GiB of memory available on this machine'
        )
