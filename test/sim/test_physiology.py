# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The virtual person: calibration against Table 1, delays, fatigue, controllability."""

import dataclasses
import math

import numpy as np
import pytest

from wrist_fes.errors import ConfigError
from wrist_fes.identification.characteristics import ramp_characteristics, summarize
from wrist_fes.identification.ramp import run_ramp_trials
from wrist_fes.sim.physiology import SUBJECTS, VirtualWrist

# PAPER_NOTES.md, Table 1 (mean of ten ramp trials)
TABLE_1 = {
    'S1': {'max_flexion_deg': 64.5, 'rise_time_s': 2.48, 'pw_thresh_us': 153.0,
           'pw_sat_us': 277.0},
    'S2': {'max_flexion_deg': 60.91, 'rise_time_s': 2.14, 'pw_thresh_us': 164.0,
           'pw_sat_us': 271.0},
}
DT = 0.01


def _quiet(code):
    """Return the subject without involuntary movement or trial-to-trial variation."""
    return dataclasses.replace(SUBJECTS[code], tremor_deg=0.0, drift_nm=0.0, gain_sd=0.0,
                               threshold_sd_us=0.0)


def _run(wrist, pw_us, seconds):
    angles = []
    for _ in range(int(round(seconds / DT))):
        wrist.step(pw_us, DT)
        angles.append(wrist.angle_deg)
    return np.array(angles)


@pytest.mark.parametrize('code', ['S1', 'S2'])
def test_ramp_protocol_reproduces_table_1_within_10_percent(code):
    trials = run_ramp_trials(VirtualWrist(SUBJECTS[code], seed=0), trials=10, rest_s=30.0)
    summary = summarize([ramp_characteristics(t.t_s, t.pw_us, t.angle_deg) for t in trials])
    for name, paper in TABLE_1[code].items():
        mean, _ = summary[name]
        assert abs(mean - paper) <= 0.10 * paper, f'{code} {name}: {mean:.3f} vs paper {paper}'


def test_trials_vary_from_burst_to_burst():
    trials = run_ramp_trials(VirtualWrist(SUBJECTS['S1'], seed=1), trials=3, rest_s=5.0)
    peaks = [t.angle_deg.max() for t in trials]
    assert np.ptp(peaks) > 0.2


def test_same_seed_gives_the_same_person_and_another_seed_does_not():
    def trace(seed):
        wrist = VirtualWrist(SUBJECTS['S2'], seed=seed)
        return np.concatenate([_run(wrist, 0.0, 0.5), _run(wrist, 220.0, 1.5)])
    assert np.array_equal(trace(4), trace(4))
    assert not np.array_equal(trace(4), trace(5))


def test_ten_ramps_fatigue_the_muscle_visibly_but_modestly():
    wrist = VirtualWrist(_quiet('S1'), seed=0)
    trials = run_ramp_trials(wrist, trials=10, rest_s=30.0)
    peaks = np.array([t.angle_deg.max() for t in trials])
    decline = (peaks[0] - peaks[-1]) / peaks[0]
    assert 0.02 < decline < 0.15, f'max flexion {peaks[0]:.1f} -> {peaks[-1]:.1f} deg'
    assert wrist.fitness < 1.0


def test_fitness_recovers_at_rest_with_the_recovery_time_constant():
    profile = _quiet('S1')
    wrist = VirtualWrist(profile, seed=0)
    _run(wrist, 300.0, 20.0)
    _run(wrist, 0.0, 1.0)  # let activation fall to ~0
    deficit = 1.0 - wrist.fitness
    assert deficit > 0.05
    rest_s = profile.recovery_time_s
    _run(wrist, 0.0, rest_s)
    # Riener at rest: d(1 - mu)/dt = -(1 - mu)/T_rec
    assert 1.0 - wrist.fitness == pytest.approx(deficit * math.exp(-1.0), rel=0.05)


@pytest.mark.parametrize('code', ['S1', 'S2'])
def test_no_response_below_threshold_and_a_large_one_above(code):
    profile = SUBJECTS[code]
    wrist = VirtualWrist(profile, seed=2)
    rest = _run(wrist, 0.0, 1.0).mean()
    below = _run(wrist, profile.pw_threshold_us - 25.0, 5.0)
    assert np.max(np.abs(below - rest)) < 1.0
    _run(wrist, 0.0, 3.0)
    middle = 0.5 * (profile.pw_threshold_us + profile.pw_saturation_us)
    above = _run(wrist, middle, 5.0)
    assert above[-100:].mean() - rest > 20.0


def test_electromechanical_delay_holds_the_limb_still_after_the_first_pulse():
    profile = _quiet('S1')
    wrist = VirtualWrist(profile, seed=0)
    rest = wrist.angle_deg
    still = _run(wrist, 300.0, profile.emd_s - DT)
    assert np.max(np.abs(still - rest)) < 1e-9
    moving = _run(wrist, 300.0, 0.1)
    assert moving[-1] - rest > 0.05


def test_activation_rises_slower_than_it_falls():
    wrist = VirtualWrist(_quiet('S2'), seed=0)

    def time_to(level, pw_us):
        for k in range(1, 300):
            wrist.step(pw_us, DT)
            if (pw_us > 0) == (wrist.activation >= level):
                return k * DT
        raise AssertionError('activation never crossed the level')
    rise = time_to(0.63, 350.0)
    _run(wrist, 350.0, 1.0)
    fall = time_to(0.37, 0.0)
    assert fall < rise


def test_involuntary_movement_is_a_fraction_of_a_degree():
    wrist = VirtualWrist(SUBJECTS['S1'], seed=3)
    angles = _run(wrist, 0.0, 20.0)
    assert 0.03 < np.std(angles) < 0.3
    velocity = []
    for _ in range(200):
        wrist.step(0.0, DT)
        velocity.append(wrist.velocity_dps)
    assert np.std(velocity) > 0.5  # tremor moves the hand (8-12 Hz), the gyro sees it


@pytest.mark.parametrize('code', ['S1', 'S2'])
@pytest.mark.parametrize('reference', [30.0, 50.0])
def test_a_plain_pi_controller_holds_30_and_50_deg(code, reference):
    wrist = VirtualWrist(SUBJECTS[code], seed=7)
    rest = _run(wrist, 0.0, 1.0).mean()
    kp, ki, integral, errors = 1.5, 6.0, 0.0, []
    for _ in range(500):  # 10 s at 50 Hz
        error = reference - (wrist.angle_deg - rest)
        integral += error * 0.02
        pw = 130.0 + kp * error + ki * integral
        if not 0.0 <= pw <= 350.0:
            integral -= error * 0.02
            pw = min(350.0, max(0.0, pw))
        wrist.step(pw, DT)
        wrist.step(pw, DT)
        errors.append(error)
    steady = np.array(errors[-250:])  # the last 5 s
    assert math.sqrt(np.mean(steady ** 2)) <= 0.5


def test_step_rejects_negative_or_non_finite_inputs():
    wrist = VirtualWrist(SUBJECTS['S1'])
    for pw, dt in ((-1.0, DT), (math.nan, DT), (100.0, 0.0), (100.0, math.inf)):
        with pytest.raises(ConfigError):
            wrist.step(pw, dt)


@pytest.mark.parametrize('change', [{'pw_saturation_us': 100.0}, {'tau_rise_s': 0.0},
                                    {'fitness_min': 1.0}, {'inertia_kgm2': -1.0},
                                    {'emd_s': math.nan}])
def test_profile_rejects_impossible_parameters(change):
    with pytest.raises(ConfigError):
        dataclasses.replace(SUBJECTS['S1'], **change)


def test_resting_angle_is_near_horizontal():
    for profile in SUBJECTS.values():
        assert abs(VirtualWrist(profile).rest_angle_deg) < 10.0
