# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""ParamSpec: range text, validation messages, defaults, the spec's own checks."""

import math

import pytest

from wrist_fes.errors import ConfigError
from wrist_fes.param_spec import by_name, check_all, ParamSpec


@pytest.mark.parametrize('spec,text', [
    (ParamSpec('a', 'float', 1.0, 350.0, 'us'), 'allowed 1 to 350 us'),
    (ParamSpec('a', 'float', 0.0, 1.0, '-', low_open=True, high_open=True), 'allowed (0, 1)'),
    (ParamSpec('a', 'float', 0.0, 350.0, 'us', low_open=True), 'allowed (0, 350] us'),
    (ParamSpec('a', 'int', 0, None), 'allowed >= 0'),
    (ParamSpec('a', 'float', 0.0, None, 's', low_open=True), 'allowed > 0 s'),
    (ParamSpec('a', 'float', None, 90.0, 'deg'), 'allowed <= 90 deg'),
    (ParamSpec('a', 'str', choices=('x', 'y')), 'allowed one of x, y'),
    (ParamSpec('a', 'int', choices=(-1, 1)), 'allowed one of -1, 1'),
    (ParamSpec('a', 'bool'), 'allowed true or false'),
    (ParamSpec('a', 'float', unit='s'), 'allowed any value, s'),
])
def test_allowed_text(spec, text):
    assert spec.allowed_text() == text


@pytest.mark.parametrize('value,ok', [
    (0.0, False), (1e-12, True), (0.5, True), (1.0, False), (math.nan, False), (math.inf, False),
    (True, False), ('0.5', False), (1, False)])
def test_open_ends_are_excluded(value, ok):
    spec = ParamSpec('alpha', 'float', 0.0, 1.0, doc='weight', low_open=True, high_open=True)
    if ok:
        assert spec.check(value) == value
    else:
        with pytest.raises(ConfigError, match='alpha'):
            spec.check(value)


def test_messages_name_the_value_the_range_and_the_unit():
    spec = ParamSpec('pw', 'float', 1.0, 350.0, 'us', 'ceiling')
    with pytest.raises(ConfigError, match=r'^node: pw=600\.0 is out of range: allowed 1 to 350 '
                                          r'us$'):
        spec.check(600.0, 'node')
    with pytest.raises(ConfigError, match=r"pw must be a number, allowed 1 to 350 us, got 'x' "
                                          r'of type str'):
        spec.check('x')
    with pytest.raises(ConfigError, match=r'pw must be finite'):
        spec.check(math.nan)


def test_kinds_normalise_and_refuse():
    assert ParamSpec('f', 'float').check(2) == 2.0 and isinstance(ParamSpec('f', 'float')
                                                                  .check(2), float)
    with pytest.raises(ConfigError, match='must be an integer'):
        ParamSpec('i', 'int', 0, 9).check(2.5)
    with pytest.raises(ConfigError, match='must be true or false'):
        ParamSpec('b', 'bool').check(1)
    with pytest.raises(ConfigError, match='non-empty string'):
        ParamSpec('s', 'str').check('')
    assert ParamSpec('s', 'str', pattern=r'.*').check('') == ''
    with pytest.raises(ConfigError, match=r"id='a b' is not allowed: text matching"):
        ParamSpec('id', 'str', pattern=r'[a-z]+').check('a b')
    with pytest.raises(ConfigError, match=r"axis='w' is not allowed: one of x, y"):
        ParamSpec('axis', 'str', choices=('x', 'y')).check('w')
    assert ParamSpec('l', 'float[]', -1.0, 1.0).check((0, 0.5)) == [0.0, 0.5]
    with pytest.raises(ConfigError, match=r'l=\[0\.0\] is not allowed: exactly 3 values'):
        ParamSpec('l', 'float[]', -1.0, 1.0, size=3).check([0.0])
    with pytest.raises(ConfigError, match=r'l=2\.0 is out of range'):
        ParamSpec('l', 'float[]', -1.0, 1.0).check([0.0, 2.0])
    with pytest.raises(ConfigError, match='must be a list'):
        ParamSpec('l', 'str[]').check('abc')


def test_a_default_makes_a_spec_optional_and_is_checked_itself():
    spec = ParamSpec('rate', 'float', 1.0, 100.0, 'Hz', default=50)
    assert spec.required is False and spec.default == 50.0 and isinstance(spec.default, float)
    assert ParamSpec('id', 'str').required is True
    with pytest.raises(ConfigError, match=r'default: rate=500\.0 is out of range'):
        ParamSpec('rate', 'float', 1.0, 100.0, 'Hz', default=500.0)
    with pytest.raises(ConfigError, match="kind 'double' is not allowed"):
        ParamSpec('rate', 'double')


def test_check_all_fills_defaults_and_names_a_missing_key():
    specs = (ParamSpec('a', 'float', 0.0, 1.0, 's', 'first'), ParamSpec('b', 'int', default=3))
    assert check_all(specs, {'a': 0.5, 'other': 1}) == {'a': 0.5, 'b': 3}
    with pytest.raises(ConfigError, match=r'^file: required key a is missing \(first; allowed '
                                          r'0 to 1 s\)$'):
        check_all(specs, {'b': 1}, 'file')


def test_by_name_refuses_a_name_twice():
    with pytest.raises(ConfigError, match='a is specified twice'):
        by_name([ParamSpec('a', 'int'), ParamSpec('a', 'float')])
