"""Background solves: the newest request is solved and delivered once, failures surface at take."""

from __future__ import annotations

import time

from common import MAPS_DIRECTORY
import numpy as np
from psomdp_core import BranchAndBoundSolver, solve
from psomdp_core.execution.replanning import BackgroundSolver
from psomdp_core.maps.gridworld import load_map
import pytest

WAIT_SECONDS = 120.0


@pytest.fixture()
def solver():
    background = BackgroundSolver()
    yield background
    background.close()


def test_a_requested_world_is_solved_and_delivered_once(solver):
    world = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=3)
    assert solver.take() is None and not solver.pending
    solver.request(world, 'map rover_4x7')
    assert solver.wait(WAIT_SECONDS)
    assert solver.ready and not solver.pending and not solver.failed
    solved = solver.take()
    assert not solver.ready
    assert solved.world is world and solved.reason == 'map rover_4x7'
    expected = solve(BranchAndBoundSolver(), world.model)
    np.testing.assert_allclose(solved.cached.policy.values, expected.values, atol=1e-6)
    assert solved.cached.seconds > 0.0
    assert solver.take() is None


def test_the_newest_request_supersedes_the_others(solver):
    slow = load_map(MAPS_DIRECTORY / 'crater_field.yaml')
    world = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=3)
    solver.request(slow, 'first')
    deadline = time.monotonic() + WAIT_SECONDS
    while solver.progress() is None and solver.pending and time.monotonic() < deadline:
        time.sleep(0.001)
    running = solver.progress()
    solver.request(world.with_goal((3.5, 0.5)), 'second')
    solver.request(world, 'third')
    assert solver.pending
    assert solver.wait(WAIT_SECONDS)
    solved = solver.take()
    assert solved.reason == 'third' and solved.world is world
    assert solver.take() is None
    if running is not None:  # the first solve was seen running
        assert running.reason == 'first' and running.seconds >= 0.0


def test_the_same_world_again_leaves_its_solve_running(solver):
    """A map republished every 0.5 s restarted its 2.6 s solve each time: none ever finished."""
    seen = []

    def progress(report):
        seen.append(report)
        if len(seen) == 1:  # the map comes again while it is being solved
            republished.request(map_again(), 'again')

    republished = BackgroundSolver(progress=progress)
    try:
        republished.request(map_again(), 'first')
        assert republished.wait(WAIT_SECONDS)
        solved = republished.take()
        assert solved is not None and solved.reason == 'first'
        assert [report.stage for report in seen].count('round') >= 1  # it ran to its end
    finally:
        republished.close()


def test_the_same_world_again_leaves_its_solved_result_waiting(solver):
    """It dropped the solved world and solved it again: taken only if a check-in came first."""
    solver.request(map_again(), 'first')
    assert solver.wait(WAIT_SECONDS) and solver.ready
    solver.request(map_again(), 'again')
    assert solver.ready and not solver.pending
    assert solver.take().reason == 'first'


def map_again():
    """Return the crater field as a map received again: a new world object, the same world."""
    return load_map(MAPS_DIRECTORY / 'crater_field.yaml', kappa=4)


def test_a_failed_solve_raises_at_take(tmp_path):
    def no_policy_file(world):  # whatever goes wrong on the worker is the solve's failure
        return (tmp_path / 'absent' / world.name).resolve(strict=True)

    solver = BackgroundSolver(policy_file=no_policy_file)
    try:
        solver.request(load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=2), 'goal')
        assert solver.wait(WAIT_SECONDS)
        assert solver.ready and solver.failed
        with pytest.raises(FileNotFoundError):
            solver.take()
        assert solver.take() is None and not solver.ready and not solver.failed
    finally:
        solver.close()


def test_policy_file_caches_the_solve(tmp_path):
    cache = tmp_path / 'policy.npz'
    solver = BackgroundSolver(policy_file=lambda world: cache)
    world = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=2)
    try:
        for source in ('solved', 'cache'):
            solver.request(world, 'map')
            assert solver.wait(WAIT_SECONDS)
            assert solver.take().cached.source == source
    finally:
        solver.close()


def test_progress_reports_come_from_the_solve():
    reports = []
    solver = BackgroundSolver(progress=reports.append)
    try:
        solver.request(load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=3), 'map')
        assert solver.wait(WAIT_SECONDS) and solver.take() is not None
    finally:
        solver.close()
    assert reports and reports[-1].stage == 'round' and reports[-1].improving == 0


@pytest.mark.parametrize('unwanted_by', ['close', 'a newer request'])
def test_a_solve_no_longer_wanted_stops_at_its_next_report(unwanted_by):
    """A node's cleanup left its solve running to its end, beside the next configure's."""
    small = load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=3)
    seen = []

    def progress(report):
        seen.append(report)
        if len(seen) == 2:
            solver.close() if unwanted_by == 'close' else solver.request(small, 'newer')

    solver = BackgroundSolver(progress=progress)
    try:
        solver.request(load_map(MAPS_DIRECTORY / 'rover_6x11.yaml', kappa=12), 'slow')
        if unwanted_by == 'close':
            solver._thread.join(WAIT_SECONDS)
            assert not solver._thread.is_alive() and not solver.ready
            assert len(seen) == 2  # nothing after the report at which it was closed
        else:
            assert solver.wait(WAIT_SECONDS)
            assert solver.take().reason == 'newer'
            alone = []
            other = BackgroundSolver(progress=alone.append)
            other.request(small, 'alone')
            assert other.wait(WAIT_SECONDS)
            other.close()
            assert len(seen) == 2 + len(alone)  # the slow solve's two, then the newer one's
    finally:
        solver.close()


def test_closed_solver_ignores_requests():
    solver = BackgroundSolver()
    solver.close()
    solver.request(load_map(MAPS_DIRECTORY / 'rover_4x7.yaml'), 'late')
    assert not solver.pending and solver.wait(0.05)
    assert solver.take() is None


def test_a_background_solve_holds_blas_to_one_thread():
    """The BLAS of numpy ran a busy thread of its own beside the solver's: two cores."""
    threadpoolctl = pytest.importorskip('threadpoolctl')
    threads = []

    def progress(report):
        threads.extend(pool['num_threads'] for pool in threadpoolctl.threadpool_info())

    solver = BackgroundSolver(progress=progress)
    try:
        solver.request(load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=3), 'map')
        assert solver.wait(WAIT_SECONDS) and solver.take() is not None
    finally:
        solver.close()
    assert threads and set(threads) == {1}
