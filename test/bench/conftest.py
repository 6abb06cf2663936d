"""
Make the repository root importable, so ``bench/`` is tested here.

The benchmark's pure parts (``bench/``) need numpy, scipy and PyYAML alone.
"""

from __future__ import annotations

import sys

from common import REPO_ROOT

if str(REPO_ROOT) not in sys.path:
    sys.path.insert(0, str(REPO_ROOT))
