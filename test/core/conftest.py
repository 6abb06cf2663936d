"""
Make the shared helpers of ``test/core`` importable.

The reference solvers, example models and strategies.

The test files mirror ``psomdp_core``'s sub-packages (``test/core/solvers/`` for
``psomdp_core/solvers/``, …); the helpers beside this file serve them all.
"""

from __future__ import annotations

from pathlib import Path
import subprocess
import sys

import pytest

CORE_TESTS = str(Path(__file__).resolve().parent)
if CORE_TESTS not in sys.path:
    sys.path.insert(0, CORE_TESTS)


class LocalDaskCluster:
    """
    A Dask cluster on this machine, started as a real one is: ``dask scheduler``, ``dask worker``.

    Its scheduler and its two single-threaded worker processes are processes of their own, so
    the test process keeps no Dask thread (a ``LocalCluster`` would leave one behind, and a
    process with other threads does not fork the solvers' workers).
    """

    WORKERS = 2
    START_SECONDS = 60

    def __init__(self, directory: Path) -> None:
        scheduler_file = directory / 'scheduler.json'
        dask = [sys.executable, '-m', 'dask']
        quiet = {'stdout': subprocess.DEVNULL, 'stderr': subprocess.DEVNULL}
        self.processes = [
            subprocess.Popen(
                [*dask, 'scheduler', '--host', '127.0.0.1', '--port', '0', '--no-dashboard',
                 '--scheduler-file', str(scheduler_file)],
                **quiet,
            ),
            subprocess.Popen(
                [*dask, 'worker', '--scheduler-file', str(scheduler_file), '--host', '127.0.0.1',
                 '--nworkers', str(self.WORKERS), '--nthreads', '1', '--no-dashboard',
                 '--local-directory', str(directory)],
                **quiet,
            ),
        ]
        from distributed import Client

        try:
            with Client(scheduler_file=str(scheduler_file), timeout=self.START_SECONDS) as client:
                client.wait_for_workers(self.WORKERS, timeout=self.START_SECONDS)
                self.address = client.scheduler.address
        except BaseException:
            self.close()
            raise

    def finished_tasks(self, function_name: str) -> int:
        """Return how many tasks calling ``function_name`` the scheduler has finished."""
        from distributed import Client

        def finished(dask_scheduler) -> int:
            prefix = dask_scheduler.task_prefixes.get(function_name)
            return 0 if prefix is None else prefix.state_counts['memory']

        with Client(self.address) as client:
            return client.run_on_scheduler(finished)

    def close(self) -> None:
        """End the worker processes, then the scheduler."""
        for process in reversed(self.processes):
            process.terminate()
            try:
                process.wait(timeout=self.START_SECONDS)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


@pytest.fixture(scope='session')
def local_dask_cluster(tmp_path_factory):
    """
    Yield a :class:`LocalDaskCluster` for the session's tests, and end it after them.

    The tests are skipped where Dask, the cluster extra, is not installed.
    """
    pytest.importorskip('distributed')
    cluster = LocalDaskCluster(tmp_path_factory.mktemp('dask'))
    try:
        yield cluster
    finally:
        cluster.close()
