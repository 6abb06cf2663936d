"""Sequence codes: first action most significant, prefixes are contiguous blocks."""

from __future__ import annotations

import itertools

import numpy as np
from psomdp_core.solvers.sequences import (
    check_codable,
    decode_sequences,
    encode_sequences,
    format_sequence,
)
import pytest


@pytest.mark.parametrize('num_actions, length', [(1, 3), (2, 4), (5, 3)])
def test_codes_enumerate_sequences_in_lexicographic_order(num_actions, length):
    sequences = np.array(
        list(itertools.product(range(num_actions), repeat=length)), dtype=np.int64
    )
    codes = encode_sequences(sequences, num_actions)
    assert codes.tolist() == list(range(num_actions**length))
    np.testing.assert_array_equal(decode_sequences(codes, length, num_actions), sequences)
    prefix_length = length - 1
    np.testing.assert_array_equal(
        codes // num_actions, encode_sequences(sequences[:, :prefix_length], num_actions)
    )


def test_format_sequence_names_the_actions():
    assert format_sequence(np.array([1, 1, 0]), ('N', 'E')) == 'E E N'


def test_codes_beyond_64_bits_are_refused():
    check_codable(2, 63)
    with pytest.raises(ValueError, match='64-bit'):
        check_codable(2, 64)
    with pytest.raises(ValueError, match='5 actions'):
        check_codable(5, 28)
