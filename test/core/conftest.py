"""
Make the shared helpers of ``test/core`` importable.

The reference solvers, example models and strategies.

The test files mirror ``psomdp_core``'s sub-packages (``test/core/solvers/`` for
``psomdp_core/solvers/``, …); the helpers beside this file serve them all.
"""

from __future__ import annotations

from pathlib import Path
import sys

import pytest

CORE_TESTS = str(Path(__file__).resolve().parent)
if CORE_TESTS not in sys.path:
    sys.path.insert(0, CORE_TESTS)


class LocalDaskCluster:
    """A Dask cluster of two single-threaded worker processes on this machine."""

    def __init__(self, cluster) -> None:
        self.cluster = cluster
        self.address = cluster.scheduler_address

    def finished_tasks(self, function_name: str) -> int:
        """Return how many tasks calling ``function_name`` its scheduler has finished."""
        prefix = self.cluster.scheduler.task_prefixes.get(function_name)
        return 0 if prefix is None else prefix.state_counts['memory']


@pytest.fixture
def local_dask_cluster():
    """
    Yield a :class:`LocalDaskCluster`, closed after the test.

    Closed, its threads are gone (they would keep later solves from forking). The test is
    skipped where Dask, the cluster extra, is not installed.
    """
    distributed = pytest.importorskip('distributed')
    with distributed.LocalCluster(
        n_workers=2, threads_per_worker=1, processes=True, dashboard_address=None
    ) as cluster:
        yield LocalDaskCluster(cluster)
