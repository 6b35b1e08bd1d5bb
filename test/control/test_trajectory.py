# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Trajectory metrics: RMSE, max error, bias, lag and per-section rows."""

import math

import numpy as np
import pytest

from wrist_fes.control.trajectory import estimate_lag, format_metrics, hold_reference
from wrist_fes.control.trajectory import metrics_dict, running_segments, section_metrics
from wrist_fes.control.trajectory import trajectory_metrics
from wrist_fes.errors import ConfigError


def _sine(t, delay=0.0, gain=1.0, bias=0.0):
    return 30.0 + gain * 12.0 * np.sin(2.0 * math.pi * 0.25 * (t - delay)) - bias


@pytest.mark.parametrize('delay', [0.0, 0.05, 0.137, 0.27, -0.08])
def test_lag_of_a_delayed_sine_is_found_to_a_millisecond(delay):
    t = np.arange(0.0, 32.0, 0.01)
    assert estimate_lag(t, _sine(t), _sine(t, delay)) == pytest.approx(delay, abs=1e-3)


def test_lag_ignores_a_constant_bias_and_survives_noise():
    t = np.arange(0.0, 32.0, 0.01)
    rng = np.random.default_rng(3)
    y = _sine(t, 0.1, bias=2.0) + rng.normal(0.0, 0.3, t.size)
    assert estimate_lag(t, _sine(t), y) == pytest.approx(0.1, abs=5e-3)


def test_lag_is_nan_for_a_constant_reference_or_beyond_the_search():
    t = np.arange(0.0, 10.0, 0.01)
    assert math.isnan(estimate_lag(t, np.full(t.size, 30.0), 30.0 + 0.1 * np.sin(t)))
    assert math.isnan(estimate_lag(t, _sine(t), _sine(t, 0.6), max_lag_s=0.3))


def test_metrics_of_a_delayed_sine():
    t = np.arange(0.0, 32.0, 0.01)
    m = trajectory_metrics(t, _sine(t), _sine(t, 0.1), 'sine')
    # error amplitude 2 * 12 * sin(pi f delay) for a pure delay
    amplitude = 2.0 * 12.0 * math.sin(math.pi * 0.25 * 0.1)
    assert m.rmse_deg == pytest.approx(amplitude / math.sqrt(2.0), rel=1e-2)
    assert m.max_error_deg == pytest.approx(amplitude, rel=1e-2)
    assert m.bias_deg == pytest.approx(0.0, abs=1e-2)
    assert m.lag_s == pytest.approx(0.1, abs=1e-3)
    assert m.rmse_without_lag_deg < 0.01
    assert m.label == 'sine' and m.samples == t.size
    assert m.duration_s == pytest.approx(31.99)


def test_bias_sign_is_reference_minus_angle():
    t = np.arange(0.0, 4.0, 0.02)
    m = trajectory_metrics(t, np.full(t.size, 35.0), np.full(t.size, 34.0))
    assert m.bias_deg == pytest.approx(1.0) and m.rmse_deg == pytest.approx(1.0)
    assert math.isnan(m.lag_s) and math.isnan(m.rmse_without_lag_deg)


def test_hold_reference_is_the_newest_message_at_or_before():
    out = hold_reference([1.0, 2.0, 3.0], [10.0, 20.0, 30.0], [0.5, 1.0, 1.5, 2.9, 3.0, 9.0])
    assert math.isnan(out[0])
    assert out[1:].tolist() == [10.0, 10.0, 20.0, 30.0, 30.0]


def test_section_metrics_one_row_per_present_section():
    t = np.arange(0.0, 6.0, 0.01)
    r = np.full(t.size, 20.0)
    y = np.where(t < 3.0, 19.0, 17.0)
    ids = np.where(t < 3.0, 0, 2)
    rows = section_metrics(t, r, y, ids, ['repetition 1', 'rest 1', 'repetition 2'])
    assert [m.label for m in rows] == ['repetition 1', 'repetition 2']
    assert [m.rmse_deg for m in rows] == pytest.approx([1.0, 3.0])
    table = format_metrics(rows)
    assert '| repetition 2 | 3.00 |' in table and 'n/a' in table
    assert metrics_dict(rows)[0]['lag_s'] is None


def test_bad_arrays_are_refused():
    with pytest.raises(ConfigError, match='equal length'):
        trajectory_metrics([0.0, 1.0], [1.0], [1.0, 2.0])
    with pytest.raises(ConfigError, match='finite'):
        trajectory_metrics([0.0, 1.0], [1.0, math.nan], [1.0, 2.0])
    with pytest.raises(ConfigError, match='increasing'):
        trajectory_metrics([1.0, 0.0], [1.0, 1.0], [1.0, 2.0])
    with pytest.raises(ConfigError, match='one entry per sample'):
        section_metrics([0.0, 1.0], [1.0, 1.0], [1.0, 2.0], [0], ['a'])


def test_running_segments_cut_by_section_profile_and_pauses():
    t = np.arange(12) * 0.1
    running = [1, 1, 1, 1, 0, 0, 1, 1, 1, 1, 1, 0]
    profile = [0, 0, 0, 0, 0, 0, 0, 0, 1, 1, 1, 1]
    section = [0, 0, 1, 1, 1, 1, 1, 1, 0, 0, -1, -1]
    segments = running_segments(t, running, profile, section)
    assert [(s.profile, s.section) for s in segments] == [(0, 0), (0, 1), (0, 1), (1, 0)]
    assert segments[0].start_s == 0.0 and segments[0].end_s == pytest.approx(0.2)
    assert segments[1].end_s == pytest.approx(0.4)  # the pause cuts it
    assert segments[3].start_s == pytest.approx(0.8) and segments[3].end_s == pytest.approx(1.0)
    with pytest.raises(ConfigError, match='equal length'):
        running_segments([0.0], [1, 1], [0], [0])
