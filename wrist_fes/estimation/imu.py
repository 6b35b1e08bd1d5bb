# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
IMU samples in SI units and the MPU6050 scale factors.

Raw MPU6050 counts become m/s^2 and rad/s here, the one place that knows the
full-scale ranges (protocol v1 STATUS fields ``accel_fs_g``, ``gyro_fs_dps``).
"""

from dataclasses import dataclass
import math

from wrist_fes.errors import ConfigError
from wrist_fes.hardware import STANDARD_GRAVITY

ACCEL_RANGES_G = (2, 4, 8, 16)
GYRO_RANGES_DPS = (250, 500, 1000, 2000)

# Datasheet noise figures (InvenSense PS-MPU-6000A-00 rev 3.4, section 6.1-6.2).
ACCEL_NOISE_DENSITY_G = 400e-6  # g/sqrt(Hz)
GYRO_NOISE_DENSITY_DPS = 0.005  # (deg/s)/sqrt(Hz)
DLPF_BANDWIDTH_HZ = 44.0  # the DLPF setting assumed by the covariances

Vector3 = tuple[float, float, float]


@dataclass(frozen=True)
class ImuReading:
    """One IMU sample: time (s), acceleration (m/s^2) and angular rate (rad/s)."""

    t_s: float
    accel: Vector3
    gyro: Vector3

    def is_finite(self) -> bool:
        """Return True if every field is a finite number."""
        return all(math.isfinite(v) for v in (self.t_s, *self.accel, *self.gyro))


@dataclass(frozen=True)
class ImuScale:
    """MPU6050 scale: counts per g and counts per deg/s."""

    accel_fs_g: int = 2
    gyro_fs_dps: int = 250

    def __post_init__(self) -> None:
        """Check the full-scale ranges against the MPU6050's settings."""
        if self.accel_fs_g not in ACCEL_RANGES_G:
            raise ConfigError(
                f'accel_fs_g={self.accel_fs_g} is not an MPU6050 range {ACCEL_RANGES_G}')
        if self.gyro_fs_dps not in GYRO_RANGES_DPS:
            raise ConfigError(
                f'gyro_fs_dps={self.gyro_fs_dps} is not an MPU6050 range {GYRO_RANGES_DPS}')

    @property
    def accel_lsb_per_g(self) -> float:
        """Accelerometer sensitivity (LSB/g): 16384 at +-2 g."""
        return 16384.0 * 2.0 / self.accel_fs_g

    @property
    def gyro_lsb_per_dps(self) -> float:
        """Gyroscope sensitivity (LSB/(deg/s)): 131 at +-250 deg/s."""
        return 131.0 * 250.0 / self.gyro_fs_dps

    def accel_to_si(self, counts: tuple[int, int, int]) -> Vector3:
        """Convert raw accelerometer counts to m/s^2."""
        k = STANDARD_GRAVITY / self.accel_lsb_per_g
        return (counts[0] * k, counts[1] * k, counts[2] * k)

    def gyro_to_si(self, counts: tuple[int, int, int]) -> Vector3:
        """Convert raw gyroscope counts to rad/s."""
        k = math.radians(1.0) / self.gyro_lsb_per_dps
        return (counts[0] * k, counts[1] * k, counts[2] * k)


def accel_variance_si(bandwidth_hz: float = DLPF_BANDWIDTH_HZ) -> float:
    """Return the accelerometer noise variance ((m/s^2)^2) over the DLPF bandwidth."""
    sigma = ACCEL_NOISE_DENSITY_G * STANDARD_GRAVITY * math.sqrt(bandwidth_hz)
    return sigma * sigma


def gyro_variance_si(bandwidth_hz: float = DLPF_BANDWIDTH_HZ) -> float:
    """Return the gyroscope noise variance ((rad/s)^2) over the DLPF bandwidth."""
    sigma = math.radians(GYRO_NOISE_DENSITY_DPS) * math.sqrt(bandwidth_hz)
    return sigma * sigma
