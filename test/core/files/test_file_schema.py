"""The checks every file reader shares: .npz archives, their keys and their scalars."""

from __future__ import annotations

import os
from pathlib import Path
import re
import sys
import zipfile

from common import lying_archive
import numpy as np
from psomdp_core.files.file_schema import (
    check_keys,
    check_output_not_input,
    npz_scalar,
    read_npz_arrays,
    read_text,
    read_yaml,
)
from psomdp_core.files.policy_io import load_policy, PolicyMismatchError
import pytest


def test_an_archive_reads_back_every_array(tmp_path):
    path = tmp_path / 'arrays.npz'
    np.savez(path, T=np.eye(2), kappa=np.int64(3), name=np.str_('rover'))
    arrays = read_npz_arrays(path)
    assert sorted(arrays) == ['T', 'kappa', 'name']
    np.testing.assert_array_equal(arrays['T'], np.eye(2))
    assert arrays['kappa'].item() == 3 and arrays['name'].item() == 'rover'


def test_a_file_that_is_not_a_zip_is_not_an_archive(tmp_path):
    path = tmp_path / 'text.npz'
    path.write_text('T = [[1]]\n', encoding='utf-8')
    with pytest.raises(ValueError, match=r'^not a \.npz archive \(not a zip file\)$'):
        read_npz_arrays(path)


def test_pickled_objects_are_not_read(tmp_path):
    path = tmp_path / 'objects.npz'
    np.savez(path, names=np.array([{'a': 1}, None], dtype=object))
    with pytest.raises(ValueError, match=r'^not a readable \.npz archive \(.*pickle'):
        read_npz_arrays(path)


def test_a_truncated_array_is_not_a_readable_archive(tmp_path):
    path = tmp_path / 'truncated.npz'
    with zipfile.ZipFile(path, 'w') as archive:
        archive.writestr('T.npy', b'\x93NUMPY\x01\x00garbage')
    with pytest.raises(ValueError, match=r'^not a readable \.npz archive \(.*header'):
        read_npz_arrays(path)


def test_a_missing_archive_is_an_os_error(tmp_path):
    with pytest.raises(FileNotFoundError):
        read_npz_arrays(tmp_path / 'absent.npz')


def test_keys_with_every_required_and_some_optional_ones_pass():
    check_keys(['T', 'R'], required=('T', 'R'), optional=('kappa',), what='the model')
    check_keys(['kappa', 'R', 'T'], required=('T', 'R'), optional=('kappa',), what='the model')


@pytest.mark.parametrize(
    'keys, message',
    [
        (
            ['T', 'R', 'gamma', 'x'],
            'unknown key(s) in the model: gamma, x (expected T, R, kappa, discount)',
        ),
        (['R', 'kappa'], 'missing key(s) in the model: T'),
        ([], 'missing key(s) in the model: T, R'),
        (['R', 'gamma'], 'unknown key(s) in the model: gamma (expected T, R, kappa, discount)'),
        ([1, 'T', 'R'], 'unknown key(s) in the model: 1 (expected T, R, kappa, discount)'),
    ],
)
def test_bad_keys_are_named_with_what_was_expected(keys, message):
    with pytest.raises(ValueError, match=f'^{re.escape(message)}$'):
        check_keys(keys, required=('T', 'R'), optional=('kappa', 'discount'), what='the model')


@pytest.mark.parametrize(
    'array, kinds, value',
    [
        (np.array(3), 'iu', 3),
        (np.array(np.uint8(7)), 'iu', 7),
        (np.array(0.5), 'f', 0.5),
        (np.array(2), 'fiu', 2),
        (np.array('sparse'), 'U', 'sparse'),
    ],
)
def test_a_scalar_of_an_accepted_kind_is_its_python_value(array, kinds, value):
    result = npz_scalar(array, 'key', kinds)
    assert result == value and type(result) is type(value)


@pytest.mark.parametrize(
    'array, kinds, message',
    [
        (np.array(2.0), 'iu', 'kappa must be a single integer, got a float64 array of shape ()'),
        (
            np.array([2, 3]),
            'iu',
            'kappa must be a single integer, got a int64 array of shape (2,)',
        ),
        (
            np.array('two'),
            'fiu',
            'kappa must be a single float or integer, got a <U3 array of shape ()',
        ),
        (np.array(1), 'U', 'kappa must be a single string, got a int64 array of shape ()'),
    ],
)
def test_a_wrong_scalar_names_the_key_the_expected_kind_and_what_it_got(array, kinds, message):
    with pytest.raises(ValueError, match=f'^{re.escape(message)}$'):
        npz_scalar(array, 'kappa', kinds)


def test_non_archive_is_refused(tmp_path):
    path = tmp_path / 'policy.npz'
    path.write_bytes(b'\x00not a zip')
    with pytest.raises(PolicyMismatchError, match='not a .npz archive'):
        load_policy(path)


def test_a_zip_member_that_is_not_an_npy_array_is_refused(tmp_path):
    path = tmp_path / 'model.npz'
    with zipfile.ZipFile(path, 'w') as archive:
        archive.writestr('T.npy', b'x')
        archive.writestr('R', b'not an array either')
    with pytest.raises(
        ValueError, match=r'not a readable \.npz archive \(R, T not \.npy arrays\)'
    ):
        read_npz_arrays(path)


def test_a_header_that_claims_more_than_its_member_holds_is_refused_unread(tmp_path):
    with pytest.raises(
        ValueError, match=r'values\.npy declares \(4000000000,\) float64 \(32000000000 bytes\), '
        r'but holds 3600 bytes of data'
    ):
        read_npz_arrays(lying_archive(tmp_path / 'policy.npz'))


def test_elements_of_no_bytes_are_refused_before_the_size_check(tmp_path):
    """A |V0 header passes the size check at any shape: (1, 10^5, 10^5) took a minute."""
    path = tmp_path / 'model.npz'
    np.savez(path, T=np.zeros((1, 2000, 2000), dtype='V0'))
    with pytest.raises(ValueError, match=r'T\.npy declares \(1, 2000, 2000\) elements of 0 bytes'):
        read_npz_arrays(path)
    np.savez(path, T=np.zeros((0, 2000), dtype='V0'))  # no elements: nothing to refuse
    assert read_npz_arrays(path)['T'].shape == (0, 2000)


@pytest.mark.parametrize('target', ['/dev/zero', '/dev/full'])
def test_a_device_behind_a_symlink_is_never_read(tmp_path, target):
    link = tmp_path / 'policy.npz'
    link.symlink_to(target)
    with pytest.raises(ValueError, match=rf'^not a regular file \(a character device, {target}'):
        read_npz_arrays(link)
    with pytest.raises(ValueError, match=r'^not a regular file \(a character device\)$'):
        read_npz_arrays(Path(target))


def test_a_directory_is_not_read_as_text(tmp_path):
    with pytest.raises(ValueError, match=r'^not a regular file \(a directory\)$'):
        read_text(tmp_path)


def test_a_yaml_alias_is_refused_where_it_is_and_an_anchor_alone_is_not(tmp_path):
    path = tmp_path / 'map.yaml'
    path.write_text('name: [&a [1, 2], *a]\n', encoding='utf-8')
    with pytest.raises(
        ValueError, match=r'^YAML aliases are not accepted, got \*a at line 1, column 19$'
    ):
        read_yaml(path)
    path.write_text('name: &a [1, 2]\n', encoding='utf-8')
    assert read_yaml(path) == {'name': [1, 2]}


def test_a_key_given_twice_is_refused_with_its_line(tmp_path):
    path = tmp_path / 'map.yaml'
    for text, key, line in (
        ('kappa: 4\nrewards: {goal: 1, goal: 2}\n', 'goal', 2),
        ('kappa: 4\nrewards: {}\nkappa: 5\n', 'kappa', 3),
    ):
        path.write_text(text, encoding='utf-8')
        message = rf"^not valid YAML: key '{key}' given twice \(again at line {line}\)$"
        with pytest.raises(ValueError, match=message):
            read_yaml(path)
    path.write_text('<<: {kappa: 4}\nkappa: 5\n', encoding='utf-8')  # a merge's key is not
    assert read_yaml(path) == {'kappa': 5}


def test_an_integer_longer_than_python_reads_is_refused_with_its_line(tmp_path):
    path = tmp_path / 'map.yaml'
    digits = sys.get_int_max_str_digits()
    path.write_text(f'name: x\nkappa: {"9" * (digits + 1)}\n', encoding='utf-8')
    message = (
        rf'^not valid YAML: an integer of {digits + 1} characters at line 2, column 8 has '
        rf'more than the {digits} decimal digits Python reads$'
    )
    with pytest.raises(ValueError, match=message):
        read_yaml(path)
    path.write_text(f'name: x\nhex: 0x{"f" * digits}\n', encoding='utf-8')  # no decimal text
    with pytest.raises(ValueError, match='characters at line 2, column 6 has more than'):
        read_yaml(path)
    path.write_text(f'kappa: {"9" * digits}\nhex: 0x{"f" * 3000}\n', encoding='utf-8')
    assert read_yaml(path) == {'kappa': int('9' * digits), 'hex': 16**3000 - 1}
    path.write_text('hex: 0x_\n', encoding='utf-8')  # not the limit: PyYAML's own error
    with pytest.raises(ValueError, match='invalid literal for int'):
        read_yaml(path)


def test_yaml_numbers_as_map_server_reads_them(tmp_path):
    path = tmp_path / 'numbers.yaml'
    path.write_text('a: 5e-2\nb: 1e-12\nc: 1.0e+308\nd: 12\ne: x1e5\nf: -2E3\n', encoding='utf-8')
    assert read_yaml(path) == {'a': 0.05, 'b': 1e-12, 'c': 1e308, 'd': 12, 'e': 'x1e5', 'f': -2e3}


def test_an_output_is_never_an_input(tmp_path):
    source = tmp_path / 'model.npz'
    source.write_bytes(b'model')
    link, hard = tmp_path / 'link.npz', tmp_path / 'hard.npz'
    link.symlink_to(source)
    os.link(source, hard)
    for output in (source, link, hard):
        with pytest.raises(ValueError, match=rf'^cannot write {output}: it is the input file '):
            check_output_not_input(output, [tmp_path / 'absent.yaml', source])
    check_output_not_input(tmp_path / 'new.npz', [source])
    (tmp_path / 'other.npz').write_bytes(b'model')
    check_output_not_input(tmp_path / 'other.npz', [source])
