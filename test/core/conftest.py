"""
Make the shared helpers of ``test/core`` importable.

The reference solvers, example models and strategies.

The test files mirror ``psomdp_core``'s sub-packages (``test/core/solvers/`` for
``psomdp_core/solvers/``, …); the helpers beside this file serve them all.
"""

from __future__ import annotations

from pathlib import Path
import sys

CORE_TESTS = str(Path(__file__).resolve().parent)
if CORE_TESTS not in sys.path:
    sys.path.insert(0, CORE_TESTS)
