# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The virtual MPU6050: axis convention, lever-arm accelerations, datasheet noise, counts."""

import math

import numpy as np
import pytest

from wrist_fes.errors import ConfigError
from wrist_fes.estimation.imu import ACCEL_NOISE_DENSITY_G, GYRO_NOISE_DENSITY_DPS
from wrist_fes.estimation.imu import STANDARD_GRAVITY
from wrist_fes.sim.mpu6050 import COUNT_MAX, COUNT_MIN, Mpu6050Model


def _ideal_sensor(**kwargs):
    return Mpu6050Model(seed=0, accel_offset_g=0.0, gyro_bias_dps=0.0, mounting_roll_deg=0.0,
                        **kwargs)


def _mean_reads(model, n, *state):
    return np.mean([model.read(*state) for _ in range(n)], axis=0)


@pytest.mark.parametrize('angle', [-20.0, 0.0, 15.0, 45.0, 70.0])
def test_accelerometer_tilt_is_the_flexion_angle(angle):
    model = _ideal_sensor()
    ax, ay, az, *_ = _mean_reads(model, 400, angle, 0.0, 0.0)
    theta_acc = math.degrees(math.atan2(ax, math.hypot(ay, az)))  # paper Eq. 5
    assert theta_acc == pytest.approx(angle, abs=0.05)
    assert ax * angle >= 0.0  # flexion reads +x


def test_gyro_y_reads_the_flexion_rate_in_counts():
    model = _ideal_sensor()
    _, _, _, gx, gy, gz = _mean_reads(model, 400, 10.0, 40.0, 0.0)
    assert gy == pytest.approx(40.0 * 131.0, rel=0.002)
    assert abs(gx) < 1.0 and abs(gz) < 1.0


def test_rotation_adds_centripetal_and_tangential_acceleration_at_the_sensor():
    model = _ideal_sensor(sensor_radius_m=0.07)
    omega, alpha = math.radians(300.0), math.radians(2000.0)
    (fx, _, fz), _ = model.ideal(0.0, 300.0, 2000.0)
    assert fx == pytest.approx(0.07 * omega ** 2 / STANDARD_GRAVITY)
    assert fz == pytest.approx(1.0 - 0.07 * alpha / STANDARD_GRAVITY)


def test_noise_matches_the_datasheet_density_over_the_dlpf_bandwidth():
    model = _ideal_sensor()
    reads = np.array([model.read(0.0, 0.0, 0.0) for _ in range(4000)], dtype=float)
    accel_sd_g = np.std(reads[:, 0]) / 16384.0
    gyro_sd_dps = np.std(reads[:, 4]) / 131.0
    assert accel_sd_g == pytest.approx(ACCEL_NOISE_DENSITY_G * math.sqrt(44.0), rel=0.1)
    # the gyro sigma is ~4 LSB, so rounding to counts adds 1/12 LSB^2 of variance
    expected = math.hypot(GYRO_NOISE_DENSITY_DPS * math.sqrt(44.0), 1 / 131.0 / math.sqrt(12))
    assert gyro_sd_dps == pytest.approx(expected, rel=0.1)


@pytest.mark.parametrize('seed', range(8))
def test_offsets_and_bias_are_within_the_datasheet_spec(seed):
    model = Mpu6050Model(seed=seed)
    x, y, z = model.accel_offset_g
    assert abs(x) <= 0.05 and abs(y) <= 0.05 and abs(z) <= 0.08
    assert all(abs(b) <= 20.0 for b in model.gyro_bias_dps)


def test_gyro_bias_is_constant_for_a_seed_and_differs_between_seeds():
    first = Mpu6050Model(seed=3)
    again = Mpu6050Model(seed=3)
    other = Mpu6050Model(seed=4)
    assert first.gyro_bias_dps == again.gyro_bias_dps != other.gyro_bias_dps
    gy = [first.read(0.0, 0.0, 0.0)[4] for _ in range(400)]
    assert np.mean(gy) / 131.0 == pytest.approx(first.gyro_bias_dps[1], abs=0.02)


def test_reads_are_deterministic_under_the_seed():
    a, b = Mpu6050Model(seed=9), Mpu6050Model(seed=9)
    assert [a.read(5.0, 1.0, 0.0) for _ in range(50)] == [b.read(5.0, 1.0, 0.0) for _ in range(50)]


def test_counts_are_16_bit_integers_clipped_at_full_scale():
    model = _ideal_sensor()
    sample = model.read(0.0, 1000.0, 0.0)  # 1000 deg/s is beyond +-250 deg/s
    assert all(isinstance(v, int) for v in sample)
    assert sample[4] == COUNT_MAX
    assert model.read(0.0, -1000.0, 0.0)[4] == COUNT_MIN


def test_full_scale_setting_changes_the_sensitivity():
    model = _ideal_sensor(accel_fs_g=16, gyro_fs_dps=2000)
    ax, ay, az, gx, gy, gz = _mean_reads(model, 200, 0.0, 1000.0, 0.0)
    assert az == pytest.approx(2048.0, abs=3.0)  # 1 g at 2048 LSB/g
    assert gy == pytest.approx(1000.0 * 16.375, rel=0.01)


def test_mounting_roll_keeps_the_paper_tilt_formula_exact():
    model = Mpu6050Model(seed=1, accel_offset_g=0.0, gyro_bias_dps=0.0, mounting_roll_deg=5.0)
    assert model.mounting_roll_deg != 0.0
    (fx, fy, fz), _ = model.ideal(30.0, 0.0, 0.0)
    assert math.degrees(math.atan2(fx, math.hypot(fy, fz))) == pytest.approx(30.0)


@pytest.mark.parametrize('kwargs', [{'accel_fs_g': 3}, {'gyro_fs_dps': 300},
                                    {'sensor_radius_m': -0.01}, {'gyro_bias_dps': 25.0},
                                    {'accel_offset_g': 0.06}, {'bandwidth_hz': math.nan}])
def test_bad_settings_are_rejected(kwargs):
    with pytest.raises(ConfigError):
        Mpu6050Model(seed=0, **kwargs)
