"""psomdp_core.files.policy_cache: a cached policy is reused when it matches, else re-solved."""

from __future__ import annotations

import re

from common import lying_archive, MAPS_DIRECTORY
import numpy as np
from psomdp_core.files.policy_cache import CACHE, default_policy_path, load_or_solve, SOLVED
from psomdp_core.files.policy_io import load_policy, PolicyMismatchError
from psomdp_core.maps.gridworld import load_map
import pytest


@pytest.fixture(scope='module')
def small():
    """rover_4x7 at κ=4."""
    return load_map(MAPS_DIRECTORY / 'rover_4x7.yaml', kappa=4), None


def test_policy_cache_hit_mismatch_and_refusal(small, tmp_path, monkeypatch):
    grid, _ = small
    path = tmp_path / 'cache' / 'policy.npz'
    first = load_or_solve(grid.model, path, grid.cells)
    assert first.source == SOLVED and first.rejected is None and path.exists()
    assert list(tmp_path.joinpath('cache').iterdir()) == [path]  # no temporary file left behind

    def no_solve(*_):
        raise AssertionError('solved although the cache matches')

    with monkeypatch.context() as patch:
        patch.setattr('psomdp_core.files.policy_cache.solve', no_solve)
        hit = load_or_solve(grid.model, path, grid.cells)
    assert hit.source == CACHE
    np.testing.assert_array_equal(hit.policy.plans, first.policy.plans)

    other = grid.model.with_kappa(3)
    before = path.read_bytes()
    with pytest.raises(PolicyMismatchError, match='kappa 4 in the file, 3 in the model'):
        load_or_solve(other, path, grid.cells, resolve_on_mismatch=False)
    assert path.read_bytes() == before
    resolved = load_or_solve(other, path, grid.cells)
    assert resolved.source == SOLVED and 'kappa' in resolved.rejected
    assert load_policy(path, other).kappa == 3


def test_policy_cache_without_a_path_or_with_an_unwritable_one(small, tmp_path):
    grid, _ = small
    assert load_or_solve(grid.model, '').source == SOLVED
    blocker = tmp_path / 'file'
    blocker.write_text('not a directory')
    cached = load_or_solve(grid.model, blocker / 'policy.npz')
    assert cached.source == SOLVED and 'cannot write' in cached.write_error


@pytest.mark.parametrize('change', ['action out of range', 'nan values'])
def test_a_cache_with_the_right_fingerprint_but_invalid_contents_is_resolved(
    small, tmp_path, change
):
    grid, _ = small
    path = tmp_path / 'policy.npz'
    load_or_solve(grid.model, path, grid.cells)
    with np.load(path) as archive:
        arrays = dict(archive)
    if change == 'nan values':
        arrays['values'][3] = np.nan
    else:
        arrays['plans'][2, 1] = 9
    np.savez(path, **arrays)
    with pytest.raises(PolicyMismatchError, match='not a valid policy file'):
        load_or_solve(grid.model, path, grid.cells, resolve_on_mismatch=False)
    resolved = load_or_solve(grid.model, path, grid.cells)
    assert resolved.source == SOLVED and 'not a valid policy file' in resolved.rejected
    assert np.isfinite(resolved.policy.values).all()
    assert resolved.policy.plans.max() < grid.model.num_actions
    assert load_or_solve(grid.model, path, grid.cells).source == CACHE  # rewritten valid


def test_a_cache_whose_array_header_lies_about_its_size_is_resolved(small, tmp_path):
    """A small .npz whose values.npy header claims 4·10⁹ doubles: re-solved, never allocated."""
    grid, _ = small
    path = lying_archive(tmp_path / 'policy.npz')
    resolved = load_or_solve(grid.model, path, grid.cells)
    assert resolved.source == SOLVED and 'declares (4000000000,) float64' in resolved.rejected
    assert load_or_solve(grid.model, path, grid.cells).source == CACHE  # rewritten valid


def test_a_device_as_the_policy_file_is_solved_never_read_nor_replaced(small):
    """/dev/full as policy_file: zipfile.is_zipfile would read it forever."""
    grid, _ = small
    cached = load_or_solve(grid.model, '/dev/full', grid.cells)
    assert cached.source == SOLVED and 'not a regular file' in cached.rejected
    assert cached.write_error == 'cannot write /dev/full: not a regular file'


@pytest.mark.parametrize(
    'name, file_name',
    [
        ('rover_6x11', 'rover_6x11_kappa6.npz'),
        ('/some/dir/escaped', r'some_dir_escaped-[0-9a-f]{8}_kappa6\.npz'),
        ('../../dotdot', r'dotdot-[0-9a-f]{8}_kappa6\.npz'),
        ('..', r'map-[0-9a-f]{8}_kappa6\.npz'),
        ('crater field', r'crater_field-[0-9a-f]{8}_kappa6\.npz'),
        ('x' * 300, r'x{64}-[0-9a-f]{8}_kappa6\.npz'),
    ],
)
def test_the_default_cache_file_stays_in_the_cache_whatever_the_map_name(
    tmp_path, name, file_name
):
    path = default_policy_path(tmp_path, name, (6,))
    assert path.parent == tmp_path / 'psomdp'
    assert re.fullmatch(file_name, path.name)


def test_names_that_sanitise_alike_get_different_cache_files(tmp_path):
    slashed = default_policy_path(tmp_path, 'a/b', (3,))
    assert slashed != default_policy_path(tmp_path, 'a_b', (3,))
    assert slashed != default_policy_path(tmp_path, 'a:b', (3,))
    assert default_policy_path(tmp_path, 'm', (4, 8, 6)).name == 'm_schedule4-8-6.npz'


def test_a_long_schedule_gets_a_cache_file_name_the_file_system_takes(tmp_path):
    """120 gaps in full made a 261-character name: OSError (File name too long) at configure."""
    schedule = [1, 2] * 60
    path = default_policy_path(tmp_path, 'x' * 300, schedule)
    assert re.fullmatch(r'x{64}-[0-9a-f]{8}_schedule120gaps-[0-9a-f]{8}\.npz', path.name)
    assert path != default_policy_path(tmp_path, 'x' * 300, [2, 1] * 60)
    path.parent.mkdir()
    assert not path.exists()  # raised OSError before
    path.write_bytes(b'')
