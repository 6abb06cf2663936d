"""
rover_planner's policy cache.

Used when it matches the map and κ, else rejected and re-solved.
"""

from __future__ import annotations

from pathlib import Path

from common import lying_archive, MAPS_DIRECTORY
import numpy as np
from psomdp_core.files.policy_io import load_policy
from psomdp_core.maps.gridworld import WORLD_BYTES_PER_STATE
from psomdp_core.solvers.problem_size import least_solve_bytes
from psomdp_ros.parameters import StartupError
from psomdp_ros.rover_planner import RoverPlanner
import pytest

SMALL_MAP = str(MAPS_DIRECTORY / 'rover_4x7.yaml')


def test_a_matching_cache_is_used_without_resolving(make_node, tmp_path, monkeypatch):
    policy_file = str(tmp_path / 'policy.npz')
    first = make_node(RoverPlanner, kappa=4, policy_file=policy_file)
    assert first.runtime.cached.source == 'solved' and Path(policy_file).exists()

    def no_solve(*_):
        raise AssertionError('re-solved although the cache matches')

    monkeypatch.setattr('psomdp_core.files.policy_cache.solve', no_solve)
    second = make_node(RoverPlanner, kappa=4, policy_file=policy_file)
    assert second.runtime.cached.source == 'cache' and second.runtime.cached.rejected is None
    np.testing.assert_array_equal(
        second.runtime.executive.phase_plans, first.runtime.executive.phase_plans
    )


@pytest.mark.parametrize(
    'other', [{'kappa': 3}, {'map_file': SMALL_MAP}], ids=['other kappa', 'other map']
)
def test_a_cache_for_another_kappa_or_map_is_rejected_and_resolved(make_node, tmp_path, other):
    policy_file = str(tmp_path / 'policy.npz')
    make_node(RoverPlanner, policy_file=policy_file, **other)
    rover = make_node(RoverPlanner, policy_file=policy_file)
    assert rover.runtime.cached.source == 'solved'
    assert 'was not solved for this problem' in rover.runtime.cached.rejected
    assert (
        load_policy(policy_file, rover.runtime.grid.model).kappa == 6
    )  # rewritten for this map and κ


def test_a_mismatched_policy_file_is_refused_when_resolving_is_off(make_node, tmp_path):
    policy_file = tmp_path / 'policy.npz'
    make_node(RoverPlanner, kappa=3, policy_file=str(policy_file))
    before = policy_file.read_bytes()
    with pytest.raises(StartupError, match='kappa 3 in the file, 6 in the model'):
        make_node(RoverPlanner, policy_file=str(policy_file), resolve_on_mismatch=False)
    assert policy_file.read_bytes() == before


@pytest.mark.parametrize('change', ['action 9 in the plans', 'nan values'])
def test_a_cache_with_the_right_fingerprint_but_invalid_contents_is_resolved(
    make_node, tmp_path, change
):
    policy_file = tmp_path / 'policy.npz'
    make_node(RoverPlanner, policy_file=str(policy_file))
    with np.load(policy_file) as archive:
        arrays = dict(archive)
    if change == 'nan values':
        arrays['values'][:] = np.nan
    else:
        arrays['plans'][:] = 9
    np.savez(policy_file, **arrays)
    rover = make_node(RoverPlanner, policy_file=str(policy_file))
    assert (
        rover.runtime.cached.source == 'solved'
        and 'not a valid policy file' in rover.runtime.cached.rejected
    )
    assert np.isfinite(rover.runtime.cached.policy.values).all()
    assert rover.runtime.executive.phase_plans[0].max() < rover.runtime.grid.model.num_actions
    np.savez(policy_file, **arrays)
    with pytest.raises(StartupError, match='not a valid policy file'):
        make_node(RoverPlanner, policy_file=str(policy_file), resolve_on_mismatch=False)


def test_a_solve_the_memory_check_refuses_is_one_startup_error(make_node, tmp_path, monkeypatch):
    # Memory for the map's size check (the least any solve of 56 states needs), not the solve.
    least = WORLD_BYTES_PER_STATE * 56 + least_solve_bytes(56, 5, (6,))
    monkeypatch.setattr('psomdp_core.solvers.memory.UNCHECKED_BYTES', 0)
    monkeypatch.setattr('psomdp_core.solvers.memory.available_memory_bytes', lambda: least)
    with pytest.raises(
        StartupError,
        match=r'^cannot solve the policy: branch and bound on 56 '
        r'states with kappa 6 needs about .* GiB, more than '
        r'the 0\.0 GiB of memory available',
    ):
        make_node(RoverPlanner, policy_file=str(tmp_path / 'policy.npz'))


def test_running_out_of_memory_while_solving_is_one_startup_error(
    make_node, tmp_path, monkeypatch
):
    def exhausted(*arguments, **keywords):
        raise MemoryError

    monkeypatch.setattr('psomdp_core.files.policy_cache.solve', exhausted)
    with pytest.raises(StartupError, match='^cannot solve the policy: out of memory'):
        make_node(RoverPlanner, policy_file=str(tmp_path / 'policy.npz'))


def test_a_device_as_policy_file_is_solved_never_read_nor_written(make_node):
    """policy_file:=/dev/full: zipfile.is_zipfile read it until the kernel killed the node."""
    rover = make_node(RoverPlanner, kappa=3, policy_file='/dev/full')
    assert rover.runtime.cached.source == 'solved'
    assert 'not a regular file (a character device)' in rover.runtime.cached.rejected
    assert rover.runtime.cached.write_error == 'cannot write /dev/full: not a regular file'


def test_a_cache_whose_header_lies_about_its_size_is_resolved(make_node, tmp_path):
    """A 3.7 KB policy file claiming 4·10⁹ doubles: re-solved, never allocated."""
    policy_file = lying_archive(tmp_path / 'policy.npz')
    rover = make_node(RoverPlanner, kappa=3, policy_file=str(policy_file))
    assert rover.runtime.cached.source == 'solved'
    assert 'declares (4000000000,) float64' in rover.runtime.cached.rejected
    assert load_policy(policy_file, rover.runtime.grid.model).kappa == 3


@pytest.mark.parametrize('name', ['/some/dir/escaped', '../../dotdot'])
def test_the_default_cache_stays_in_ros_home_whatever_the_map_name(
    make_node, tmp_path, monkeypatch, name
):
    text = Path(SMALL_MAP).read_text(encoding='utf-8')
    text = text.replace('name: rover_4x7', f"name: '{name}'")
    map_file = tmp_path / 'maps' / 'escaping.yaml'
    map_file.parent.mkdir()
    map_file.write_text(text, encoding='utf-8')
    home = tmp_path / 'deep' / 'ros_home'
    monkeypatch.setenv('ROS_HOME', str(home))
    rover = make_node(RoverPlanner, map_file=str(map_file), kappa=2)
    assert rover.runtime.grid.name == name
    written = list(tmp_path.rglob('*.npz'))
    assert len(written) == 1 and written[0].parent == home / 'psomdp'
    assert written[0].name.startswith(name.strip('./').replace('/', '_') + '-')


@pytest.mark.parametrize('which', ['map file', 'occupancy image', 'map_server YAML'])
def test_a_policy_file_that_is_an_input_of_the_map_is_refused(make_node, tmp_path, which):
    crater = MAPS_DIRECTORY / 'crater_field.yaml'
    inputs = {
        'map file': crater,
        'occupancy image': MAPS_DIRECTORY / 'occupancy' / 'crater_field.pgm',
        'map_server YAML': MAPS_DIRECTORY / 'occupancy' / 'crater_field.yaml',
    }
    link = tmp_path / 'policy.npz'
    link.symlink_to(inputs[which])
    before = inputs[which].read_bytes()
    with pytest.raises(StartupError, match=rf'^policy_file: cannot write {link}: it is the input'):
        make_node(RoverPlanner, map_file=str(crater), kappa=2, policy_file=str(link))
    assert inputs[which].read_bytes() == before
