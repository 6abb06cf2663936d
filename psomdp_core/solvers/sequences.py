"""
Action sequences as integer codes.

A sequence (a_0, …, a_{L-1}) over A actions is the base-A number with a_0 as its most
significant digit, so all sequences sharing a prefix form one contiguous block of codes
and ``code // A**(L - τ)`` is the code of the length-τ prefix.
"""

from __future__ import annotations

import numpy as np

LARGEST_CODE = np.iinfo(np.int64).max


def check_codable(num_actions: int, length: int) -> None:
    """Raise ValueError unless every sequence of ``length`` actions has an int64 code."""
    # A length beyond the code's bits cannot fit (for two or more actions); testing it first
    # keeps a huge length from computing num_actions**length.
    too_long = num_actions > 1 and length > LARGEST_CODE.bit_length()
    if too_long or num_actions**length - 1 > LARGEST_CODE:
        raise ValueError(
            f'sequences of {length} actions over {num_actions} actions do not fit in 64-bit codes '
            f'({num_actions}^{length} > 2^63); use a shorter kappa or longest gap of the schedule'
        )


def digit_weights(length: int, num_actions: int) -> np.ndarray:
    """Return ``A^(L−1), …, A, 1``, the weights of the positions of a sequence of L actions."""
    return np.int64(num_actions) ** np.arange(length - 1, -1, -1, dtype=np.int64)


def encode_sequences(sequences: np.ndarray, num_actions: int) -> np.ndarray:
    """Return the codes of the rows of ``sequences`` (n, L)."""
    sequences = np.asarray(sequences, dtype=np.int64)
    return sequences @ digit_weights(sequences.shape[1], num_actions)


def decode_sequences(codes: np.ndarray, length: int, num_actions: int) -> np.ndarray:
    """Return the sequences (n, length) of actions the given codes stand for."""
    codes = np.asarray(codes, dtype=np.int64)
    return codes[:, None] // digit_weights(length, num_actions) % num_actions


def format_sequence(actions: np.ndarray, action_names: tuple) -> str:
    """Return a sequence as its action names joined by spaces."""
    return ' '.join(action_names[int(action)] for action in actions)
