"""Branch and bound's search split over worker processes and a Dask cluster: bit for bit."""

from __future__ import annotations

from importlib import metadata
import sys

from common import REPO_ROOT
from example_models import write_random_grid_map
import numpy as np
from psomdp_core import BranchAndBoundSolver, solve
from psomdp_core.maps.gridworld import load_map
from psomdp_core.progress import LEVEL
from psomdp_core.solvers import parallel_search
from psomdp_core.solvers.forked_workers import can_fork
from psomdp_core.solvers.parallel_search import (
    ClusterError,
    MIN_BLOCK_STATES,
    MissingClusterExtraError,
)
from psomdp_core.solvers.prefix_search import SearchTables
import pytest


@pytest.fixture(scope='module')
def grid_model(tmp_path_factory):
    path = tmp_path_factory.mktemp('grid') / 'grid.yaml'
    return load_map(write_random_grid_map(path, 15, seed=4, kappa=5)).model


def assert_same_solution(first, second) -> None:
    """Values, plans, kept rows and certificates equal bit for bit."""
    np.testing.assert_array_equal(first.values, second.values)
    np.testing.assert_array_equal(first.plans, second.plans)
    for name in ('states', 'codes', 'q_values'):
        np.testing.assert_array_equal(getattr(first.kept, name), getattr(second.kept, name))
    assert first.error_bound == second.error_bound
    assert first.iterations == second.iterations


def test_blocks_are_cut_evenly_the_last_ones_in_halves_and_cover_the_states():
    least = MIN_BLOCK_STATES
    halves = parallel_search.HALF_BLOCKS_PER_WORKER * 2
    whole = parallel_search.BLOCKS_PER_WORKER * 2 - halves // 2
    states = np.arange(2 * parallel_search.BLOCKS_PER_WORKER * 2 * least + 7)
    blocks = parallel_search.state_blocks(states, 2)
    sizes = [block.shape[0] for block in blocks]
    assert len(blocks) == whole + halves
    assert all(2 * least <= size <= 2 * least + 2 for size in sizes[:whole])
    assert all(least <= size <= least + 1 for size in sizes[whole:])
    np.testing.assert_array_equal(np.concatenate(blocks), states)
    # Fewer states: fewer runs, the last ones blocks of their own, the first alone when the
    # runs before the halves are odd in number; none under the minimum.
    for runs in (11, 12):
        few = [block.shape[0] for block in parallel_search.state_blocks(states[: runs * least], 2)]
        joined = runs - halves
        assert few == [least] * (joined % 2) + [2 * least] * (joined // 2) + [least] * halves
    # One worker searches whole blocks one after the other.
    for count in (3 * least, 5 * least + 3, states.shape[0]):
        alone = [block.shape[0] for block in parallel_search.state_blocks(states[:count], 1)]
        expected = min(parallel_search.BLOCKS_PER_WORKER, count // least)
        assert len(alone) == expected and max(alone) - min(alone) <= 1 and sum(alone) == count
    assert len(parallel_search.state_blocks(states[:100], 4)) == 1
    assert [block.shape[0] for block in parallel_search.state_blocks(states[:0], 4)] == [0]


@pytest.mark.parametrize('workers', [2, 3])
def test_worker_processes_give_the_single_process_solution(grid_model, workers):
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(parallel_search, 'MIN_BLOCK_STATES', 16)
        assert len(parallel_search.state_blocks(np.arange(grid_model.num_states), workers)) > 1
        single = solve(BranchAndBoundSolver(workers=1), grid_model)
        split = solve(BranchAndBoundSolver(workers=workers), grid_model)
    assert_same_solution(single, split)


def test_forked_workers_report_every_blocks_levels_added_up(grid_model):
    """Blocks searched elsewhere: each level once per search, after it, as the blocks' sum."""
    assert can_fork(), 'a process with other threads searches in-process'
    reports = []
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(parallel_search, 'MIN_BLOCK_STATES', 16)
        solution = solve(BranchAndBoundSolver(workers=2), grid_model, progress=reports.append)
    levels = [report for report in reports if report.stage == LEVEL]
    split = [report for report in levels if report.blocks > 1]
    assert split and all(report.block is None for report in split)
    # A search of one block (few states to search again) runs in this process, live.
    assert all(report.block == 1 for report in levels if report.blocks == 1)
    last = [report for report in levels if report.round == solution.iterations]
    assert [(report.prefix_length, report.survivors) for report in last] == [
        (level.prefix_length, level.survivors) for level in solution.levels[:-1]
    ]
    assert 'blocks on workers, the longest' in split[0].describe()


def test_a_local_dask_cluster_gives_the_single_process_solution(grid_model, local_dask_cluster):
    searched = local_dask_cluster.finished_tasks('search_block')
    reports = []
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(parallel_search, 'MIN_BLOCK_STATES', 16)
        on_cluster = solve(
            BranchAndBoundSolver(cluster=local_dask_cluster.address),
            grid_model,
            progress=reports.append,
        )
    assert local_dask_cluster.finished_tasks('search_block') > searched + 2
    assert_same_solution(solve(BranchAndBoundSolver(workers=1), grid_model), on_cluster)
    levels = [report for report in reports if report.stage == LEVEL]
    assert levels and all(report.block is None for report in levels)


def test_a_cluster_whose_scheduler_ends_under_the_search_raises_one_error(grid_model, tmp_path):
    """The scheduler gone mid-solve ended the command with four tracebacks, and status 1."""
    pytest.importorskip('distributed')
    import json
    import subprocess
    import threading
    import time

    scheduler_file = tmp_path / 'scheduler.json'
    scheduler = subprocess.Popen(  # no worker: the search waits until the scheduler ends
        [sys.executable, '-m', 'dask', 'scheduler', '--host', '127.0.0.1', '--port', '0',
         '--no-dashboard',
         '--scheduler-file', str(scheduler_file)],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
    )
    try:
        deadline = time.monotonic() + 60.0
        while not scheduler_file.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        address = json.loads(scheduler_file.read_text())['address']
        threading.Timer(3.0, scheduler.terminate).start()
        with pytest.raises(ClusterError, match=f'the Dask cluster at {address} failed: '):
            solve(BranchAndBoundSolver(cluster=address), grid_model)
    finally:
        scheduler.kill()
        scheduler.wait()


@pytest.mark.parametrize('workers', [0, 1.5])
def test_invalid_workers_raise_value_error(workers):
    with pytest.raises(ValueError, match=f'workers must be an integer >= 1, got {workers}'):
        BranchAndBoundSolver(workers=workers)


@pytest.mark.parametrize(
    'address, reason',
    [
        (8786, ''),
        ('HOST', ": missing port number in address 'HOST'"),
        ('http://HOST:8786', ": unknown address scheme 'http'"),
        ('tcp://HOST:port', ''),
        ('tcp://HOST:99999', ': the host must be named and the port lie in 1..65535'),
        ('tcp://:8786', ': the host must be named'),
    ],
)
def test_invalid_cluster_addresses_raise_value_error_naming_them(address, reason):
    pytest.importorskip('distributed')
    message = f'cluster must be a Dask scheduler address such as tcp://HOST:8786, got {address!r}'
    with pytest.raises(ValueError) as raised:
        BranchAndBoundSolver(cluster=address)
    assert str(raised.value).startswith(message + reason)


@pytest.mark.parametrize('address', ['tcp://HOST:8786', 'HOST:8786', 'tls://[::1]:8786'])
def test_scheduler_addresses_are_accepted(address):
    pytest.importorskip('distributed')
    assert BranchAndBoundSolver(cluster=address).cluster == address


def test_the_cluster_extra_takes_the_tested_versions():
    """The extra's ``~=`` pins admit the versions requirements.txt installs for these tests."""
    extra = [
        requirement.split(';')[0]
        for requirement in metadata.requires('psomdp_ros')
        if requirement.endswith('extra == "cluster"')
    ]
    tested = (REPO_ROOT / 'requirements.txt').read_text().splitlines()
    assert sorted(extra) == sorted(
        line.replace('==', '~=') for line in tested if line.startswith(('dask==', 'distributed=='))
    )


def test_a_cluster_without_dask_names_the_extra(monkeypatch):
    for module in ('distributed', 'distributed.comm.addressing'):
        monkeypatch.setitem(sys.modules, module, None)  # as if it were not installed
    with pytest.raises(
        MissingClusterExtraError, match=r"cluster 'tcp://HOST:8786' needs Dask: .*\[cluster\]"
    ):
        BranchAndBoundSolver(cluster='tcp://HOST:8786')
    with pytest.raises(ValueError, match='cluster must be a Dask scheduler address'):
        BranchAndBoundSolver(cluster=123)


def test_a_search_of_no_states_builds_no_tables_and_asks_no_cluster(grid_model):
    plans = np.zeros((grid_model.num_states, grid_model.kappa), dtype=np.int64)
    tables = SearchTables(grid_model, plans, np.zeros(grid_model.num_states), 4, 2)
    nowhere = 'tcp://127.0.0.1:9'
    found = parallel_search.search_states(tables, 1e-9, np.arange(0), 2, nowhere)
    assert found.states.shape == found.best_values.shape == (0,)
    assert found.kept.states.shape == (0,)
    assert 'completions' not in vars(tables) and 'checkin_bounds' not in vars(tables)
