# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The angle estimator's policy on a fake clock: start-up calibration, calibrate, diagnostics.

Readings carry their own stamps (100 Hz); ``now_s`` is the caller's clock, set by hand.
"""

from collections.abc import Callable
import math
import re

import pytest

from wrist_fes.errors import ConfigError
from wrist_fes.estimation.complementary import FilterConfig
from wrist_fes.estimation.estimator import AngleEstimator, ARC_FIT_PERIOD_S, Phase, SampleStep
from wrist_fes.estimation.estimator import STIM_QUIET_S
from wrist_fes.estimation.imu import ImuReading, STANDARD_GRAVITY

G = STANDARD_GRAVITY
DT = 0.01
BIAS_DPS = 1.2  # a gyro bias the calibration must remove, deg/s
SENSOR_OFFSET_G = (0.025, 0.0, -0.040)
Angle = float | Callable[[int], float]


class Wrist:
    """A simulated IMU on the wrist feeding one estimator at 100 Hz (sample stamps)."""

    def __init__(self, estimator: AngleEstimator, offset_g=(0.0, 0.0, 0.0)) -> None:
        self.estimator = estimator
        self.offset_g = offset_g
        self.k = 0

    def reading(self, angle_deg: float, rate_dps: float, nan: bool) -> ImuReading:
        th = math.radians(angle_deg)
        off = self.offset_g
        ax = math.nan if nan else G * (math.sin(th) + off[0])
        return ImuReading(self.k * DT, (ax, G * off[1], G * (math.cos(th) + off[2])),
                          (0.0, math.radians(rate_dps + BIAS_DPS), 0.0))

    def feed(self, n: int, angle_deg: Angle, rate_dps: Angle = 0.0,
             nan: bool = False) -> list[SampleStep]:
        """Feed ``n`` samples; angle and rate are numbers or functions of the index."""
        steps = []
        for _ in range(n):
            angle = angle_deg(self.k) if callable(angle_deg) else angle_deg
            rate = rate_dps(self.k) if callable(rate_dps) else rate_dps
            steps.append(self.estimator.on_imu(self.reading(angle, rate, nan)))
            self.k += 1
        return steps

    def slow_arc(self, peak_deg: float, rate_dps: float = 30.0) -> float:
        """
        Flex 0 -> peak -> 0 deg slowly (the identification ramps), then rest 1 s.

        The gyro reads the motion the accelerometer shows (no jumps).

        :returns: the angle given at the end of 1 s at the peak (deg).
        """
        n = int(round(peak_deg / rate_dps / DT))
        k0 = self.k
        self.feed(n, lambda k: rate_dps * (k - k0) * DT, rate_dps)
        at_peak = last_angle(self.feed(100, peak_deg))
        k1 = self.k
        self.feed(n, lambda k: peak_deg - rate_dps * (k - k1) * DT, -rate_dps)
        self.feed(100, 0.0)
        return at_peak


def calibrated_wrist(angle_deg: float = 0.0, config: FilterConfig | None = None,
                     arc_on: bool = True, offset_g=(0.0, 0.0, 0.0)) -> Wrist:
    """Return a wrist whose estimator (0.5 s window) finished its start-up calibration."""
    wrist = Wrist(AngleEstimator(config or FilterConfig(), 0.5, arc_on, 0.0), offset_g)
    wrist.feed(50, angle_deg)
    assert wrist.estimator.phase is Phase.DONE
    return wrist


def last_angle(steps: list[SampleStep]) -> float:
    out = steps[-1].output
    assert out is not None, 'the last sample gave no angle'
    return out.angle_deg


def test_startup_calibration_waits_for_a_full_window_then_tares_without_publishing_it():
    wrist = Wrist(AngleEstimator(FilterConfig(), 0.5, True, 0.0))
    steps = wrist.feed(50, 5.0)
    assert all(s.output is None for s in steps), 'an angle before the calibration'
    assert not any(s.calibrated or s.waiting for s in steps[:49])
    assert steps[49].calibrated == ('calibrated over 0.50 s: gyro bias +1.200 deg/s, tare '
                                    '+5.00 deg (now 0 deg); publishing wrist/angle')
    assert wrist.estimator.phase is Phase.DONE
    after = wrist.feed(100, 5.0)
    assert all(s.output is not None and not s.calibrated for s in after)
    assert last_angle(after) == pytest.approx(0.0, abs=1e-6)  # tared and bias-free
    assert after[-1].output.rate_dps == pytest.approx(0.0, abs=1e-9)


def test_startup_calibration_says_why_it_waits_while_the_wrist_moves():
    wrist = Wrist(AngleEstimator(FilterConfig(), 0.5, True, 0.0))
    w = 4.0 * math.pi  # a 2 Hz wobble of +-5 deg: +-63 deg/s
    moving = wrist.feed(100, lambda k: 5.0 * math.sin(w * k * DT),
                        lambda k: 5.0 * w * math.cos(w * k * DT))
    assert all(s.output is None and not s.calibrated for s in moving)
    assert not moving[48].waiting  # window not yet full
    assert moving[-1].waiting.startswith('start-up calibration waiting: wrist is moving')
    assert 'rest_rate_threshold_dps' in moving[-1].waiting
    assert wrist.estimator.phase is Phase.CALIBRATING
    still = wrist.feed(60, 10.0)
    done = [i for i, s in enumerate(still) if s.calibrated]
    assert done and 'tare +10.00 deg' in still[done[0]].calibrated
    assert all(s.output is None for s in still[:done[0] + 1])
    assert still[-1].output is not None


def test_disabled_calibration_publishes_from_the_first_sample_and_refuses_calibrate():
    estimator = AngleEstimator(FilterConfig(), 0.0, True, 0.0)
    wrist = Wrist(estimator)
    steps = wrist.feed(3, 20.0)
    assert all(s.output is not None for s in steps)
    assert last_angle(steps) == pytest.approx(20.0, abs=0.1)  # untared
    assert estimator.phase is Phase.DISABLED
    answer = estimator.calibrate(1.0)
    assert not answer.ok and not answer.calibrated
    assert answer.message == 'refused: calibration is disabled (calibration_s = 0)'
    assert 'calibration disabled' in estimator.describe()
    assert 'arc offsets off' in estimator.describe()  # the arc needs a rest window


def test_calibrate_is_refused_during_and_just_after_stimulation_then_accepted():
    wrist = calibrated_wrist()
    estimator = wrist.estimator
    wrist.feed(200, 20.0)  # held still at 20 deg by stimulation
    estimator.on_applied_pulse_width(10.0, 150.0)
    estimator.on_applied_pulse_width(10.2, 0.0)  # 0 us is no stimulation
    before = estimator.state
    window = 0.5 + STIM_QUIET_S
    for now in (10.0, 10.2, 10.0 + window - 0.01):
        answer = estimator.calibrate(now)
        assert not answer.ok and not answer.calibrated
        assert answer.message.startswith(f'refused: stimulation was delivered '
                                         f'{now - 10.0:.2f} s ago')
        assert 'offsets, bias and tare unchanged' in answer.message
        assert estimator.state == before
    assert last_angle(wrist.feed(1, 20.0)) == pytest.approx(20.0, abs=0.05)
    answer = estimator.calibrate(10.0 + window + 0.01)
    assert answer.ok, answer.message
    assert answer.message.startswith('calibrated: gyro bias +1.200 deg/s, tare +20.00 deg; ')
    assert re.match(r'calibrated over 0\.5\d s: ', answer.calibrated)
    assert last_angle(wrist.feed(1, 20.0)) == pytest.approx(0.0, abs=1e-6)


@pytest.mark.parametrize('value', [float('nan'), float('inf')])
def test_a_pulse_width_that_is_not_a_number_counts_as_stimulation(value):
    wrist = calibrated_wrist()
    estimator = wrist.estimator
    wrist.feed(200, 20.0)
    estimator.on_applied_pulse_width(10.0, value)
    answer = estimator.calibrate(10.1)
    assert not answer.ok and answer.message.startswith('refused: stimulation was delivered')


def test_calibrate_is_refused_while_moving_and_changes_nothing():
    wrist = calibrated_wrist()
    estimator = wrist.estimator
    wrist.feed(60, lambda k: 0.5 * k, 50.0)  # a turn at 50 deg/s
    before = estimator.state
    answer = estimator.calibrate(5.0)
    assert not answer.ok and not answer.calibrated
    assert re.match(r'refused: wrist is moving: .* \(offsets unchanged\)$', answer.message)
    assert estimator.state == before and estimator.phase is Phase.DONE


def test_calibrate_applies_the_arc_offsets_with_enough_arc_and_rest_stays_zero():
    wrist = calibrated_wrist(offset_g=SENSOR_OFFSET_G)
    estimator = wrist.estimator
    assert abs(wrist.slow_arc(60.0) - 60.0) > 1.0  # the offsets bend the angle at 60 deg
    answer = estimator.calibrate(30.0)
    assert answer.ok, answer.message
    found = re.search(r'accel offsets from the arc applied: x ([-+.\d]+) mg, y ([-+.\d]+) mg, '
                      r'z ([-+.\d]+) mg \(span ([.\d]+) deg', answer.message)
    assert found, answer.message
    x, y, z, span = (float(v) for v in found.groups())
    assert x == pytest.approx(25.0, abs=1.0) and z == pytest.approx(-40.0, abs=1.0)
    assert y == 0.0 and span == pytest.approx(60.0, abs=2.0)
    assert estimator.config.accel_offset_g == pytest.approx(SENSOR_OFFSET_G, abs=1e-3)
    assert estimator.offsets_source == 'arc'
    assert last_angle(wrist.feed(30, 0.0)) == pytest.approx(0.0, abs=0.05)  # no jump
    wrist.feed(200, 40.0)
    assert last_angle(wrist.feed(1, 40.0)) == pytest.approx(40.0, abs=0.1)
    values = estimator.diagnostics(31.0).values
    assert values['accel_offsets_source'] == 'arc' and values['arc_offsets'] == 'arc offsets on'
    assert values['arc_last_calibrate'].startswith('accel offsets from the arc applied')


def test_calibrate_without_enough_arc_keeps_the_offsets_and_says_why():
    wrist = calibrated_wrist(offset_g=SENSOR_OFFSET_G)
    wrist.slow_arc(20.0)  # below the 30 deg the fit needs
    answer = wrist.estimator.calibrate(30.0)
    assert answer.ok, answer.message
    assert 'arc offsets not applied: not enough arc' in answer.message
    assert wrist.estimator.config.accel_offset_g == (0.0, 0.0, 0.0)
    assert wrist.estimator.offsets_source == 'none'


def test_bench_offsets_win_the_arc_is_never_applied():
    bench = FilterConfig(accel_offset_g=SENSOR_OFFSET_G)
    wrist = calibrated_wrist(config=bench, offset_g=SENSOR_OFFSET_G)
    estimator = wrist.estimator
    assert 'arc offsets not applied: accel_offset_g is set' in estimator.describe()
    wrist.slow_arc(60.0)
    for now in (30.0, 40.0):
        answer = estimator.calibrate(now)
        assert answer.ok, answer.message
        assert 'arc offsets not applied: accel_offset_g is set' in answer.message
        assert 'applied: x' not in answer.message
        assert estimator.config is bench and estimator.offsets_source == 'parameter'
    values = estimator.diagnostics(41.0).values
    assert values['accel_offset_mg'] == '+25.0, +0.0, -40.0'
    assert values['accel_offsets_source'] == 'parameter'


def test_arc_off_calibrates_bias_and_tare_only():
    wrist = calibrated_wrist(arc_on=False, offset_g=SENSOR_OFFSET_G)
    wrist.slow_arc(60.0)
    answer = wrist.estimator.calibrate(30.0)
    assert answer.ok and answer.message.endswith('; arc offsets off')
    values = wrist.estimator.diagnostics(31.0).values
    assert values['arc_offsets'] == 'arc offsets off' and 'arc_fit' not in values


def test_diagnostics_levels_and_values_follow_the_samples():
    estimator = AngleEstimator(FilterConfig(), 0.5, True, 100.0)
    wrist = Wrist(estimator)
    diag = estimator.diagnostics(101.0)
    assert (diag.level, diag.message) == ('STALE', 'no samples on imu/data_raw in the last '
                                          'second')
    assert diag.values['calibration'] == 'calibrating' and diag.values['last_status'] == 'none'
    wrist.feed(20, 0.0)
    diag = estimator.diagnostics(102.0)
    assert diag.level == 'WARN'
    assert diag.message == ('calibrating, not publishing: not enough rest data yet: 0.20 s '
                            'of 0.50 s')
    assert diag.values['imu_rate_hz'] == '20.0' and diag.values['published'] == 0
    wrist.feed(80, 0.0)
    diag = estimator.diagnostics(102.5)
    assert (diag.level, diag.message) == ('OK', 'publishing wrist/angle')
    values = diag.values
    assert values['imu_rate_hz'] == '160.0'  # 80 samples in 0.5 s
    assert (values['samples'], values['published']) == (100, 50)
    assert values['calibration'] == 'done' and values['last_status'] == 'ok'
    assert values['bias_dps'] == f'{BIAS_DPS:.4f}' and values['tare_deg'] == '0.000'
    assert values['angle_deg'] == '0.000' and values['alpha'] == 0.95
    assert values['count_gyro_only'] == 0 and values['count_rejected_nonfinite'] == 0
    wrist.feed(3, 0.0, nan=True)  # a gap of 4 periods: no re-initialisation
    diag = estimator.diagnostics(103.5)
    assert (diag.level, diag.message) == ('ERROR', 'not publishing: last sample '
                                          'rejected_nonfinite')
    assert diag.values['count_rejected_nonfinite'] == 3
    wrist.feed(10, 0.0)
    diag = estimator.diagnostics(104.5)
    assert diag.level == 'OK'  # no new trouble in this interval
    assert diag.values['count_rejected_nonfinite'] == 3
    assert diag.values['count_reinitialised'] == 0
    wrist.feed(1, 0.0, nan=True)
    wrist.feed(10, 0.0)
    diag = estimator.diagnostics(105.5)
    assert (diag.level, diag.message) == ('WARN', 'samples dropped, rejected or '
                                          're-initialised in the last second')


def test_diagnostics_refit_the_arc_at_most_every_period():
    wrist = calibrated_wrist(offset_g=SENSOR_OFFSET_G)
    estimator = wrist.estimator
    wrist.slow_arc(20.0)
    first = estimator.diagnostics(10.0).values
    assert first['arc_fit'].startswith('not enough arc')
    wrist.slow_arc(60.0)
    again = estimator.diagnostics(10.0 + ARC_FIT_PERIOD_S - 0.1).values
    assert {k: again[k] for k in first if k.startswith('arc_')} == {
        k: first[k] for k in first if k.startswith('arc_')}  # not refitted yet
    later = estimator.diagnostics(10.0 + ARC_FIT_PERIOD_S).values
    assert later['arc_fit'] == 'ok' and later['arc_points'] > first['arc_points']
    assert float(later['arc_span_deg']) == pytest.approx(60.0, abs=2.0)
    assert later['arc_fit_offset_mg'].startswith('+2')


def test_live_changes_apply_and_bad_ones_change_nothing():
    wrist = calibrated_wrist()
    estimator = wrist.estimator
    estimator.apply_changes({'alpha': 0.9, 'rest_rate_threshold_dps': 100.0})
    assert estimator.config.alpha == 0.9
    assert estimator.diagnostics(1.0).values['alpha'] == 0.9
    k0 = wrist.k  # a movement the gyro and the accelerometer agree on (the mapping check)
    wrist.feed(60, lambda k: 0.5 * (k - k0), 50.0)  # under the new rest threshold
    wrist.feed(50, 29.5)
    assert estimator.calibrate(2.0).ok
    with pytest.raises(ConfigError, match=r'alpha=1\.5 is out of range'):
        estimator.apply_changes({'alpha': 1.5})
    with pytest.raises(ConfigError, match='accel_offset_g: not a live filter setting'):
        estimator.apply_changes({'accel_offset_g': (0.1, 0.0, 0.0), 'alpha': 0.8})
    assert estimator.config.alpha == 0.9 and estimator.config.accel_offset_g == (0.0, 0.0, 0.0)


@pytest.mark.parametrize('seconds', [-1.0, 61.0, math.nan])
def test_calibration_window_out_of_range_is_refused_naming_it(seconds):
    with pytest.raises(ConfigError, match=r'calibration_s=.* is out of range: allowed '
                                          r'\[0, 60\] s'):
        AngleEstimator(FilterConfig(), seconds, True, 0.0)


class ForeignWrist(Wrist):
    """The same wrist seen by a driver whose x is our z, y our -x and z our -y."""

    def reading(self, angle_deg: float, rate_dps: float, nan: bool) -> ImuReading:
        r = super().reading(angle_deg, rate_dps, nan)
        (ax, ay, az), (gx, gy, gz) = r.accel, r.gyro
        return ImuReading(r.t_s, (az, -ax, -ay), (gz, -gx, -gy))


FOREIGN = FilterConfig(accel_axis='y', gyro_axis='z', sign=-1, gyro_sign=1)


def test_a_foreign_convention_with_its_mapping_gives_the_same_angle():
    ours = calibrated_wrist(5.0)
    theirs = ForeignWrist(AngleEstimator(FOREIGN, 0.5, True, 0.0))
    theirs.feed(50, 5.0)
    assert theirs.estimator.phase is Phase.DONE
    for wrist in (ours, theirs):
        k0 = wrist.k
        wrist.feed(100, lambda k: 5.0 + 0.3 * (k - k0 + 1), 30.0)
    held = [last_angle(w.feed(100, 35.0)) for w in (ours, theirs)]
    assert held[0] == pytest.approx(30.0, abs=0.01)
    assert held[1] == pytest.approx(held[0], abs=1e-6)
    assert ours.estimator.mapping_error is None and theirs.estimator.mapping_error is None


def test_a_mapping_that_does_not_fit_gravity_at_rest_is_refused_for_good():
    estimator = AngleEstimator(FilterConfig(), 0.5, True, 0.0)  # our axes, foreign data
    wrist = ForeignWrist(estimator)
    steps = wrist.feed(50, 5.0)
    assert all(s.output is None and not s.calibrated for s in steps)
    assert not any(s.mapping_error for s in steps[:49])
    assert re.fullmatch(r'IMU axis mapping: does not fit gravity at rest: accel_axis=x gives '
                        r'a resting tilt of [+-]\d+\.\d deg .*; not publishing wrist/angle, '
                        r'exiting \(fix the parameters and restart\)', steps[49].mapping_error)
    assert estimator.phase is Phase.REFUSED
    assert estimator.mapping_error.startswith('does not fit gravity at rest: accel_axis=x')
    later = wrist.feed(100, 5.0)
    assert all(s.output is None and not s.mapping_error for s in later)  # said once
    diag = estimator.diagnostics(2.0)
    assert diag.level == 'ERROR' and diag.message.startswith('IMU axis mapping: does not fit')
    assert diag.values['calibration'] == 'refused' and diag.values['published'] == 0
    answer = estimator.calibrate(2.0)
    assert not answer.ok and not answer.calibrated
    assert answer.message.startswith('refused: the IMU axis mapping was refused')
    assert estimator.phase is Phase.REFUSED


def test_a_wrong_gyro_sign_is_refused_on_the_first_movement():
    wrist = calibrated_wrist(config=FilterConfig(gyro_sign=-1))  # rest cannot show it
    estimator = wrist.estimator
    k0 = wrist.k
    steps = wrist.feed(100, lambda k: 0.3 * (k - k0 + 1), 30.0)  # 0 -> 30 deg in 1 s
    wrong = [i for i, s in enumerate(steps) if s.mapping_error]
    assert len(wrong) == 1, 'the error is said once'
    assert all(s.output is not None for s in steps[:wrong[0]])  # until the movement is judged
    assert all(s.output is None for s in steps[wrong[0]:])
    assert re.fullmatch(r'IMU axis mapping: gyro_sign=-1 looks wrong: over one movement the '
                        r'accelerometer turned \+1\d\.\d deg and the gyro -1\d\.\d deg; set '
                        r'gyro_sign to \+1; .*', steps[wrong[0]].mapping_error)
    assert all(s.output is None for s in wrist.feed(100, 30.0))
    assert estimator.diagnostics(3.0).level == 'ERROR'
