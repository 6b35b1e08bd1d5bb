# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The oscillation guard: hysteresis sign changes, growing error, escalation, settings."""

import math

import numpy as np
import pytest

from wrist_fes.control.oscillation import Action, OscillationGuard, OscillationSettings
from wrist_fes.errors import ConfigError

DT = 0.02


def _feed(guard, errors, reference=30.0, t0=0.0):
    """Feed errors at 50 Hz; return [(time, event)] of the events."""
    events = []
    for k, e in enumerate(errors):
        t = t0 + k * DT
        event = guard.update(t, reference, float(e))
        if event.action is not Action.NONE:
            events.append((t, event))
    return events


def _sine(amplitude, hz, seconds):
    t = np.arange(int(seconds / DT)) * DT
    return amplitude * np.sin(2.0 * math.pi * hz * t)


def test_sustained_oscillation_above_the_band_is_detected_in_bounded_time():
    guard = OscillationGuard(OscillationSettings(window_s=3.0, amplitude_deg=1.5,
                                                 sign_changes=4))
    events = _feed(guard, _sine(5.0, 3.3, 5.0))
    assert events[0][1].action is Action.REDUCE_GAINS and events[0][1].kind == 'oscillation'
    assert events[0][0] < 4 * 0.5 / 3.3 + 0.2  # four half periods and the first crossing
    assert events[1][1].action is Action.STOP


def test_oscillation_inside_the_band_tremor_and_noise_never_count():
    guard = OscillationGuard(OscillationSettings(amplitude_deg=1.5))
    rng = np.random.default_rng(0)
    errors = _sine(1.4, 3.0, 30.0) + _sine(0.06, 9.5, 30.0) + rng.normal(0, 0.02, 1500)
    assert _feed(guard, errors) == []


def test_a_damped_step_response_is_not_an_oscillation():
    guard = OscillationGuard()
    t = np.arange(500) * DT  # 30 deg step, 20 % overshoot, damping 0.45
    errors = 30.0 * np.exp(-3.0 * t) * np.cos(6.0 * t)
    assert _feed(guard, errors) == []


def test_sign_changes_older_than_the_window_are_forgotten():
    guard = OscillationGuard(OscillationSettings(window_s=1.0, sign_changes=3))
    slow = _sine(5.0, 0.4, 10.0)  # a sign change every 1.25 s: never 3 within 1 s
    assert _feed(guard, slow) == []


def test_growing_error_at_a_constant_reference_is_detected():
    guard = OscillationGuard(OscillationSettings(window_s=2.0, growth_deg=8.0))
    errors = np.concatenate([np.full(100, 0.5), np.linspace(0.5, 20.0, 150)])
    events = _feed(guard, errors)
    assert events and events[0][1].kind == 'growing error'
    assert 'grew from 0.5' in events[0][1].detail


def test_a_reference_step_is_not_a_growing_error():
    guard = OscillationGuard(OscillationSettings(window_s=2.0, growth_deg=8.0))
    assert _feed(guard, np.full(100, 0.2), reference=10.0) == []
    step = 30.0 * np.exp(-np.arange(200) * DT / 0.3)
    assert _feed(guard, step, reference=40.0, t0=2.0) == []


def test_escalation_is_never_undone_and_reset_keeps_the_count():
    guard = OscillationGuard(OscillationSettings(window_s=2.0, sign_changes=4))
    first = _feed(guard, _sine(5.0, 3.0, 1.0))
    assert [e.action for _, e in first] == [Action.REDUCE_GAINS]
    guard.reset()
    later = _feed(guard, _sine(5.0, 3.0, 1.0), t0=10.0)
    assert [e.action for _, e in later] == [Action.STOP]
    assert guard.events == 2


@pytest.mark.parametrize('field,value', [('window_s', 0.1), ('amplitude_deg', 0.0),
                                         ('sign_changes', 1), ('sign_changes', 2.5),
                                         ('growth_deg', math.nan), ('gain_factor', 1.0)])
def test_settings_reject_out_of_range_values_naming_the_key(field, value):
    with pytest.raises(ConfigError, match=f'oscillation.{field}'):
        OscillationSettings(**{field: value})


def test_settings_from_subject_values():
    from wrist_fes.storage.subject import paper_subject, validate
    values = validate(paper_subject('S1'))
    assert OscillationSettings.from_values(values) == OscillationSettings()
