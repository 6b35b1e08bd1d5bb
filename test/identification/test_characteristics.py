# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Table 1 characteristics of a ramp trial."""

import numpy as np
import pytest

from wrist_fes.errors import IdentificationError
from wrist_fes.identification.characteristics import ramp_characteristics, RampCharacteristics
from wrist_fes.identification.characteristics import summarize
from wrist_fes.identification.ramp import ramp_profile

PULSE_HZ = 50.0


def _trial(rest_deg=2.0, gain_deg=60.0, onset_us=150.0, full_us=270.0, baseline=50):
    """Return a lag-free trial whose angle is linear in pw between onset and full."""
    pw = np.concatenate([np.zeros(baseline), np.repeat(ramp_profile(), 2)])
    t = np.arange(1, pw.size + 1) / (2 * PULSE_HZ)
    frac = np.clip((pw - onset_us) / (full_us - onset_us), 0.0, 1.0)
    return t, pw, rest_deg + gain_deg * frac


def test_characteristics_of_a_linear_response_follow_the_definitions():
    onset, full, gain = 150.0, 270.0, 60.0
    chars = ramp_characteristics(*_trial(gain_deg=gain, onset_us=onset, full_us=full))
    span = full - onset
    assert chars.max_flexion_deg == pytest.approx(gain)
    # 5 % and 95 % of the linear span; the ramp climbs 50 us/s
    assert chars.pw_thresh_us == pytest.approx(onset + 0.05 * span, abs=1.0)
    assert chars.pw_sat_us == pytest.approx(onset + 0.95 * span, abs=1.0)
    assert chars.rise_time_s == pytest.approx(0.8 * span / 50.0, abs=0.02)


def test_characteristics_subtract_the_resting_angle():
    low = ramp_characteristics(*_trial(rest_deg=0.0))
    high = ramp_characteristics(*_trial(rest_deg=7.5))
    assert high.max_flexion_deg == pytest.approx(low.max_flexion_deg)
    assert high.pw_thresh_us == pytest.approx(low.pw_thresh_us)


def test_rise_time_ignores_the_descending_part():
    t, pw, angle = _trial()
    peak = int(np.argmax(pw))
    angle[peak:] = angle[peak]  # hold instead of falling: nothing ascending changes
    held = ramp_characteristics(t, pw, angle)
    assert held == ramp_characteristics(*_trial())


def test_trial_without_a_rise_is_rejected_as_electrode_off():
    t, pw, _ = _trial()
    with pytest.raises(IdentificationError, match='electrode off'):
        ramp_characteristics(t, pw, 3.0 + 0.5 * np.sin(t))


def test_trial_without_stimulation_is_rejected():
    t, pw, angle = _trial()
    with pytest.raises(IdentificationError, match='no ramp'):
        ramp_characteristics(t, np.zeros_like(pw), angle)


@pytest.mark.parametrize('mangle', ['short_angle', 'nan', 'time_back', '2d'])
def test_unusable_arrays_are_rejected(mangle):
    t, pw, angle = _trial()
    if mangle == 'short_angle':
        angle = angle[:-1]
    elif mangle == 'nan':
        angle[10] = np.nan
    elif mangle == 'time_back':
        t[20] = t[19]
    else:
        angle = np.vstack([angle, angle])
    with pytest.raises(IdentificationError):
        ramp_characteristics(t, pw, angle)


def test_summarize_gives_mean_and_sample_sd_per_field():
    chars = [RampCharacteristics(60.0, 2.0, 150.0, 270.0),
             RampCharacteristics(64.0, 3.0, 160.0, 280.0)]
    summary = summarize(chars)
    assert set(summary) == {'max_flexion_deg', 'rise_time_s', 'pw_thresh_us', 'pw_sat_us'}
    assert summary['max_flexion_deg'] == pytest.approx((62.0, np.std([60, 64], ddof=1)))
    assert summary['pw_sat_us'][0] == pytest.approx(275.0)


def test_summarize_of_one_trial_has_zero_sd_and_of_none_fails():
    assert summarize([RampCharacteristics(60.0, 2.0, 150.0, 270.0)])['rise_time_s'] == (2.0, 0.0)
    with pytest.raises(IdentificationError):
        summarize([])
