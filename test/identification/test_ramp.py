# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The paper's identification ramp and the ramp-protocol runner."""

import math

import numpy as np
import pytest

from wrist_fes.errors import ConfigError
from wrist_fes.identification.ramp import ramp_profile, run_ramp_trials


class RecordingWrist:
    """A stand-in wrist whose angle is the pulse width it last got (deg = us)."""

    def __init__(self) -> None:
        self.calls = []
        self.angle_deg = 0.0

    def step(self, pw_us: float, dt_s: float) -> None:
        self.calls.append((pw_us, dt_s))
        self.angle_deg = pw_us


def test_ramp_profile_default_rises_by_one_us_to_350_and_falls_back():
    ramp = ramp_profile()
    assert ramp.size == 701
    assert ramp[0] == 0.0 and ramp[-1] == 0.0
    assert int(np.argmax(ramp)) == 350 and ramp.max() == 350.0
    assert np.all(np.diff(ramp[:351]) == 1.0)
    assert np.all(np.diff(ramp[350:]) == -1.0)


def test_ramp_profile_takes_7_s_each_way_at_50_hz():
    ramp = ramp_profile()
    pulse_s = 1.0 / 50.0
    assert int(np.argmax(ramp)) * pulse_s == pytest.approx(7.0)
    assert (ramp.size - 1 - int(np.argmax(ramp))) * pulse_s == pytest.approx(7.0)


def test_ramp_profile_honours_peak_and_step():
    ramp = ramp_profile(peak_us=100.0, step_us=2.5)
    assert ramp.size == 2 * 40 + 1
    assert ramp.max() == 100.0
    assert np.allclose(np.abs(np.diff(ramp)), 2.5)


@pytest.mark.parametrize('peak,step', [(0.0, 1.0), (-5.0, 1.0), (351.0, 1.0),
                                       (math.nan, 1.0), (350.0, 0.0), (350.0, -1.0),
                                       (100.0, 200.0), (350.0, 3.0), (350.0, math.inf)])
def test_ramp_profile_rejects_bad_arguments_naming_the_value(peak, step):
    with pytest.raises(ConfigError) as err:
        ramp_profile(peak, step)
    assert 'peak_us' in str(err.value) or 'step_us' in str(err.value)


def test_run_ramp_trials_records_baseline_then_ramp_at_100_hz():
    wrist = RecordingWrist()
    trials = run_ramp_trials(wrist, trials=1, baseline_s=0.5)
    (trial,) = trials
    assert trial.t_s.size == 50 + 2 * 701
    assert np.allclose(np.diff(trial.t_s), 0.01)
    assert np.all(trial.pw_us[:50] == 0.0)
    assert np.array_equal(trial.pw_us[50::2], ramp_profile())
    assert np.array_equal(trial.pw_us[51::2], ramp_profile())
    assert np.array_equal(trial.angle_deg, trial.pw_us)
    assert all(dt == pytest.approx(0.01) for _, dt in wrist.calls)


def test_run_ramp_trials_rests_between_trials():
    wrist = RecordingWrist()
    run_ramp_trials(wrist, trials=3, rest_s=4.0, baseline_s=1.0)
    zeros_between = []
    run = 0
    for pw, dt in wrist.calls:
        if pw == 0.0:
            run += 1
        elif run:
            zeros_between.append(run * dt)
            run = 0
    # the ramp's first and last pulses are 0 us (20 ms each) on top of the rest
    assert zeros_between == pytest.approx([1.0 + 0.02, 0.02 + 4.0 + 0.02, 0.02 + 4.0 + 0.02])


@pytest.mark.parametrize('kwargs', [{'trials': 0}, {'trials': 1.5}, {'rest_s': -1.0},
                                    {'baseline_s': 0.0}, {'pulse_hz': 0.0},
                                    {'samples_per_pulse': 0}, {'rest_s': 0.5, 'trials': 2}])
def test_run_ramp_trials_rejects_bad_arguments(kwargs):
    with pytest.raises(ConfigError):
        run_ramp_trials(RecordingWrist(), **kwargs)
