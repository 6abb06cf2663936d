"""The checks of scalar arguments: what they accept, and errors naming the bad value."""

from __future__ import annotations

from fractions import Fraction
import math
import re

import numpy as np
from psomdp_core.validation import (
    as_float,
    is_finite_real,
    shown,
    validated_count,
    validated_discount,
    validated_kappa,
    validated_period,
    validated_schedule,
    validated_tolerance,
)
import pytest

CLIPPED = '1' + '0' * 59 + '… (401 characters)'  # a value's beginning and its length


def test_shown_prints_numpy_scalars_as_plain_numbers():
    assert shown(np.int64(3)) == '3'
    assert shown(np.float64(0.5)) == '0.5'
    assert shown('high') == "'high'"
    assert shown([1, 2]) == '[1, 2]'


@pytest.mark.parametrize('kappa', [1, 8, np.int64(12), np.uint8(3)])
def test_kappa_accepts_positive_integers_of_any_integer_type(kappa):
    validated = validated_kappa(kappa)
    assert validated == kappa and type(validated) is int


@pytest.mark.parametrize(
    'kappa, shown_as',
    [
        (0, '0'),
        (-2, '-2'),
        (2.5, '2.5'),
        (2.0, '2.0'),
        (True, 'True'),
        ('3', "'3'"),
        (None, 'None'),
        (np.int64(0), '0'),
    ],
)
def test_kappa_refusals_name_the_value(kappa, shown_as):
    message = f'kappa must be a positive integer, got {shown_as}'
    with pytest.raises(ValueError, match=f'^{re.escape(message)}$'):
        validated_kappa(kappa)


@pytest.mark.parametrize('discount', [0, 0.0, 0.5, 0.999, np.float32(0.25), np.int64(0)])
def test_discount_accepts_numbers_in_zero_to_one(discount):
    validated = validated_discount(discount)
    assert validated == float(discount) and type(validated) is float


@pytest.mark.parametrize(
    'discount, message',
    [
        (1.0, 'discount must lie in [0, 1), got 1.0'),
        (1, 'discount must lie in [0, 1), got 1'),
        (-0.1, 'discount must lie in [0, 1), got -0.1'),
        (float('nan'), 'discount must lie in [0, 1), got nan'),
        (np.float64(1.5), 'discount must lie in [0, 1), got 1.5'),
        pytest.param(
            10**400, f'discount must lie in [0, 1), got {CLIPPED}', id='int-too-large-for-float'
        ),
        ('0.9', "discount must be a number in [0, 1), got '0.9'"),
        (False, 'discount must be a number in [0, 1), got False'),
        (None, 'discount must be a number in [0, 1), got None'),
    ],
)
def test_discount_refusals_name_the_value(discount, message):
    with pytest.raises(ValueError, match=f'^{re.escape(message)}$'):
        validated_discount(discount)


@pytest.mark.parametrize('tolerance', [1e-300, 1e-9, 1, np.float64(0.5)])
def test_tolerance_accepts_positive_finite_numbers(tolerance):
    validated = validated_tolerance(tolerance)
    assert validated == float(tolerance) and type(validated) is float


@pytest.mark.parametrize(
    'tolerance, shown_as',
    [
        (0.0, '0.0'),
        (-1e-9, '-1e-09'),
        (float('inf'), 'inf'),
        (float('nan'), 'nan'),
        pytest.param(10**400, CLIPPED, id='int-too-large-for-float'),
        ('1e-9', "'1e-9'"),
        (True, 'True'),
        (None, 'None'),
    ],
)
def test_tolerance_refusals_name_the_value(tolerance, shown_as):
    message = f'tolerance must be a positive number, got {shown_as}'
    with pytest.raises(ValueError, match=f'^{re.escape(message)}$'):
        validated_tolerance(tolerance)


def test_count_accepts_integers_from_its_minimum_on():
    assert validated_count('episodes', 1) == 1
    assert validated_count('max_ticks', 0, minimum=0) == 0
    validated = validated_count('sweeps', np.int32(4), minimum=2)
    assert validated == 4 and type(validated) is int


@pytest.mark.parametrize(
    'value, minimum, shown_as',
    [
        (0, 1, '0'),
        (-1, 0, '-1'),
        (3, 4, '3'),
        (1.0, 1, '1.0'),
        (False, 0, 'False'),
        ('2', 1, "'2'"),
    ],
)
def test_count_refusals_name_the_option_its_minimum_and_the_value(value, minimum, shown_as):
    message = f'lookahead must be an integer >= {minimum}, got {shown_as}'
    with pytest.raises(ValueError, match=f'^{re.escape(message)}$'):
        validated_count('lookahead', value, minimum=minimum)


@pytest.mark.parametrize(
    'schedule, expected',
    [([4, 8, 6], (4, 8, 6)), ((3,), (3,)), (np.array([2, 5]), (2, 5)), ([np.int64(7)], (7,))],
)
def test_a_schedule_is_a_tuple_of_its_gaps(schedule, expected):
    assert validated_schedule(schedule) == expected


@pytest.mark.parametrize(
    'schedule, message',
    [
        ([], r'got \[\]$'),
        ([4, 0, 6], r'got \[4, 0, 6\]: 0 is not one'),
        ([4, -2], r'got \[4, -2\]: -2 is not one'),
        ([4.0, 8], r'got \[4.0, 8\]: 4.0 is not one'),
        ([True], 'True is not one'),
        ('4,8', "got '4,8'"),
        (6, 'got 6'),
        (np.array([[4, 8]]), r'got an array of shape \(1, 2\)'),
        ([2**62, 2**62], r'total at most 2\^63 - 1 ticks'),
    ],
)
def test_schedule_refusals_name_the_value(schedule, message):
    with pytest.raises(ValueError, match=f'^checkin_schedule must.*{message}'):
        validated_schedule(schedule)


def test_a_period_is_kappa_or_a_schedule_never_both_nor_neither():
    assert validated_period(5, None) == (5,)
    assert validated_period(None, [2, 3]) == (2, 3)
    with pytest.raises(ValueError, match=r'not both: got kappa 5 and checkin_schedule \[2, 3\]'):
        validated_period(5, [2, 3])
    with pytest.raises(ValueError, match='give kappa or checkin_schedule'):
        validated_period(None, None)


@pytest.mark.parametrize(
    'value, expected',
    [
        (10**400, math.inf),
        (-(10**400), -math.inf),
        (np.uint64(2**64 - 1), float(2**64 - 1)),
        (Fraction(1, 3), 1 / 3),
        (Fraction(10**400, 3), math.inf),
        (-2, -2.0),
    ],
)
def test_a_real_number_is_a_float_and_one_too_large_is_infinite(value, expected):
    assert as_float(value) == expected
    assert is_finite_real(value) == math.isfinite(expected)


def test_only_real_numbers_other_than_bools_can_be_finite():
    for value in (True, '1.0', None, 1j, float('nan'), np.float64(np.inf)):
        assert not is_finite_real(value)
