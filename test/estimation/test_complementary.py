# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Unit tests of the complementary filter (paper Eq. 4-6) and its rest calibration."""

from dataclasses import replace
import math
import random

from hypothesis import given, settings, strategies as st
import pytest

from wrist_fes.errors import ConfigError
from wrist_fes.estimation.complementary import accel_angle_rad, FilterConfig, FilterState, run
from wrist_fes.estimation.complementary import Status, update
from wrist_fes.estimation.imu import ImuReading, STANDARD_GRAVITY
from wrist_fes.estimation.offsets import accel_offsets_from_arc, accel_offsets_from_flips
from wrist_fes.estimation.offsets import ArcAccumulator
from wrist_fes.estimation.rest import apply_calibration, BiasCalibrator, calibrate_at_rest
from wrist_fes.estimation.rest import CalibrationResult
from wrist_fes.sim.rig import VirtualRig

G = STANDARD_GRAVITY
DT = 0.01


def sample(t_s: float, angle_deg: float, rate_dps: float = 0.0, bias_dps: float = 0.0,
           g_scale: float = 1.0) -> ImuReading:
    """Return a reading of the project's axis convention at flexion ``angle_deg``."""
    th = math.radians(angle_deg)
    return ImuReading(t_s, (g_scale * G * math.sin(th), 0.0, g_scale * G * math.cos(th)),
                      (0.0, math.radians(rate_dps + bias_dps), 0.0))


def rest(t0: float, seconds: float, angle_deg: float, bias_dps: float = 0.0):
    """Return readings at rest for ``seconds`` from ``t0`` at 100 Hz."""
    return [sample(t0 + k * DT, angle_deg, bias_dps=bias_dps)
            for k in range(int(round(seconds / DT)))]


def settle(config: FilterConfig, angle_deg: float, seconds: float = 5.0,
           bias_dps: float = 0.0):
    """Run the filter at rest and return its final state and outputs."""
    return run(config, rest(0.0, seconds, angle_deg, bias_dps))


@pytest.mark.parametrize('angle_deg', [-60.0, -20.0, 0.0, 15.0, 45.0, 80.0])
def test_static_angle_equals_accelerometer_tilt(angle_deg):
    state, outs = settle(FilterConfig(), angle_deg, seconds=1.0)
    assert outs[0].status is Status.INITIALISED
    assert all(o.valid for o in outs)
    assert outs[0].angle_deg == pytest.approx(angle_deg, abs=1e-9)
    assert outs[-1].angle_deg == pytest.approx(angle_deg, abs=1e-9)


def test_first_sample_initialises_from_accelerometer_not_zero():
    state, out = update(FilterConfig(), FilterState(), sample(3.0, 25.0))
    assert out.status is Status.INITIALISED and out.valid
    assert out.angle_deg == pytest.approx(25.0, abs=1e-9)
    assert state.initialised and state.last_t_s == 3.0


@pytest.mark.parametrize('alpha', [0.90, 0.95, 0.98])
def test_accelerometer_step_decays_with_alpha_per_sample(alpha):
    config = FilterConfig(alpha=alpha)
    state, _ = settle(config, 0.0, seconds=0.1)
    t0 = 0.1
    errors = []
    for k in range(1, 400):
        state, out = update(config, state, sample(t0 + k * DT, 30.0))
        errors.append(30.0 - out.angle_deg)
    # Eq. 4 with a constant theta_acc: the error shrinks by alpha each sample.
    for k in (1, 10, 50):
        assert errors[k - 1] == pytest.approx(30.0 * alpha ** k, rel=1e-9)
    # ... which is a first-order lag with time constant alpha * dt / (1 - alpha).
    t_e = next(k for k, e in enumerate(errors, start=1) if e <= 30.0 / math.e) * DT
    assert t_e == pytest.approx(config.time_constant_s, abs=1.5 * DT)


def test_time_constant_of_default_config_is_paper_value():
    assert FilterConfig().time_constant_s == pytest.approx(0.95 * 0.01 / 0.05)


@pytest.mark.parametrize('sign', [1, -1])
def test_consistent_gyro_and_accelerometer_track_a_ramp_exactly(sign):
    config = FilterConfig(sign=sign)
    state = FilterState()
    worst = 0.0
    for k in range(250):
        angle = -20.0 + 40.0 * k * DT  # 40 deg/s, up to 80 deg
        r = sample(k * DT, angle, rate_dps=40.0)
        if sign < 0:  # the sensor mounted the other way round: x and the gyro flip
            r = ImuReading(r.t_s, (-r.accel[0], r.accel[1], r.accel[2]),
                           (r.gyro[0], -r.gyro[1], r.gyro[2]))
        state, out = update(config, state, r)
        worst = max(worst, abs(out.angle_deg - angle))
        assert out.rate_dps == pytest.approx(40.0)
    assert worst < 1e-9


def test_gyro_sign_lets_a_right_handed_sensor_track_a_ramp():
    # A physical right-handed MPU6050 reads ax = +g sin(theta) with gy = -dtheta/dt
    # for our axes: gyro_sign=-1 makes the two agree again.
    config = FilterConfig(gyro_sign=-1)
    state = FilterState()
    worst = 0.0
    for k in range(250):
        angle = -20.0 + 40.0 * k * DT
        r = sample(k * DT, angle, rate_dps=40.0)
        r = ImuReading(r.t_s, r.accel, (r.gyro[0], -r.gyro[1], r.gyro[2]))
        state, out = update(config, state, r)
        worst = max(worst, abs(out.angle_deg - angle))
    assert worst < 1e-9
    with pytest.raises(ConfigError, match='gyro_sign'):
        FilterConfig(gyro_sign=0)


def test_gyro_sign_error_would_show_as_lag():
    # The same ramp with the gyro axis read backwards lags far behind: the test above
    # therefore checks the gyro's sign and axis, not only the accelerometer.
    config = FilterConfig()
    state = FilterState()
    for k in range(300):
        r = sample(k * DT, 40.0 * k * DT, rate_dps=-40.0)
        state, out = update(config, state, r)
    assert abs(out.angle_deg - 40.0 * 299 * DT) > 10.0


@pytest.mark.parametrize('bias_dps', [-3.0, 1.0, 5.0])
def test_gyro_bias_shifts_rest_angle_by_bias_times_time_constant(bias_dps):
    config = FilterConfig()
    _, outs = settle(config, 10.0, seconds=5.0, bias_dps=bias_dps)
    # Fixed point of Eq. 4 with theta_acc constant: error = bias * alpha * dt / (1 - alpha).
    assert outs[-1].angle_deg - 10.0 == pytest.approx(bias_dps * config.time_constant_s,
                                                      rel=1e-6)


def test_calibration_removes_bias_and_tares_rest_angle():
    config = FilterConfig()
    readings = rest(0.0, 2.0, 7.0, bias_dps=4.0)
    calibrator = BiasCalibrator(config, 2.0)
    state = FilterState()
    for r in readings:
        calibrator.add(r)
        state, _ = update(config, state, r)
    result = calibrator.evaluate()
    assert result.ok, result.reason
    assert result.bias_dps == pytest.approx(4.0)
    assert result.tare_deg == pytest.approx(7.0)
    state = apply_calibration(state, result)
    assert state.angle_deg == pytest.approx(0.0, abs=1e-9)
    # Flex by 30 deg over 1 s, then hold: the output reads 30 deg, bias gone.
    t = readings[-1].t_s
    for k in range(1, 101):
        state, out = update(config, state, sample(t + k * DT, 7.0 + 0.3 * k, 30.0, 4.0))
    assert out.angle_deg == pytest.approx(30.0, abs=1e-6)
    assert out.rate_dps == pytest.approx(30.0)
    for k in range(101, 600):
        state, out = update(config, state, sample(t + k * DT, 37.0, 0.0, 4.0))
    assert out.angle_deg == pytest.approx(30.0, abs=1e-6)


def test_calibration_with_datasheet_noise_estimates_bias_within_noise():
    rng = random.Random(7)
    sigma_a = 400e-6 * G * math.sqrt(44.0)  # MPU6050 accel noise over the DLPF band
    sigma_w = math.radians(0.005) * math.sqrt(44.0)
    bias = math.radians(-2.5)
    calibrator = BiasCalibrator(FilterConfig(), 2.0)
    for k in range(201):
        calibrator.add(ImuReading(k * DT, (rng.gauss(0, sigma_a), rng.gauss(0, sigma_a),
                                           G + rng.gauss(0, sigma_a)),
                                  (rng.gauss(0, sigma_w), bias + rng.gauss(0, sigma_w),
                                   rng.gauss(0, sigma_w))))
    result = calibrator.evaluate()
    assert result.ok, result.reason
    assert abs(result.bias_rad_s - bias) < 4 * sigma_w / math.sqrt(201)
    assert abs(result.tare_deg) < 4 * math.degrees(sigma_a / G) / math.sqrt(201)


def test_calibrator_refuses_when_gyro_rate_varies():
    config = FilterConfig()
    calibrator = BiasCalibrator(config, 1.0)
    for k in range(101):  # a 2 Hz, +-30 deg/s wobble with the accelerometer at rest
        calibrator.add(sample(k * DT, 0.0, rate_dps=30.0 * math.sin(4 * math.pi * k * DT)))
    result = calibrator.evaluate()
    assert not result.ok
    assert 'gyro rate' in result.reason and 'rest_rate_threshold_dps' in result.reason
    assert result.rate_dev_dps == pytest.approx(30.0, rel=0.05)


def test_calibrator_refuses_when_acceleration_magnitude_is_off():
    calibrator = BiasCalibrator(FilterConfig(), 1.0)
    for k in range(101):
        calibrator.add(sample(k * DT, 0.0, g_scale=1.0 + 0.3 * math.sin(k)))
    result = calibrator.evaluate()
    assert not result.ok
    assert 'acceleration magnitude' in result.reason
    assert 'rest_accel_threshold_g' in result.reason
    assert result.accel_dev_g > FilterConfig().rest_accel_threshold_g


def test_calibrator_refuses_slow_steady_rotation_that_the_gyro_mistakes_for_bias():
    calibrator = BiasCalibrator(FilterConfig(), 1.0)
    for k in range(101):  # 5 deg/s steady: constant gyro, drifting tilt
        calibrator.add(sample(k * DT, 5.0 * k * DT, rate_dps=5.0))
    result = calibrator.evaluate()
    assert not result.ok
    assert 'tilt drifts' in result.reason and 'rest_drift_threshold_dps' in result.reason
    assert result.tilt_rate_dps == pytest.approx(5.0, rel=0.05)


def test_constant_accelerometer_offset_is_not_motion():
    calibrator = BiasCalibrator(FilterConfig(), 1.0)
    for k in range(101):  # |a| = 1.2 g throughout: an offset, not a movement
        calibrator.add(sample(k * DT, 3.0, g_scale=1.2))
    result = calibrator.evaluate()
    assert result.ok, result.reason
    assert result.tare_deg == pytest.approx(3.0)


@pytest.mark.parametrize('seed', [0, 1, 2])
def test_defaults_accept_the_virtual_subjects_resting_tremor(seed):
    rig = VirtualRig(subject='S1', seed=seed)
    rig.rest(1.0)
    calibrator = BiasCalibrator(FilterConfig(), 2.0)
    for r in rig.rest(2.0):
        calibrator.add(r)
    result = calibrator.evaluate()
    assert result.ok, result.reason
    assert result.rate_dev_dps > 1.0  # the tremor is there ...
    assert result.bias_dps == pytest.approx(rig.imu.gyro_bias_dps[1], abs=0.3)  # ... averages


def test_calibrator_refuses_until_window_is_full_and_gap_empties_it():
    calibrator = BiasCalibrator(FilterConfig(), 1.0)
    for r in rest(0.0, 0.5, 0.0):
        calibrator.add(r)
    assert not calibrator.evaluate().ok
    assert 'not enough rest data' in calibrator.evaluate().reason
    for r in rest(0.5, 0.6, 0.0):
        calibrator.add(r)
    assert calibrator.evaluate().ok
    assert calibrator.covered_s == pytest.approx(1.0, abs=DT)
    calibrator.add(sample(10.0, 0.0))  # a gap: rest is no longer proven
    assert calibrator.covered_s == pytest.approx(DT)
    assert not calibrator.evaluate().ok


def test_calibrator_ignores_nonfinite_and_duplicate_samples():
    calibrator = BiasCalibrator(FilterConfig(), 0.5)
    for r in rest(0.0, 0.6, 3.0, bias_dps=1.0):
        calibrator.add(r)
        calibrator.add(r)  # duplicate stamp
        calibrator.add(ImuReading(r.t_s + 0.001, (math.nan, 0.0, G), (0.0, 0.0, 0.0)))
    result = calibrator.evaluate()
    assert result.ok, result.reason
    assert result.bias_dps == pytest.approx(1.0)
    assert result.n_samples == 50


def test_apply_calibration_rejects_a_refusal():
    with pytest.raises(ConfigError, match='refused'):
        apply_calibration(FilterState(), CalibrationResult(False, 'wrist is moving'))


@pytest.mark.parametrize('dt', [0.0, -0.005, -1.0])
def test_zero_negative_or_duplicate_dt_is_dropped_and_counted(dt):
    config = FilterConfig()
    state, _ = settle(config, 20.0, seconds=0.5)
    before = state
    state, out = update(config, state, sample(before.last_t_s + dt, 60.0, rate_dps=100.0))
    assert out.status is Status.DROPPED_DT and not out.valid
    assert state.theta_rad == before.theta_rad and state.last_t_s == before.last_t_s
    assert state.counters.dropped_dt == 1
    assert out.angle_deg == pytest.approx(20.0)


def test_gap_longer_than_five_periods_reinitialises_from_accelerometer():
    config = FilterConfig()
    state, _ = settle(config, 20.0, seconds=0.5, bias_dps=30.0)  # biased: theta != 20
    assert abs(state.angle_deg - 20.0) > 1.0
    t = state.last_t_s
    kept, out = update(config, state, sample(t + 4.5 * DT, 20.0, bias_dps=30.0))
    assert out.status is Status.OK
    state, out = update(config, state, sample(t + 5.5 * DT, -10.0, bias_dps=30.0))
    assert out.status is Status.REINITIALISED and out.valid
    assert out.angle_deg == pytest.approx(-10.0, abs=1e-9)
    assert state.counters.reinitialised == 1


@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
@pytest.mark.parametrize('field', range(7))
def test_nonfinite_value_anywhere_is_rejected_and_keeps_state(field, bad):
    config = FilterConfig()
    state, _ = settle(config, 12.0, seconds=0.3)
    good = sample(state.last_t_s + DT, 50.0, rate_dps=20.0)
    values = [good.t_s, *good.accel, *good.gyro]
    values[field] = bad
    reading = ImuReading(values[0], tuple(values[1:4]), tuple(values[4:7]))
    new, out = update(config, state, reading)
    assert out.status is Status.REJECTED_NONFINITE and not out.valid
    assert math.isfinite(out.angle_deg) and math.isfinite(out.t_s)
    assert out.angle_deg == pytest.approx(12.0)
    assert new.theta_rad == state.theta_rad and new.last_t_s == state.last_t_s
    assert new.counters.rejected_nonfinite == 1


def test_gyro_beyond_full_scale_is_rejected():
    config = FilterConfig()
    state, _ = settle(config, 0.0, seconds=0.2)
    new, out = update(config, state, sample(state.last_t_s + DT, 0.0, rate_dps=2500.0))
    assert out.status is Status.REJECTED_RANGE and not out.valid
    assert new.theta_rad == state.theta_rad


def test_short_accel_norm_excursion_runs_on_gyro_only():
    config = FilterConfig(accel_norm_timeout_s=0.5)
    state, _ = settle(config, 0.0, seconds=0.5)
    t = state.last_t_s
    for k in range(1, 21):  # 0.2 s of 1.5 g while flexing at 50 deg/s
        state, out = update(config, state, sample(t + k * DT, 0.5 * k, 50.0, g_scale=1.5))
        assert out.status is Status.GYRO_ONLY and out.valid
    assert out.angle_deg == pytest.approx(10.0, abs=1e-9)
    state, out = update(config, state, sample(t + 21 * DT, 10.0))
    assert out.status is Status.OK
    assert state.counters.gyro_only == 20


def test_long_accel_norm_excursion_invalidates_then_reinitialises():
    config = FilterConfig(accel_norm_timeout_s=0.3)
    state, _ = settle(config, 0.0, seconds=0.5)
    t = state.last_t_s
    statuses = []
    for k in range(1, 61):
        state, out = update(config, state, sample(t + k * DT, 0.0, g_scale=0.5))
        statuses.append(out.status)
    assert statuses[:30] == [Status.GYRO_ONLY] * 30  # up to 0.3 s after the first bad one
    assert set(statuses[31:]) == {Status.REJECTED_ACCEL_NORM}
    assert state.counters.rejected_accel_norm == statuses.count(Status.REJECTED_ACCEL_NORM)
    state, out = update(config, state, sample(t + 61 * DT, 25.0))
    assert out.status is Status.REINITIALISED
    assert out.angle_deg == pytest.approx(25.0, abs=1e-9)


def test_first_sample_with_bad_norm_does_not_initialise():
    config = FilterConfig()
    state, out = update(config, FilterState(), sample(0.0, 30.0, g_scale=2.0))
    assert out.status is Status.REJECTED_ACCEL_NORM and not state.initialised
    state, out = update(config, state, sample(DT, 30.0))
    assert out.status is Status.INITIALISED
    assert out.angle_deg == pytest.approx(30.0)


def test_accel_offsets_from_flips_recover_offsets_despite_mounting_roll():
    offset = (0.021, -0.013, 0.047)  # g
    roll = math.radians(1.5)

    def pose(fx: float, fz: float):
        return tuple(G * (f + o) for f, o in zip(
            (fx, fz * math.sin(roll), fz * math.cos(roll)), offset))

    found = accel_offsets_from_flips(z_up=pose(0.0, 1.0), z_down=pose(0.0, -1.0),
                                     x_up=pose(1.0, 0.0), x_down=pose(-1.0, 0.0))
    assert found == pytest.approx(offset, abs=1e-12)


def test_accel_offsets_are_removed_before_eq5():
    offset = (0.02, 0.0, -0.04)
    th = math.radians(50.0)
    reading = ImuReading(0.0, (G * (math.sin(th) + offset[0]), 0.0,
                               G * (math.cos(th) + offset[2])), (0.0, 0.0, 0.0))
    _, raw = update(FilterConfig(), FilterState(), reading)
    _, fixed = update(FilterConfig(accel_offset_g=offset), FilterState(), reading)
    assert abs(raw.angle_deg - 50.0) > 1.0  # what an uncalibrated sensor costs at 50 deg
    assert fixed.angle_deg == pytest.approx(50.0, abs=1e-9)
    kept = replace(FilterConfig(accel_offset_g=offset), alpha=0.9)
    assert kept.accel_offset_si == pytest.approx(tuple(G * o for o in offset))


def test_other_axes_are_selectable():
    config = FilterConfig(accel_axis='y', gyro_axis='x')
    th = math.radians(33.0)
    assert math.degrees(accel_angle_rad(config, (0.0, G * math.sin(th), G * math.cos(th)))) \
        == pytest.approx(33.0)
    state, out = update(config, FilterState(),
                        ImuReading(0.0, (0.0, G * math.sin(th), G * math.cos(th)),
                                   (0.3, 0.0, 0.0)))
    assert out.rate_dps == pytest.approx(math.degrees(0.3))


@pytest.mark.parametrize('field,value', [
    ('alpha', 0.0), ('alpha', 1.0), ('alpha', 1.5), ('alpha', math.nan), ('alpha', 'x'),
    ('nominal_dt_s', 0.0), ('accel_axis', 'w'), ('gyro_axis', 'x'), ('sign', 0),
    ('sign', 2), ('sign', True), ('sign', 1.0), ('gap_factor', 1.0),
    ('accel_norm_tolerance_g', 0.0), ('accel_norm_timeout_s', -1.0),
    ('rest_accel_threshold_g', 0.0), ('rest_rate_threshold_dps', -2.0),
    ('rest_drift_threshold_dps', 0.0), ('accel_offset_g', (0.3, 0.0, 0.0)),
    ('accel_offset_g', (0.0, 0.0)), ('accel_offset_g', (math.nan, 0.0, 0.0)),
])
def test_config_rejects_bad_value_naming_it(field, value):
    with pytest.raises(ConfigError, match=field):
        FilterConfig(**{field: value})


def test_config_error_states_allowed_range():
    with pytest.raises(ConfigError, match=r'alpha=1\.5 is out of range: allowed \(0, 1\)'):
        FilterConfig(alpha=1.5)


@pytest.mark.parametrize('seconds', [0.0, -1.0, 61.0])
def test_calibrator_rejects_bad_duration(seconds):
    with pytest.raises(ConfigError, match='calibration_s'):
        BiasCalibrator(FilterConfig(), seconds)


ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)
READING = st.builds(ImuReading, ANY_FLOAT, st.tuples(ANY_FLOAT, ANY_FLOAT, ANY_FLOAT),
                    st.tuples(ANY_FLOAT, ANY_FLOAT, ANY_FLOAT))
PLAUSIBLE = st.floats(-30.0, 30.0)
NEAR_READING = st.builds(
    lambda k, a, w: ImuReading(k * DT, a, w),
    st.integers(-5, 500), st.tuples(PLAUSIBLE, PLAUSIBLE, PLAUSIBLE),
    st.tuples(PLAUSIBLE, PLAUSIBLE, PLAUSIBLE))


@settings(max_examples=150, deadline=None)
@given(st.lists(st.one_of(READING, NEAR_READING), max_size=40))
def test_arbitrary_inputs_never_raise_nor_produce_nan(readings):
    config = FilterConfig()
    calibrator = BiasCalibrator(config, 0.05)
    state = FilterState()
    for reading in readings:
        calibrator.add(reading)
        state, out = update(config, state, reading)
        assert math.isfinite(out.angle_deg) and math.isfinite(out.rate_dps)
        assert math.isfinite(out.t_s) and math.isfinite(state.theta_rad)
        if out.valid:
            assert reading.is_finite()
        result = calibrator.evaluate()
        if result.ok:
            assert math.isfinite(result.bias_rad_s) and math.isfinite(result.tare_rad)
            state = apply_calibration(state, result)


@settings(max_examples=100, deadline=None)
@given(st.floats(-85.0, 85.0), st.floats(-300.0, 300.0), st.floats(0.5, 0.999))
def test_flipped_mounting_with_sign_minus_one_reads_the_same(angle_deg, rate_dps, alpha):
    plus, minus = FilterConfig(alpha=alpha), FilterConfig(alpha=alpha, sign=-1)
    sp, sm = FilterState(), FilterState()
    for k in range(3):
        r = sample(k * DT, angle_deg + k, rate_dps)
        flipped = ImuReading(r.t_s, (-r.accel[0], r.accel[1], r.accel[2]),
                             (r.gyro[0], -r.gyro[1], r.gyro[2]))
        sp, op = update(plus, sp, r)
        sm, om = update(minus, sm, flipped)
        assert om.angle_deg == pytest.approx(op.angle_deg, abs=1e-9)
        assert om.rate_dps == pytest.approx(op.rate_dps, abs=1e-9)


# --- accelerometer offsets from the flexion arc ---------------------------------------

ARC_OFFSET = (0.021, 0.0, -0.037)  # g: x, (y not observable), z


def arc_session(offset=ARC_OFFSET, scale: float = 1.0, peak_deg: float = 70.0,
                rate_dps: float = 10.0, ramps: int = 3, noise_g: float = 0.0,
                tremor_deg: float = 0.0, radius_m: float = 0.07, seed: int = 1):
    """
    Return readings of rest, ``ramps`` slow flexions 0 -> peak -> 0 deg, rest (100 Hz).

    The accelerometer reads ``scale`` times gravity plus the hand's tangential and
    centripetal acceleration at ``radius_m``, plus ``offset`` (g) and white noise; an
    optional 9.5 Hz tremor of ``tremor_deg`` rides on the angle.
    """
    rng = random.Random(seed)
    angles = [0.0] * 200
    for _ in range(ramps):
        n = int(round(peak_deg / rate_dps / DT))
        angles += [peak_deg * k / n for k in range(n)] + [peak_deg] * 100
        angles += [peak_deg * (1.0 - k / n) for k in range(n)] + [0.0] * 200
    w = 2.0 * math.pi * 9.5
    out = []
    for k, base in enumerate(angles):
        t = k * DT
        th = math.radians(base + tremor_deg * math.sin(w * t))
        prev, nxt = angles[max(k - 1, 0)], angles[min(k + 1, len(angles) - 1)]
        rate = math.radians((nxt - prev) / (2 * DT) + tremor_deg * w * math.cos(w * t))
        acc = math.radians((nxt - 2 * base + prev) / DT ** 2 - tremor_deg * w * w
                           * math.sin(w * t))
        fx = scale * math.sin(th) + radius_m * rate * rate / G
        fz = scale * math.cos(th) - radius_m * acc / G
        out.append(ImuReading(t, tuple(G * (f + o + rng.gauss(0.0, noise_g))
                                       for f, o in zip((fx, 0.0, fz), offset)),
                              (0.0, rate, 0.0)))
    return out


def accumulate(readings, **kwargs) -> ArcAccumulator:
    arc = ArcAccumulator(FilterConfig(), **kwargs)
    for r in readings:
        arc.add(r)
    return arc


@pytest.mark.parametrize('scale', [0.97, 1.0, 1.03])
def test_arc_fit_recovers_offsets_with_noise_tremor_and_scale_error(scale):
    readings = arc_session(scale=scale, noise_g=0.0027, tremor_deg=0.07)  # MPU6050 noise
    fit = accumulate(readings).fit()
    assert fit.ok, fit.reason
    assert abs(fit.offset_g[0] - ARC_OFFSET[0]) < 0.003
    assert abs(fit.offset_g[2] - ARC_OFFSET[2]) < 0.003
    assert fit.offset_g[1] == 0.0
    assert fit.radius_g == pytest.approx(scale, abs=0.004)
    assert fit.span_deg == pytest.approx(70.0, abs=3.0)
    assert fit.residual_g < 0.002


@pytest.mark.parametrize('scale', [0.97, 1.03])
def test_free_radius_fit_is_exact_on_a_scaled_circle(scale):
    pts = [tuple(G * v for v in (scale * math.sin(th) + ARC_OFFSET[0], 0.0,
                                 scale * math.cos(th) + ARC_OFFSET[2]))
           for th in (math.radians(a) for a in range(0, 61))]
    fit = accel_offsets_from_arc(FilterConfig(), pts, out_of_plane_offset_g=0.004)
    assert fit.ok, fit.reason
    assert fit.offset_g == pytest.approx((ARC_OFFSET[0], 0.004, ARC_OFFSET[2]), abs=1e-9)
    assert fit.radius_g == pytest.approx(scale, abs=1e-9)
    assert fit.span_deg == pytest.approx(60.0, abs=1e-6)
    # A fit with the radius fixed at 1 g would be wrong by about the scale error:
    # the offsets it implies put these points 30 mg off a unit circle.
    assert abs(fit.radius_g - 1.0) > 0.02


def test_tremor_without_smoothing_would_bias_the_fit():
    # The same session with a 1-sample "moving average" keeps the tremor's acceleration.
    readings = arc_session(tremor_deg=0.3)
    smoothed = accumulate(readings).fit()
    raw = accumulate(readings, smooth_s=0.02, max_angular_accel_dps2=1e5).fit()
    assert smoothed.ok, smoothed.reason
    err = max(abs(smoothed.offset_g[0] - ARC_OFFSET[0]), abs(smoothed.offset_g[2]
                                                             - ARC_OFFSET[2]))
    err_raw = max(abs(raw.offset_g[0] - ARC_OFFSET[0]), abs(raw.offset_g[2] - ARC_OFFSET[2]))
    assert err < 0.003 and err_raw > 2 * err


def test_arc_fit_refuses_a_short_arc_naming_the_span():
    fit = accumulate(arc_session(peak_deg=20.0)).fit()
    assert not fit.ok and not fit.enough_arc
    assert fit.reason.startswith('not enough arc: span 2')
    assert 'need at least 30 deg' in fit.reason


def test_arc_fit_refuses_too_few_samples():
    pts = [(G * math.sin(th), 0.0, G * math.cos(th))
           for th in (math.radians(a) for a in range(0, 60, 6))]
    fit = accel_offsets_from_arc(FilterConfig(), pts)
    assert not fit.ok and not fit.enough_arc
    assert fit.reason.startswith('not enough arc samples: 10 points, need at least 20')
    assert not accumulate([]).fit().ok


def test_arc_fit_refuses_an_implausible_radius():
    fit = accumulate(arc_session(scale=1.15, offset=(0.0, 0.0, 0.0))).fit()
    assert not fit.ok and fit.enough_arc
    assert 'fitted radius 1.1' in fit.reason and '0.9 to 1.1 g' in fit.reason
    assert fit.radius_g == pytest.approx(1.15, abs=0.005)


def test_arc_fit_refuses_points_off_a_circle():
    rng = random.Random(3)
    pts = [(G * (math.sin(th) + rng.gauss(0, 0.02)), 0.0, G * (math.cos(th) + rng.gauss(0, 0.02)))
           for th in (math.radians(a / 2) for a in range(0, 140))]
    fit = accel_offsets_from_arc(FilterConfig(), pts)
    assert not fit.ok and fit.enough_arc
    assert 'fit residual' in fit.reason and 'above 5 mg' in fit.reason


def test_arc_fit_refuses_offsets_outside_the_parameter_range():
    pts = [(G * (math.sin(th) + 0.25), 0.0, G * math.cos(th))
           for th in (math.radians(a) for a in range(0, 61))]
    fit = accel_offsets_from_arc(FilterConfig(), pts)
    assert not fit.ok
    assert 'offset x = +0.250 g is out of range: allowed [-0.2, 0.2] g' in fit.reason


def test_arc_accumulator_rejects_fast_movement():
    w = 2.0 * math.pi * 1.5  # a 1.5 Hz, +-20 deg swing: far above the rate gates
    readings = [ImuReading(k * DT, (G * math.sin(math.radians(20.0 * math.sin(w * k * DT))),
                                    0.0, G * math.cos(math.radians(20.0 * math.sin(w * k * DT)))),
                           (0.0, math.radians(20.0 * w * math.cos(w * k * DT)), 0.0))
                for k in range(1000)]
    arc = accumulate(readings)
    assert arc.n_rejected_motion > 0.9 * (arc.n_kept + arc.n_rejected_motion)


def test_arc_accumulator_memory_stays_bounded_over_a_long_session():
    arc = ArcAccumulator(FilterConfig(), bin_deg=2.0, bin_memory=50)
    rng = random.Random(5)
    angle = 0.0
    for k in range(60000):  # 10 min at 100 Hz of a slow random walk over +-170 deg
        angle = max(-170.0, min(170.0, angle + rng.uniform(-0.1, 0.1)))
        th = math.radians(angle)
        arc.add(ImuReading(k * DT, (G * math.sin(th), 0.0, G * math.cos(th)), (0.0, 0.0, 0.0)))
    assert 0 < arc.n_bins <= 180
    assert len(arc._window) == arc.window_n
    assert max(arc.weights()) <= 50.0
    assert arc.n_kept > 50000


def test_arc_accumulator_ignores_nonfinite_and_gaps_restart_the_average():
    arc = ArcAccumulator(FilterConfig())
    for r in rest(0.0, 1.0, 10.0):
        arc.add(r)
    kept = arc.n_kept
    arc.add(ImuReading(1.0, (math.nan, 0.0, G), (0.0, 0.0, 0.0)))
    for r in rest(1.01, 0.2, 10.0):  # fewer than a window: nothing new is kept
        arc.add(r)
    assert arc.n_kept == kept
    assert len(arc._window) == 20


@pytest.mark.parametrize('field,value', [('smooth_s', 0.0), ('bin_deg', 20.0),
                                         ('max_rate_dps', 0.0), ('norm_tolerance_g', 2.0)])
def test_arc_accumulator_rejects_bad_settings_naming_them(field, value):
    with pytest.raises(ConfigError, match=field):
        ArcAccumulator(FilterConfig(), **{field: value})


def _session_with_rest_window(readings, config=FilterConfig()):
    calibrator = BiasCalibrator(config, 2.0)
    arc = ArcAccumulator(config)
    state = FilterState()
    for r in readings:
        calibrator.add(r)
        arc.add(r)
        state, _ = update(config, state, r)
    return calibrator, arc, state


def _hold(config, state, t0, angle_deg, seconds=3.0, offset=ARC_OFFSET):
    th = math.radians(angle_deg)
    for k in range(int(seconds / DT)):
        state, out = update(config, state, ImuReading(
            t0 + k * DT, (G * (math.sin(th) + offset[0]), 0.0, G * (math.cos(th) + offset[2])),
            (0.0, 0.0, 0.0)))
    return state, out


def test_calibrate_at_rest_applies_arc_offsets_and_keeps_rest_at_zero():
    readings = arc_session(noise_g=0.0027, tremor_deg=0.07)
    calibrator, arc, state = _session_with_rest_window(readings)
    done = calibrate_at_rest(FilterConfig(), calibrator, arc)
    assert done.ok and done.arc_applied, done.arc_note
    assert done.config.accel_offset_g == done.arc.offset_g
    assert 'accel offsets from the arc applied: x +2' in done.arc_note
    state = apply_calibration(state, done.calibration)
    assert state.angle_deg == pytest.approx(0.0, abs=1e-9)
    t = readings[-1].t_s + DT
    _, out = _hold(done.config, state, t, 0.0)
    assert out.angle_deg == pytest.approx(0.0, abs=0.05)
    _, out = _hold(done.config, state, t, 50.0)
    assert out.angle_deg == pytest.approx(50.0, abs=0.3)
    # ... where the same calibration without the arc offsets is off by over a degree:
    plain = calibrate_at_rest(FilterConfig(), calibrator, None)
    assert not plain.arc_applied and plain.arc_note == 'arc offsets off'
    _, out = _hold(plain.config, apply_calibration(state, plain.calibration), t, 50.0)
    assert abs(out.angle_deg - 50.0) > 1.0


def test_calibrate_at_rest_keeps_bench_offsets_and_refuses_while_moving():
    readings = arc_session()
    bench = FilterConfig(accel_offset_g=ARC_OFFSET)
    calibrator, arc, _ = _session_with_rest_window(readings, bench)
    done = calibrate_at_rest(bench, calibrator, arc, offsets_fixed=True)
    assert done.ok and not done.arc_applied and done.config is bench
    assert 'accel_offset_g is set' in done.arc_note
    moving = BiasCalibrator(FilterConfig(), 1.0)
    for k in range(101):
        moving.add(sample(k * DT, 5.0 * k * DT, rate_dps=5.0))
    done = calibrate_at_rest(FilterConfig(), moving, arc)
    assert not done.ok and not done.arc_applied and done.config == FilterConfig()


def test_calibrate_at_rest_reports_a_refused_arc_and_keeps_the_offsets():
    calibrator, arc, _ = _session_with_rest_window(arc_session(peak_deg=25.0))
    done = calibrate_at_rest(FilterConfig(), calibrator, arc)
    assert done.ok and not done.arc_applied
    assert done.arc_note.startswith('arc offsets not applied: not enough arc: span')
    assert done.config == FilterConfig()
