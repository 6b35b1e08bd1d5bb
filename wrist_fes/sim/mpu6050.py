# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The virtual MPU6050 on the dorsal palm, read at 100 Hz.

Axis convention (docs/virtual_device.md). The forearm is horizontal, palm
down; theta is the flexion angle (rad, + = flexion, 0 = hand in line with the
forearm). The flexion rotation is about the sensor's y axis; x lies along the
hand, z along the normal of the back of the hand. The reported specific force
and rate are::

    ax = g sin(theta) + r theta'^2      (gravity + centripetal, towards the wrist)
    ay = 0                              (+ mounting roll, offsets, noise)
    az = g cos(theta) - r theta''       (gravity + tangential)
    gy = theta'                         (+ bias, noise)

so the paper's theta_acc = atan2(ax, sqrt(ay^2 + az^2)) (Eq. 5) is the flexion
angle and integrating gy (Eq. 6) adds flexion. ``r`` is the distance from the
wrist axis to the sensor (7 cm by default). The signs follow the paper's
Eq. 5-6; for a physical (right-handed) MPU6050 these two signs cannot both
hold, so real firmware must invert one axis (docs/virtual_device.md).

A small mounting roll phi about x mixes z into y (``sqrt(y^2 + z^2)`` is
unchanged). A tilt t of the sensor on the hand, about y (in the flexion plane),
rotates x and z: the accelerometer then reads ``theta + t`` at rest (the angle
filter's tare at rest removes it); the gyro is unchanged.

Datasheet figures (PS-MPU-6000A-00 rev 3.4, research/fes_anchors.md 3.5):
accelerometer noise 400 ug/sqrt(Hz), gyro noise 0.005 (deg/s)/sqrt(Hz)
over the 44 Hz DLPF bandwidth, zero-g offsets within +-50 mg (x, y) and
+-80 mg (z), gyro zero-rate output within +-20 deg/s. Outputs are rounded to
16-bit counts at the configured full scale and clipped.
"""

import math

import numpy as np

from wrist_fes.errors import ConfigError
from wrist_fes.estimation.imu import ACCEL_NOISE_DENSITY_G, DLPF_BANDWIDTH_HZ
from wrist_fes.estimation.imu import GYRO_NOISE_DENSITY_DPS, ImuScale, STANDARD_GRAVITY

RawSample = tuple[int, int, int, int, int, int]
COUNT_MIN = -32768
COUNT_MAX = 32767
_NOISE_BLOCK = 6 * 1024


def _quantize(value: float) -> int:
    count = int(round(value))
    return COUNT_MIN if count < COUNT_MIN else COUNT_MAX if count > COUNT_MAX else count


class Mpu6050Model:
    """
    A seeded MPU6050: gravity, the hand's own acceleration, offsets, bias, noise.

    :param seed: seed of the offsets, bias, mounting roll and noise.
    :param accel_fs_g: accelerometer full scale (2, 4, 8 or 16 g).
    :param gyro_fs_dps: gyro full scale (250, 500, 1000 or 2000 deg/s).
    :param sensor_radius_m: wrist axis to sensor distance (m, 0 to 0.2).
    :param bandwidth_hz: DLPF bandwidth the noise is integrated over (Hz).
    :param accel_offset_g: half-width of the uniform x/y zero-g offsets (g, <= 0.05;
        z gets 1.6 times it, within the +-80 mg spec).
    :param gyro_bias_dps: half-width of the uniform per-axis gyro bias (deg/s, <= 20).
    :param mounting_roll_deg: half-width of the uniform mounting roll about x (deg).
    :param tilt_deg: fixed tilt of the sensor on the hand about y, in the flexion
        plane (deg, -10 to 10; + = towards flexion).
    :param gyro_bias_y_dps: fixed bias of the flexion-axis gyro (deg/s, -20 to 20);
        None draws it like the other axes.
    :raises ConfigError: for a value outside the ranges above.
    """

    def __init__(self, seed: int = 0, accel_fs_g: int = 2, gyro_fs_dps: int = 250,
                 sensor_radius_m: float = 0.07, bandwidth_hz: float = DLPF_BANDWIDTH_HZ,
                 accel_offset_g: float = 0.03, gyro_bias_dps: float = 3.0,
                 mounting_roll_deg: float = 2.0, tilt_deg: float = 0.0,
                 gyro_bias_y_dps: float | None = None) -> None:
        self.scale = ImuScale(accel_fs_g, gyro_fs_dps)
        checks = (('sensor_radius_m', sensor_radius_m, 0.0, 0.2, 'm'),
                  ('bandwidth_hz', bandwidth_hz, 5.0, 260.0, 'Hz'),
                  ('accel_offset_g', accel_offset_g, 0.0, 0.05, 'g'),
                  ('gyro_bias_dps', gyro_bias_dps, 0.0, 20.0, 'deg/s'),
                  ('mounting_roll_deg', mounting_roll_deg, 0.0, 10.0, 'deg'),
                  ('tilt_deg', tilt_deg, -10.0, 10.0, 'deg'),
                  ('gyro_bias_y_dps', 0.0 if gyro_bias_y_dps is None else gyro_bias_y_dps,
                   -20.0, 20.0, 'deg/s'))
        for name, value, low, high, unit in checks:
            if not (isinstance(value, (int, float)) and math.isfinite(value)
                    and low <= value <= high):
                raise ConfigError(f'{name}={value!r} is out of range: allowed {low:g} to '
                                  f'{high:g} {unit}')
        rng = np.random.default_rng([int(seed), 0x1A4])
        self._rng = rng
        self.radius_m = float(sensor_radius_m)
        offsets = rng.uniform(-1.0, 1.0, 3) * accel_offset_g * np.array([1.0, 1.0, 1.6])
        ox, oy, oz = (float(v) for v in offsets)
        self.accel_offset_g: tuple[float, float, float] = (ox, oy, oz)
        bx, by, bz = (float(v) for v in rng.uniform(-gyro_bias_dps, gyro_bias_dps, 3))
        if gyro_bias_y_dps is not None:
            by = float(gyro_bias_y_dps)
        self.gyro_bias_dps: tuple[float, float, float] = (bx, by, bz)
        self.mounting_roll_deg = float(rng.uniform(-mounting_roll_deg, mounting_roll_deg))
        self.tilt_deg = float(tilt_deg)
        tilt = math.radians(self.tilt_deg)
        self._sin_tilt, self._cos_tilt = math.sin(tilt), math.cos(tilt)
        self.accel_sigma_g = ACCEL_NOISE_DENSITY_G * math.sqrt(bandwidth_hz)
        self.gyro_sigma_dps = GYRO_NOISE_DENSITY_DPS * math.sqrt(bandwidth_hz)
        roll = math.radians(self.mounting_roll_deg)
        self._sin_roll, self._cos_roll = math.sin(roll), math.cos(roll)
        self._noise = rng.standard_normal(_NOISE_BLOCK)
        self._noise_i = 0

    def _noise6(self) -> np.ndarray:
        if self._noise_i + 6 > _NOISE_BLOCK:
            self._noise = self._rng.standard_normal(_NOISE_BLOCK)
            self._noise_i = 0
        block = self._noise[self._noise_i:self._noise_i + 6]
        self._noise_i += 6
        return block

    def ideal(self, angle_deg: float, velocity_dps: float,
              acceleration_dps2: float) -> tuple[tuple[float, float, float],
                                                 tuple[float, float, float]]:
        """
        Return the noise-free specific force (g) and rate (deg/s) in sensor axes.

        :param angle_deg: flexion angle (deg).
        :param velocity_dps: flexion rate (deg/s).
        :param acceleration_dps2: flexion acceleration (deg/s^2).
        """
        theta = math.radians(angle_deg)
        omega = math.radians(velocity_dps)
        alpha = math.radians(acceleration_dps2)
        hx = math.sin(theta) + self.radius_m * omega * omega / STANDARD_GRAVITY
        hz = math.cos(theta) - self.radius_m * alpha / STANDARD_GRAVITY
        fx = hx * self._cos_tilt + hz * self._sin_tilt  # hand axes -> tilted sensor axes
        fz = hz * self._cos_tilt - hx * self._sin_tilt
        accel = (fx, fz * self._sin_roll, fz * self._cos_roll)
        gyro = (0.0, velocity_dps * self._cos_roll, -velocity_dps * self._sin_roll)
        return accel, gyro

    def read(self, angle_deg: float, velocity_dps: float,
             acceleration_dps2: float) -> RawSample:
        """
        Return one sample of raw counts (ax, ay, az, gx, gy, gz).

        :param angle_deg: true flexion angle (deg).
        :param velocity_dps: true flexion rate (deg/s).
        :param acceleration_dps2: true flexion acceleration (deg/s^2).
        """
        accel, gyro = self.ideal(angle_deg, velocity_dps, acceleration_dps2)
        noise = self._noise6()
        ka = self.scale.accel_lsb_per_g
        kg = self.scale.gyro_lsb_per_dps
        sa, sg = self.accel_sigma_g, self.gyro_sigma_dps
        off, bias = self.accel_offset_g, self.gyro_bias_dps
        return (_quantize((accel[0] + off[0] + sa * noise[0]) * ka),
                _quantize((accel[1] + off[1] + sa * noise[1]) * ka),
                _quantize((accel[2] + off[2] + sa * noise[2]) * ka),
                _quantize((gyro[0] + bias[0] + sg * noise[3]) * kg),
                _quantize((gyro[1] + bias[1] + sg * noise[4]) * kg),
                _quantize((gyro[2] + bias[2] + sg * noise[5]) * kg))
