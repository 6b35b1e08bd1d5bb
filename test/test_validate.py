# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Tests of wrist_fes.validate: one way to refuse a bad numeric setting, naming it."""

import pytest

from wrist_fes.errors import ConfigError, ControlError
from wrist_fes.validate import finite, in_range, interval, is_number, positive

NOT_NUMBERS = [float('nan'), float('inf'), -float('inf'), True, False, '1', None, [1.0],
               10 ** 400]


@pytest.mark.parametrize('value', NOT_NUMBERS)
def test_nan_infinities_bools_strings_and_huge_ints_are_not_numbers(value):
    assert not is_number(value)
    with pytest.raises(ConfigError, match='^x='):
        in_range('x', value, -1e9, 1e9)
    with pytest.raises(ConfigError, match='is not a finite number'):
        finite('x', value)
    with pytest.raises(ConfigError, match='allowed > 0'):
        positive('x', value)


def test_the_interval_is_named_with_its_open_and_closed_ends():
    assert interval(0, 1) == '[0, 1]'
    assert interval(0, 350, low_open=True) == '(0, 350]'
    assert interval(0.5, 1, high_open=True) == '[0.5, 1)'
    with pytest.raises(ConfigError, match=r'^alpha=1 is out of range: allowed \(0, 1\)$'):
        in_range('alpha', 1, 0.0, 1.0, low_open=True, high_open=True)
    with pytest.raises(ConfigError, match=r'^pw=0 is out of range: allowed \(0, 350\] us$'):
        in_range('pw', 0, 0.0, 350.0, low_open=True, unit='us')


def test_values_inside_come_back_as_floats():
    assert in_range('pw', 350, 0.0, 350.0, unit='us') == 350.0
    assert isinstance(in_range('n', 3, 0, 5), float)
    assert positive('rest_s', 0.0, 's', allow_zero=True) == 0.0
    with pytest.raises(ConfigError, match=r'^rest_s=0.0 is out of range: allowed > 0 s$'):
        positive('rest_s', 0.0, 's')
    assert finite('kp', -2) == -2.0


def test_the_error_class_can_be_the_callers():
    with pytest.raises(ControlError, match='integral=nan is not a finite number'):
        finite('integral', float('nan'), error=ControlError)
    with pytest.raises(ControlError):
        in_range('x', 2.0, 0.0, 1.0, error=ControlError)
