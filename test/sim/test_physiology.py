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
from wrist_fes.sim.physiology import FATIGUE, SUBJECTS, VirtualWrist, with_fatigue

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


# --------------------------------------------------------------------------- fatigue presets

def _hold(wrist, reference_deg, seconds, kp=1.5, ki=6.0, offset_us=130.0):
    """Hold ``reference_deg`` by a PI plus offset on the true angle; return the pulse widths."""
    integral, pws = 0.0, []
    for _ in range(int(round(seconds / 0.02))):
        error = reference_deg - wrist.angle_deg
        pw = offset_us + kp * error + integral
        if 0.0 < pw < 350.0:
            integral += ki * error * 0.02
        pw = min(max(pw, 0.0), 350.0)
        wrist.step(pw, 0.02)
        pws.append(pw)
    return np.array(pws)


def test_with_fatigue_replaces_only_the_three_fatigue_fields():
    base = SUBJECTS['S1']
    tired = with_fatigue(base, 'session')
    assert (tired.fitness_min, tired.fatigue_time_s, tired.recovery_time_s) == (0.3, 70.0, 150.0)
    assert dataclasses.replace(tired, fitness_min=base.fitness_min,
                               fatigue_time_s=base.fatigue_time_s,
                               recovery_time_s=base.recovery_time_s) == base
    assert with_fatigue(base, 'mild') is base
    with pytest.raises(ConfigError, match='unknown: allowed mild, session'):
        with_fatigue(base, 'heavy')
    assert set(FATIGUE) == {'mild', 'session'}


@pytest.mark.parametrize('code', ['S1', 'S2'])
def test_session_fatigue_a_35_deg_hold_loses_about_40_percent_in_120_s(code):
    wrist = VirtualWrist(with_fatigue(SUBJECTS[code], 'session'), seed=0)
    pws = _hold(wrist, 35.0, 120.0)
    assert 0.33 <= 1.0 - wrist.fitness <= 0.47, f'fitness {wrist.fitness:.3f} after 120 s'
    assert abs(wrist.angle_deg - 35.0) < 1.5  # still reachable
    assert pws[-50:].mean() > pws[500:550].mean() + 15.0  # the pulse width climbs
    later = _hold(wrist, 35.0, 100.0)  # the integral restarts from 0: it climbs again
    assert later[-500:].min() == 350.0  # unreachable by 220 s: saturated
    assert wrist.angle_deg < 34.0


def test_session_fatigue_a_10_minute_session_loses_30_to_50_percent_and_recovers():
    wrist = VirtualWrist(with_fatigue(SUBJECTS['S1'], 'session'), seed=0)
    trials = run_ramp_trials(wrist, trials=5, rest_s=10.0)
    assert len(trials) == 5
    for k in range(20):  # tasks: a 20 s hold at 30 deg or three 40 deg moves, 5 s rest each
        if k % 2:
            _hold(wrist, 30.0, 20.0)
        else:
            for _ in range(3):
                _hold(wrist, 40.0, 2.0)
                _run(wrist, 0.0, 1.0)
        _run(wrist, 0.0, 5.0)
    assert 0.30 <= 1.0 - wrist.fitness <= 0.50, f'fitness {wrist.fitness:.3f} at the end'
    deficit = 1.0 - wrist.fitness
    _run(wrist, 0.0, 150.0)
    assert 1.0 - wrist.fitness == pytest.approx(deficit * math.exp(-1.0), rel=0.05)


def test_static_angle_is_where_a_constant_pulse_width_settles_and_falls_with_fatigue():
    wrist = VirtualWrist(_quiet('S1'), seed=0)
    assert wrist.static_angle_deg(0.0) == pytest.approx(wrist.rest_angle_deg, abs=0.01)
    angles = _run(wrist, 220.0, 3.0)  # the burst's gain is drawn when stimulation starts
    assert angles[-1] == pytest.approx(wrist.static_angle_deg(220.0), abs=0.2)
    tired = VirtualWrist(with_fatigue(_quiet('S1'), 'session'), seed=0)
    fresh_top = tired.static_angle_deg(277.0)
    _run(tired, 300.0, 60.0)
    assert tired.static_angle_deg(277.0) < fresh_top - 10.0
