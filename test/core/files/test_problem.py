"""Problems from map files and generic .npz model archives."""

from __future__ import annotations

from pathlib import Path
import shutil

from common import MAPS_DIRECTORY
import numpy as np
from psomdp_core.files.problem import load_problem, ProblemFileError
import pytest

MAPS = MAPS_DIRECTORY

# Two states, two actions: action 0 stays (reward 0, a no-op), action 1 swaps with probability 0.9.
TRANSITIONS = np.array([[[1.0, 0.0], [0.0, 1.0]], [[0.1, 0.9], [0.9, 0.1]]])
REWARDS = np.array([[0.0, -1.0], [0.0, 2.0]])


def write_model(directory: Path, name: str = 'model.npz', **arrays) -> Path:
    path = directory / name
    np.savez(path, **{'T': TRANSITIONS, 'R': REWARDS, **arrays})
    return path


def test_map_file_gives_a_grid_problem():
    problem = load_problem(MAPS / 'rover_4x7.yaml')
    assert problem.grid is not None and problem.grid.name == 'rover_4x7'
    assert problem.model is problem.grid.model
    assert problem.start_state == problem.grid.start_state
    assert problem.source == MAPS / 'rover_4x7.yaml'


def test_yml_suffix_is_a_map_too(tmp_path):
    path = tmp_path / 'rover.YML'
    shutil.copy(MAPS / 'rover_4x7.yaml', path)
    assert load_problem(path, kappa=2).model.kappa == 2


def test_map_overrides_reach_the_model():
    problem = load_problem(MAPS / 'counterexample.yaml', kappa=2, discount=0.9)
    assert (problem.model.kappa, problem.model.discount) == (2, 0.9)


@pytest.mark.parametrize(
    'name, content, message',
    [
        ('bad.yaml', 'name: bad\n', r'missing key\(s\) in the map: cell_size'),
        ('model.npz', 'T = [[1]]\n', 'not a .npz archive'),
    ],
)
def test_unreadable_files_are_problem_file_errors(tmp_path, name, content, message):
    path = tmp_path / name
    path.write_text(content, encoding='utf-8')
    with pytest.raises(ProblemFileError, match=rf'^{path}: {message}'):
        load_problem(path)


def test_generic_model_with_every_optional_array(tmp_path):
    path = write_model(
        tmp_path,
        kappa=np.int64(3),
        discount=np.float64(0.8),
        noop=np.int64(0),
        start_state=np.int64(1),
        state_names=np.array(['home', 'away']),
        action_names=np.array(['wait', 'swap']),
    )
    problem = load_problem(path)
    assert problem.grid is None and problem.source == path
    np.testing.assert_array_equal(problem.model.dense_transitions(), TRANSITIONS)
    np.testing.assert_array_equal(problem.model.rewards, REWARDS)
    assert (problem.model.kappa, problem.model.discount, problem.model.noop) == (3, 0.8, 0)
    assert problem.start_state == 1
    assert problem.model.state_names == ('home', 'away')
    assert problem.model.action_names == ('wait', 'swap')


def test_generic_model_defaults(tmp_path):
    problem = load_problem(write_model(tmp_path, kappa=2, discount=0.5))
    assert (problem.start_state, problem.model.noop) == (0, None)
    assert problem.model.state_names == ('s0', 's1')


def test_arguments_supply_and_override_kappa_and_discount(tmp_path):
    supplied = load_problem(write_model(tmp_path, 'bare.npz'), kappa=4, discount=0.7).model
    assert (supplied.kappa, supplied.discount) == (4, 0.7)
    full = write_model(tmp_path, 'full.npz', kappa=2, discount=0.5)
    assert load_problem(full, kappa=5).model.kappa == 5
    assert load_problem(full, discount=0.25).model.discount == 0.25


@pytest.mark.parametrize(
    'arrays, message',
    [
        ({'discount': 0.5}, "no 'kappa' or 'checkin_schedule' in the file and none given"),
        ({'kappa': 2}, "no 'discount' in the file and none given"),
        (
            {'kappa': 2, 'discount': 0.5, 'gamma': 0.5},
            r'unknown key\(s\) in the model archive: gamma',
        ),
        (
            {'kappa': 2, 'discount': 0.5, 'R': REWARDS.astype(str)},
            r'R must be an array of real numbers, got a <U\d+ array of shape',
        ),
        ({'kappa': 0, 'discount': 0.5}, 'kappa must be a positive integer, got 0'),
        ({'kappa': 2.0, 'discount': 0.5}, 'kappa must be a single integer, got a float64 array'),
        (
            {'kappa': [2, 3], 'discount': 0.5},
            r'kappa must be a single integer, got a int64 array of shape \(2,\)',
        ),
        ({'kappa': 2, 'discount': 1.5}, r'discount must lie in \[0, 1\), got 1.5'),
        (
            {'kappa': 2, 'discount': 0.5, 'start_state': 2},
            r'start_state must be a state index in \[0, 2\), got 2',
        ),
        (
            {'kappa': 2, 'discount': 0.5, 'noop': 1},
            "noop action 'a1' .* must keep every state in place",
        ),
        (
            {'kappa': 2, 'discount': 0.5, 'state_names': np.array(['only'])},
            'state_names must have 2 entries, got 1',
        ),
        (
            {'kappa': 2, 'discount': 0.5, 'action_names': np.array([1, 2])},
            'action_names must be a 1-d array of strings',
        ),
        (
            {'kappa': 2, 'discount': 0.5, 'R': np.zeros((2, 3))},
            r'rewards must have shape \(S, A\) = \(2, 2\)',
        ),
        (
            {'kappa': 2, 'discount': 0.5, 'T': TRANSITIONS * 0.5},
            r'transitions\[0\] row 0 sums to \S*0\.5',
        ),
        (
            {'kappa': 2, 'discount': 0.5, 'T': np.zeros((2, 2))},
            r'transitions must have shape \(A, S, S\)',
        ),
        (
            {'kappa': 2, 'checkin_schedule': np.array([2, 3]), 'discount': 0.5},
            r'not both: got kappa 2 and checkin_schedule \[2, 3\]',
        ),
        ({'checkin_schedule': np.array([2, 0]), 'discount': 0.5}, r'\[2, 0\]: 0 is not one'),
        ({'checkin_schedule': np.array([], dtype=int), 'discount': 0.5}, r'got \[\]'),
        (
            {'checkin_schedule': np.array([2.0, 3.0]), 'discount': 0.5},
            'checkin_schedule must be a 1-d integer array, got a float64 array',
        ),
        (
            {'checkin_schedule': np.array([[2, 3]]), 'discount': 0.5},
            r'checkin_schedule must be a 1-d integer array, got a int64 array of shape \(1, 2\)',
        ),
    ],
)
def test_invalid_model_archives_name_the_file_and_the_bad_value(tmp_path, arrays, message):
    path = write_model(tmp_path, **arrays)
    with pytest.raises(ProblemFileError, match=message) as raised:
        load_problem(path)
    assert str(raised.value).startswith(f'{path}: ')


def test_model_archive_without_transitions(tmp_path):
    path = tmp_path / 'rewards_only.npz'
    np.savez(path, R=REWARDS, kappa=2, discount=0.5)
    with pytest.raises(ProblemFileError, match=r'missing key\(s\) in the model archive: T'):
        load_problem(path)


def test_pickled_arrays_are_refused(tmp_path):
    path = write_model(
        tmp_path, kappa=2, discount=0.5, state_names=np.array([{'a': 1}, None], dtype=object)
    )
    with pytest.raises(ProblemFileError, match='not a readable .npz archive'):
        load_problem(path)


def test_unknown_suffix(tmp_path):
    path = tmp_path / 'model.json'
    path.write_text('{}', encoding='utf-8')
    with pytest.raises(
        ProblemFileError,
        match=r"unknown problem file type '\.json' \(expected \.yaml, \.yml or \.npz\)",
    ):
        load_problem(path)


@pytest.mark.parametrize('name', ['absent.npz', 'absent.yaml'])
def test_missing_file_is_an_os_error(tmp_path, name):
    with pytest.raises(FileNotFoundError):
        load_problem(tmp_path / name)


@pytest.mark.parametrize('arguments', [{'kappa': -1}, {'discount': 2.0}])
def test_bad_overrides_are_argument_errors(tmp_path, arguments):
    for path in (write_model(tmp_path, kappa=2, discount=0.5), MAPS / 'rover_4x7.yaml'):
        with pytest.raises(ValueError) as raised:
            load_problem(path, **arguments)
        assert not isinstance(raised.value, ProblemFileError)


def test_a_model_archive_takes_a_pass_schedule(tmp_path):
    path = write_model(tmp_path, checkin_schedule=np.array([3, 1, 2]), discount=0.5)
    assert load_problem(path).model.schedule == (3, 1, 2)
    assert load_problem(path, kappa=4).model.schedule == (4,)
    periodic = write_model(tmp_path, 'periodic.npz', kappa=2, discount=0.5)
    assert load_problem(periodic, schedule=[1, 2]).model.schedule == (1, 2)
