# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The command path's hard limits hold under any input (property-based)."""

import math

from hypothesis import given, settings, strategies as st
import pytest

from wrist_fes.errors import ConfigError
from wrist_fes.protocol.command_guard import check_limit, CommandTimeout, sanitize_pulse_width

anything = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                     st.integers(-10**9, 10**9), st.none(), st.text(max_size=5))
limits = st.floats(min_value=1e-3, max_value=350.0)


@settings(max_examples=2000, deadline=None)
@given(anything, limits)
def test_sanitized_pulse_width_is_always_within_limit_and_integer(value, limit):
    command = sanitize_pulse_width(value, limit)
    assert isinstance(command.pw_us, int)
    assert 0 <= command.pw_us <= min(limit, 350.0)


@settings(max_examples=500, deadline=None)
@given(st.floats(min_value=350.0, allow_infinity=True), st.floats(min_value=350.0, max_value=1e6))
def test_never_above_350_even_with_a_wrong_limit(value, limit):
    assert sanitize_pulse_width(value, limit).pw_us <= 350


@pytest.mark.parametrize('value', [math.nan, math.inf, -math.inf, -0.5, -300.0, 'abc', None])
def test_bad_requests_become_zero_with_a_warning(value):
    command = sanitize_pulse_width(value, 277.0)
    assert command.pw_us == 0
    assert command.warning and 'sent 0 us' in command.warning


def test_too_large_is_clamped_with_a_warning_naming_the_limit():
    command = sanitize_pulse_width(600.0, 277.0)
    assert command.pw_us == 277
    assert '277' in command.warning and 'clamped' in command.warning


def test_in_range_values_pass_rounded_without_warning():
    assert sanitize_pulse_width(212.4, 277.0).pw_us == 212
    assert sanitize_pulse_width(212.6, 277.0).warning is None


@pytest.mark.parametrize('limit', [0.0, -1.0, 351.0, 600.0, math.nan])
def test_check_limit_refuses_out_of_range(limit):
    with pytest.raises(ConfigError, match='out of range'):
        check_limit(limit)


def test_command_timeout_expires_only_after_timeout():
    timeout = CommandTimeout(0.1)
    assert timeout.expired(0.0)
    timeout.feed(1.0)
    assert not timeout.expired(1.09)
    assert timeout.expired(1.11)
    timeout.clear()
    assert timeout.age(5.0) is None
    with pytest.raises(ConfigError, match='positive'):
        CommandTimeout(0.0)
