"""Work on forked worker processes: the in-process results, workers with signals of their own."""

from __future__ import annotations

import os
import signal
import threading
import warnings

from example_models import write_random_grid_map
import numpy as np
from psomdp_core.maps.gridworld import load_map
from psomdp_core.solvers import forked_workers
from psomdp_core.solvers.branch_and_bound import BranchAndBoundSolver
from psomdp_core.solvers.forked_workers import (
    available_cores,
    consecutive_blocks,
    cpu_quota,
    forked_map,
    worth_forking,
)
from psomdp_core.solvers.seeding import fully_observable_values, rollout_plans
from psomdp_core.solvers.tail_bounds import tail_upper_bounds
import pytest


@pytest.fixture(scope='module')
def grid_model(tmp_path_factory):
    path = tmp_path_factory.mktemp('grid') / 'grid.yaml'
    return load_map(write_random_grid_map(path, 15, seed=4, kappa=8)).model


def square_and_process(value: int) -> tuple:
    return value * value, os.getpid()


def worker_signals(_: int) -> tuple:
    return tuple(signal.getsignal(stop) for stop in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP))


def nested_map(value: int) -> list:
    return forked_map(square_and_process, [value, value + 1], 2)


def test_results_are_those_of_the_loop_in_order_and_computed_elsewhere():
    results = forked_map(square_and_process, list(range(6)), 2)
    assert [square for square, _ in results] == [value * value for value in range(6)]
    assert os.getpid() not in {process for _, process in results}
    one_worker = forked_map(square_and_process, list(range(6)), 1)
    assert {process for _, process in one_worker} == {os.getpid()}


def test_workers_start_without_threadpoolctl(monkeypatch):
    """No rosdep key installs it: a forked solve ended with ModuleNotFoundError."""
    import sys

    monkeypatch.setitem(sys.modules, 'threadpoolctl', None)  # its import fails
    results = forked_map(square_and_process, [2, 3], 2)
    assert [square for square, _ in results] == [4, 9]
    assert os.getpid() not in {process for _, process in results}


def test_a_worker_ignores_sigint_and_ends_on_sigterm_whatever_the_parent_installed():
    def interrupt(signum, frame):
        raise KeyboardInterrupt

    stops = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
    previous = {stop: signal.signal(stop, interrupt) for stop in stops}
    try:
        handlers = forked_map(worker_signals, [0, 1], 2)
    finally:
        for stop, handler in previous.items():
            signal.signal(stop, handler)
    assert handlers == [(signal.SIG_IGN, signal.SIG_DFL, signal.SIG_DFL)] * 2


def test_a_worker_of_a_parent_that_ignores_sighup_ignores_it_too():
    """Under nohup a hangup killed the workers, and the parent waited for them for good."""
    previous = signal.signal(signal.SIGHUP, signal.SIG_IGN)
    try:
        handlers = forked_map(worker_signals, [0, 1], 2)
    finally:
        signal.signal(signal.SIGHUP, previous)
    assert [hangup for _, _, hangup in handlers] == [signal.SIG_IGN] * 2


ORPHANED_WORKERS = """
import os, sys, time
from psomdp_core.solvers.forked_workers import forked_map

def wait(item):
    with open(os.path.join(sys.argv[1], str(os.getpid())), 'w'):
        pass
    time.sleep(120)

forked_map(wait, [0, 1], 2)
"""


def test_workers_end_with_their_parent_however_it_ends(tmp_path):
    """Killed outright, the parent left its workers running on as orphans."""
    import subprocess
    import sys
    import time

    parent = subprocess.Popen([sys.executable, '-c', ORPHANED_WORKERS, str(tmp_path)])
    deadline = time.monotonic() + 60.0
    while len(os.listdir(tmp_path)) < 2 and time.monotonic() < deadline:
        time.sleep(0.05)
    workers = [int(name) for name in os.listdir(tmp_path)]
    assert len(workers) == 2
    parent.kill()
    parent.wait()
    deadline = time.monotonic() + 20.0
    try:
        while any(running(worker) for worker in workers) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(running(worker) for worker in workers)
    finally:
        for worker in filter(running, workers):
            os.kill(worker, signal.SIGKILL)


def running(process: int) -> bool:
    """Return whether ``process`` runs (a zombie, ended but not yet reaped by init, does not)."""
    try:
        with open(f'/proc/{process}/stat') as stat:
            return stat.read().rsplit(')', 1)[1].split()[0] != 'Z'
    except FileNotFoundError:
        return False


SIGINT_WHILE_STARTING = """
import os, signal, threadpoolctl
from psomdp_core.solvers.forked_workers import forked_map
limits = threadpoolctl.threadpool_limits

def interrupted_start(*arguments):  # a Ctrl-C to the group reaches the worker as it starts
    os.kill(os.getpid(), signal.SIGINT)
    return limits(*arguments)

threadpoolctl.threadpool_limits = interrupted_start
print(forked_map(abs, [-1, -2, -3], 2), signal.pthread_sigmask(signal.SIG_BLOCK, []) == set())
"""


def test_a_sigint_to_a_worker_as_it_starts_is_dropped_and_the_map_completes():
    """It raised KeyboardInterrupt in the worker's start, and the pool waited for it for good."""
    import subprocess
    import sys

    done = subprocess.run(
        [sys.executable, '-c', SIGINT_WHILE_STARTING],
        capture_output=True, text=True, timeout=60,
    )
    assert done.returncode == 0 and done.stdout.split() == ['[1,', '2,', '3]', 'True'], done


def test_a_worker_runs_its_own_map_in_process():
    for value, inner in zip((3, 5), forked_map(nested_map, [3, 5], 2)):
        assert [square for square, _ in inner] == [value * value, (value + 1) ** 2]
        assert len({process for _, process in inner}) == 1


def test_small_models_are_not_forked():
    assert worth_forking(forked_workers.MIN_FORKED_STATES - 1, 8) == 1
    assert worth_forking(forked_workers.MIN_FORKED_STATES, 8) == 8


def test_check_in_bounds_and_rollouts_do_not_depend_on_the_workers(grid_model):
    values = fully_observable_values(grid_model)
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(forked_workers, 'MIN_FORKED_STATES', 16)
        for workers in (2, 3):
            np.testing.assert_array_equal(
                tail_upper_bounds(grid_model, values, 7, 2, workers=workers),
                tail_upper_bounds(grid_model, values, 7, 2),
            )
            for lookahead, length in ((3, 8), (4, 4)):
                np.testing.assert_array_equal(
                    rollout_plans(grid_model, values, lookahead, length, workers),
                    rollout_plans(grid_model, values, lookahead, length),
                )


@pytest.mark.parametrize('lookahead, length', [(5, 4), (0, 4)])
def test_a_rollout_refuses_a_lookahead_outside_its_plans(grid_model, lookahead, length):
    values = fully_observable_values(grid_model)
    with pytest.raises(ValueError, match=f'lookahead must be 1 … length = 4, got {lookahead}'):
        rollout_plans(grid_model, values, lookahead, length)


@pytest.fixture
def other_thread():
    stop = threading.Event()
    thread = threading.Thread(target=stop.wait)
    thread.start()
    yield thread
    stop.set()
    thread.join()


def test_a_process_with_other_threads_runs_its_items_itself_and_says_so(other_thread, grid_model):
    results = forked_map(square_and_process, list(range(4)), 2)
    assert {process for _, process in results} == {os.getpid()}
    with pytest.warns(RuntimeWarning, match='workers=2'):
        BranchAndBoundSolver(workers=2).solve(grid_model)


def test_the_default_workers_say_nothing_in_a_threaded_process(other_thread, grid_model):
    with warnings.catch_warnings():
        warnings.simplefilter('error')
        BranchAndBoundSolver().solve(grid_model)


def cgroup_tree(root, lines, quotas):
    """Write a fake /proc/self/cgroup of ``lines`` and the quota files ``{path: text}``."""
    for relative, text in quotas.items():
        (root / relative).parent.mkdir(parents=True, exist_ok=True)
        (root / relative).write_text(text + '\n')
    proc = root / 'proc_cgroup'
    proc.write_text(''.join(line + '\n' for line in lines))
    return root, proc


@pytest.mark.parametrize(
    'lines, quotas, cores',
    [
        (['0::/'], {'cpu.max': 'max 100000'}, None),
        (['0::/'], {'cpu.max': '400000 100000'}, 4.0),
        (['0::/a/b'], {'a/cpu.max': 'max 100000', 'a/b/cpu.max': '150000 100000'}, 1.5),
        (['0::/a/b'], {'a/cpu.max': '100000 100000', 'a/b/cpu.max': '300000 100000'}, 1.0),
        (['0::/a/b'], {}, None),
        (['0::/'], {'cpu.max': 'garbage'}, None),
        (['3:cpu,cpuacct:/docker/x'], {'cpu/docker/x/cpu.cfs_quota_us': '-1',
                                       'cpu/docker/x/cpu.cfs_period_us': '100000'}, None),
        (['3:cpu,cpuacct:/docker/x'], {'cpu/docker/x/cpu.cfs_quota_us': '200000',
                                       'cpu/docker/x/cpu.cfs_period_us': '100000'}, 2.0),
        (['2:memory:/m', 'not a cgroup line'], {'cpu.max': '100000 100000'}, None),
    ],
)
def test_the_cgroup_quota_is_the_smallest_on_the_way_to_the_root(tmp_path, lines, quotas, cores):
    assert cpu_quota(*cgroup_tree(tmp_path, lines, quotas)) == cores


def test_the_cores_are_the_affinity_capped_by_the_quota(tmp_path, monkeypatch):
    monkeypatch.setattr(os, 'sched_getaffinity', lambda pid: set(range(64)))
    for quota, cores in (('150000 100000', 2), ('50000 100000', 1), ('max 100000', 64)):
        root = tmp_path / quota.replace(' ', '_')
        assert available_cores(*cgroup_tree(root, ['0::/'], {'cpu.max': quota})) == cores
    assert available_cores(tmp_path / 'none', tmp_path / 'absent') == 64


def test_consecutive_blocks_cover_every_item_once_in_nearly_equal_runs():
    for count, parts in ((0, 2), (1, 3), (5, 2), (34022, 8)):
        blocks = consecutive_blocks(count, parts)
        assert [item for block in blocks for item in range(count)[block]] == list(range(count))
        sizes = [block.stop - block.start for block in blocks]
        assert len(blocks) <= parts and (not sizes or max(sizes) - min(sizes) <= 1)
