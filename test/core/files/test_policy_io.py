"""Policy files: round trip, atomic writes, and refusing files of other models."""

from __future__ import annotations

import os
from pathlib import Path
import stat

from common import MAPS_DIRECTORY
import numpy as np
from psomdp_core.files.policy_io import (
    load_policy,
    Policy,
    policy_from_solution,
    PolicyMismatchError,
    save_policy,
)
from psomdp_core.maps.gridworld import load_map
from psomdp_core.solution import KeptSequences, Solution
import pytest

MAPS = MAPS_DIRECTORY


@pytest.fixture(scope='module')
def world():
    return load_map(MAPS / 'rover_4x7.yaml', kappa=2)


def solution_for(model, error_bound: float = 1e-9) -> Solution:
    """Return a Solution with arbitrary but well-formed values and plans of each phase's gap."""
    num_states = model.num_states
    phase_plans = tuple(
        (np.arange(num_states * gap).reshape(num_states, gap) + phase) % model.num_actions
        for phase, gap in enumerate(model.schedule)
    )
    phase_kept = tuple(
        KeptSequences(
            states=np.zeros(0, int), codes=np.zeros(0, int), q_values=np.zeros(0), length=gap
        )
        for gap in model.schedule
    )
    return Solution(
        phase_values=np.linspace(-5.0, 5.0, model.num_phases * num_states).reshape(
            model.num_phases, num_states
        ),
        phase_plans=phase_plans,
        phase_kept=phase_kept,
        iterations=3,
        error_bound=error_bound,
        solver='test',
    )


def assert_same_policy(loaded: Policy, saved: Policy) -> None:
    np.testing.assert_array_equal(loaded.phase_values, saved.phase_values)
    assert len(loaded.phase_plans) == len(saved.phase_plans)
    for loaded_plans, saved_plans in zip(loaded.phase_plans, saved.phase_plans):
        np.testing.assert_array_equal(loaded_plans, saved_plans)
    assert (
        loaded.schedule,
        loaded.discount,
        loaded.solver,
        loaded.error_bound,
        loaded.fingerprint,
    ) == (
        saved.schedule,
        saved.discount,
        saved.solver,
        saved.error_bound,
        saved.fingerprint,
    )
    if saved.cells is None:
        assert loaded.cells is None
    else:
        np.testing.assert_array_equal(loaded.cells, saved.cells)


def test_policy_from_solution_records_the_model(world):
    policy = policy_from_solution(world.model, solution_for(world.model, 2e-7), cells=world.cells)
    assert (policy.kappa, policy.discount, policy.solver, policy.error_bound) == (
        2,
        0.95,
        'test',
        2e-7,
    )
    assert policy.fingerprint == world.model.fingerprint()
    assert policy.plans.shape == (24, 2)


def test_round_trip_with_cells(tmp_path, world):
    policy = policy_from_solution(world.model, solution_for(world.model), cells=world.cells)
    path = tmp_path / 'policy.npz'
    save_policy(path, policy)
    assert_same_policy(load_policy(path, world.model), policy)


def test_round_trip_without_cells_and_without_a_model_check(tmp_path, world):
    policy = policy_from_solution(world.model, solution_for(world.model))
    path = tmp_path / 'plain'
    save_policy(path, policy)
    assert path.exists() and not Path(f'{path}.npz').exists()
    assert_same_policy(load_policy(path), policy)


def test_file_keys(tmp_path, world):
    path = tmp_path / 'policy.npz'
    save_policy(
        path, policy_from_solution(world.model, solution_for(world.model), cells=world.cells)
    )
    with np.load(path) as archive:
        assert set(archive.files) == {
            'values',
            'plans',
            'kappa',
            'discount',
            'solver',
            'error_bound',
            'fingerprint',
            'cells',
        }
        assert archive['plans'].shape == (24, 2) and archive['plans'].dtype.kind == 'i'


def test_files_with_the_old_keys_still_load(tmp_path, world):
    path = tmp_path / 'policy.npz'
    saved = policy_from_solution(world.model, solution_for(world.model, 0.25), cells=world.cells)
    save_policy(path, saved)
    with np.load(path) as archive:
        arrays = dict(archive)
    arrays['policy'], arrays['bound_gap'] = arrays.pop('plans'), arrays.pop('error_bound')
    np.savez(path, **arrays)
    assert_same_policy(load_policy(path, world.model), saved)
    arrays['plans'] = arrays['policy']
    np.savez(path, **arrays)
    with pytest.raises(PolicyMismatchError, match='both old and new keys'):
        load_policy(path)


def test_save_replaces_atomically_and_leaves_no_temporary_files(tmp_path, world):
    path = tmp_path / 'policy.npz'
    first = policy_from_solution(world.model, solution_for(world.model))
    save_policy(path, first)
    second = policy_from_solution(world.model, solution_for(world.model, 0.5))
    save_policy(path, second)
    assert load_policy(path).error_bound == 0.5
    assert os.listdir(tmp_path) == ['policy.npz']
    assert stat.S_IMODE(path.stat().st_mode) == 0o644


def test_failed_save_keeps_the_old_file_and_cleans_up(tmp_path, world, monkeypatch):
    path = tmp_path / 'policy.npz'
    save_policy(path, policy_from_solution(world.model, solution_for(world.model)))

    def fail(*args, **kwargs):
        raise OSError('disk full')

    monkeypatch.setattr(np, 'savez', fail)
    with pytest.raises(OSError, match='disk full'):
        save_policy(path, policy_from_solution(world.model, solution_for(world.model, 0.5)))
    assert os.listdir(tmp_path) == ['policy.npz']
    assert load_policy(path).error_bound == 1e-9


@pytest.mark.parametrize(
    'other, message',
    [
        (lambda model: model.with_kappa(3), r'kappa 2 in the file, 3 in the model'),
        (
            lambda model: model.with_discount(0.9),
            r'discount 0.95 in the file, 0.9 in the model; model fingerprint',
        ),
    ],
)
def test_loading_for_another_kappa_or_discount_is_refused(tmp_path, world, other, message):
    path = tmp_path / 'policy.npz'
    save_policy(path, policy_from_solution(world.model, solution_for(world.model)))
    with pytest.raises(
        PolicyMismatchError, match=rf'^{path} was not solved for this problem: {message}'
    ):
        load_policy(path, other(world.model))


def test_loading_for_another_map_is_refused(tmp_path, world):
    path = tmp_path / 'policy.npz'
    save_policy(path, policy_from_solution(world.model, solution_for(world.model)))
    other = load_map(MAPS / 'rover_6x11.yaml', kappa=2)
    with pytest.raises(
        PolicyMismatchError, match=r'24 states in the file, 56 in the model; model fingerprint'
    ):
        load_policy(path, other.model)


def test_same_shape_different_rewards_is_caught_by_the_fingerprint(tmp_path, world):
    path = tmp_path / 'policy.npz'
    save_policy(path, policy_from_solution(world.model, solution_for(world.model)))
    text = (MAPS / 'rover_4x7.yaml').read_text().replace('collision: -10.0', 'collision: -20.0')
    (tmp_path / 'harsh.yaml').write_text(text)
    harsh = load_map(tmp_path / 'harsh.yaml', kappa=2)
    with pytest.raises(
        PolicyMismatchError,
        match=r'solved for this problem: model fingerprint \w{12}… in the file',
    ):
        load_policy(path, harsh.model)


def test_plans_must_be_full_kappa_sequences(world):
    short = solution_for(world.model.with_kappa(1))
    with pytest.raises(
        ValueError, match=r'plans must have shape \(S, kappa\) = \(24, 2\), got \(24, 1\)'
    ):
        policy_from_solution(world.model, short)
    with pytest.raises(
        ValueError, match=r'cells must be integer .* = \(24, 2\), got int64 of shape \(3, 2\)'
    ):
        policy_from_solution(world.model, solution_for(world.model), cells=np.zeros((3, 2), int))
    with pytest.raises(ValueError, match=r'got float64 of shape \(24, 2\)'):  # was truncated
        policy_from_solution(world.model, solution_for(world.model), cells=world.cells + 0.5)


def good_arrays(world) -> dict:
    return {
        'values': np.zeros(24),
        'plans': np.zeros((24, 2), dtype=np.int64),
        'kappa': np.int64(2),
        'discount': np.float64(0.95),
        'solver': np.str_('test'),
        'error_bound': np.float64(0.0),
        'fingerprint': np.str_(world.model.fingerprint()),
    }


@pytest.mark.parametrize(
    'changes, message',
    [
        ({'values': None}, r'missing key\(s\) in the policy archive: values'),
        ({'extra': np.zeros(1)}, r'unknown key\(s\) in the policy archive: extra'),
        (
            {'values': np.zeros((24, 1))},
            r'values must be a 1-d float array, got float64 array of shape \(24, 1\)',
        ),
        (
            {'plans': np.zeros((24, 3), dtype=int)},
            r'plans must be non-negative action indices of shape \(S, kappa\) = \(24, 2\)',
        ),
        ({'plans': -np.ones((24, 2), dtype=int)}, 'plans must be non-negative action indices'),
        (
            {'plans': np.full((24, 2), 2**64 - 1, dtype=np.uint64)},  # -1 once cast to int64
            'plans must be indices below 2\\^63, got 18446744073709551615',
        ),
        (
            {'cells': np.full((24, 2), 2**63, dtype=np.uint64)},
            'cells must be indices below 2\\^63, got 9223372036854775808',
        ),
        ({'plans': np.zeros((24, 2))}, r'plans must be .*, got float64 array of shape \(24, 2\)'),
        ({'plans': np.full((24, 2), 9)}, r'plans must hold actions in \[0, 5\), got 9'),
        ({'values': np.r_[np.zeros(23), np.nan]}, 'values must be finite, got nan at state 23'),
        ({'values': np.r_[np.inf, np.zeros(23)]}, 'values must be finite, got inf at state 0'),
        ({'error_bound': np.float64(np.nan)}, 'error_bound must be a finite number >= 0, got nan'),
        ({'error_bound': np.float64(-1.0)}, 'error_bound must be a finite number >= 0'),
        ({'kappa': np.int64(0)}, 'kappa must be a positive integer, got 0'),
        ({'discount': np.float64(1.5)}, r'discount must lie in \[0, 1\), got 1.5'),
        ({'kappa': np.float64(2.0)}, 'kappa must be a single integer'),
        ({'solver': np.int64(1)}, 'solver must be a single string'),
        (
            {'cells': np.zeros((24, 3), dtype=int)},
            r'cells must be integers of shape \(S, 2\) = \(24, 2\), got shape \(24, 3\)',
        ),
    ],
)
def test_malformed_files_are_refused(tmp_path, world, changes, message):
    arrays = {**good_arrays(world), **changes}
    path = tmp_path / 'policy.npz'
    np.savez(path, **{key: value for key, value in arrays.items() if value is not None})
    with pytest.raises(PolicyMismatchError, match=rf'^{path}: not a valid policy file: {message}'):
        load_policy(path, world.model)


def test_missing_file_is_an_os_error(tmp_path):
    with pytest.raises(FileNotFoundError):
        load_policy(tmp_path / 'absent.npz')


def test_save_into_a_missing_directory_names_the_target(tmp_path, world):
    target = tmp_path / 'missing' / 'policy.npz'
    with pytest.raises(FileNotFoundError) as raised:
        save_policy(target, policy_from_solution(world.model, solution_for(world.model)))
    assert raised.value.filename == str(target)


@pytest.fixture(scope='module')
def scheduled(world):
    return world.model.with_schedule((3, 1, 2))


def test_a_schedule_policy_round_trips_with_padded_plans(tmp_path, world, scheduled):
    saved = policy_from_solution(scheduled, solution_for(scheduled), cells=world.cells)
    assert saved.schedule == (3, 1, 2) and saved.fingerprint == scheduled.fingerprint()
    path = tmp_path / 'policy.npz'
    save_policy(path, saved)
    with np.load(path) as archive:
        assert 'kappa' not in archive.files
        np.testing.assert_array_equal(archive['schedule'], [3, 1, 2])
        assert archive['values'].shape == (3, 24) and archive['plans'].shape == (3, 24, 3)
        for phase, gap in enumerate((3, 1, 2)):
            padded = archive['plans'][phase]
            np.testing.assert_array_equal(padded[:, :gap], saved.phase_plans[phase])
            assert np.all(padded[:, gap:] == -1)
    loaded = load_policy(path, scheduled)
    assert_same_policy(loaded, saved)
    np.testing.assert_array_equal(loaded.values, saved.phase_values[0])
    with pytest.raises(ValueError, match=r'pass schedule \[3, 1, 2\], not one check-in period'):
        loaded.kappa


@pytest.mark.parametrize(
    'other, message',
    [
        (lambda model: model.with_schedule((3, 2)), r'schedule \[3, 1, 2\] in the file, \[3, 2\]'),
        (lambda model: model.with_kappa(3), r'schedule \[3, 1, 2\] in the file, \[3\] in the'),
    ],
)
def test_a_schedule_policy_is_refused_for_another_schedule(tmp_path, scheduled, other, message):
    """Only the schedule is named: the fingerprints differ by it alone, not by T, R or γ."""
    path = tmp_path / 'policy.npz'
    save_policy(path, policy_from_solution(scheduled, solution_for(scheduled)))
    expected = f'not solved for this problem: {message}'
    with pytest.raises(PolicyMismatchError, match=expected) as error:
        load_policy(path, other(scheduled))
    assert 'fingerprint' not in str(error.value)


def test_a_solution_for_another_schedule_is_refused(world, scheduled):
    with pytest.raises(ValueError, match=r'the shapes \(S, g_i\) = \[\(24, 3\), \(24, 1\)'):
        policy_from_solution(scheduled, solution_for(world.model))


def schedule_arrays(world) -> dict:
    plans = np.full((2, 24, 3), -1)
    plans[0], plans[1, :, :1] = 0, 1
    arrays = {**good_arrays(world), 'values': np.zeros((2, 24)), 'plans': plans}
    del arrays['kappa']
    return {**arrays, 'schedule': np.array([3, 1])}


@pytest.mark.parametrize(
    'changes, message',
    [
        ({'kappa': np.int64(3)}, 'the policy archive must hold one of kappa or schedule'),
        ({'schedule': None}, 'the policy archive must hold one of kappa or schedule'),
        ({'schedule': np.array([3, 0])}, r'schedule must .* got \[3, 0\]: 0 is not one'),
        ({'schedule': np.array([3.0, 1.0])}, 'schedule must be a 1-d integer array'),
        ({'values': np.zeros(24)}, r'values must be a float array of shape \(m, S\) with m = 2'),
        ({'values': np.full((2, 24), np.nan)}, 'values must be finite, got nan at state 0'),
        ({'plans': np.zeros((2, 24, 4), dtype=int)}, r'plans .* \(m, S, max gap\) = \(2, 24, 3\)'),
        ({'plans': np.zeros((2, 24, 3), dtype=int)}, 'plans of phase 1 must be .* then -1'),
        ({'plans': -np.ones((2, 24, 3), dtype=int)}, 'plans of phase 0 must be non-negative'),
        (
            {'schedule': np.array([3, 3]), 'plans': np.full((2, 24, 3), 2**64 - 1, np.uint64)},
            'plans must be indices below 2\\^63, got 18446744073709551615',
        ),
    ],
)
def test_malformed_schedule_files_are_refused(tmp_path, world, changes, message):
    arrays = {**schedule_arrays(world), **changes}
    path = tmp_path / 'policy.npz'
    np.savez(path, **{key: value for key, value in arrays.items() if value is not None})
    with pytest.raises(PolicyMismatchError, match=rf'^{path}: not a valid policy file: {message}'):
        load_policy(path)
