# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The offline virtual rig: the virtual wrist with the virtual MPU6050 on it.

Faster than real time and free of I/O, for benchmarks and the device model.
One :meth:`VirtualRig.pulse` is one 20 ms stimulation period at 50 Hz with two
100 Hz IMU samples, taken 10 ms and 20 ms after the pulse. Readings are in SI
units (m/s^2, rad/s) with ``t_s`` on the device clock (s since the rig started).
The true angle is exposed for benchmarks; it never goes on the wire.
"""

import math

from wrist_fes.errors import ConfigError
from wrist_fes.estimation.imu import ImuReading
from wrist_fes.protocol.v1 import PW_HARD_LIMIT_US
from wrist_fes.sim.family import SensorMount, virtual_subject
from wrist_fes.sim.mpu6050 import Mpu6050Model, RawSample
from wrist_fes.sim.physiology import AMPLITUDE_REF_UA, FREQUENCY_REF_HZ, SubjectProfile
from wrist_fes.sim.physiology import VirtualWrist

SAMPLE_PERIOD_US = 10000  # 100 Hz


def subject_profile(subject: str) -> SubjectProfile:
    """
    Return the profile of virtual subject ``subject`` (S1, S2, F01 .. F20).

    :raises ConfigError: for an unknown subject name.
    """
    return virtual_subject(subject).profile


class VirtualRig:
    """
    Physiology plus MPU6050, stepped by stimulation pulses.

    :param subject: virtual subject name (S1, S2, F01 .. F20,
        :mod:`wrist_fes.sim.family`); it gives the physiology and the sensor mount.
    :param seed: seed of the person and the sensor (the sensor uses its own stream).
    :param profile: a custom profile instead of ``subject``'s (e.g. variation off).
    :param accel_fs_g: accelerometer full scale (g).
    :param gyro_fs_dps: gyro full scale (deg/s).
    :param mount: a custom sensor mount instead of ``subject``'s.
    """

    def __init__(self, subject: str = 'S1', seed: int = 0, *,
                 profile: SubjectProfile | None = None, accel_fs_g: int = 2,
                 gyro_fs_dps: int = 250, mount: SensorMount | None = None) -> None:
        if profile is None or mount is None:
            member = virtual_subject(subject)
            profile = member.profile if profile is None else profile
            mount = member.mount if mount is None else mount
        self.profile: SubjectProfile = profile
        self.mount: SensorMount = mount
        self.wrist = VirtualWrist(self.profile, seed)
        self.imu = Mpu6050Model(seed, accel_fs_g=accel_fs_g, gyro_fs_dps=gyro_fs_dps,
                                mounting_roll_deg=self.mount.roll_deg,
                                tilt_deg=self.mount.tilt_deg,
                                gyro_bias_y_dps=self.mount.gyro_bias_dps)
        self.scale = self.imu.scale
        self._t_us = 0
        self._raw_last: RawSample | None = None

    @property
    def t_s(self) -> float:
        """Return the device time (s) since the rig started."""
        return self._t_us / 1e6

    @property
    def t_us(self) -> int:
        """Return the device time (us) since the rig started."""
        return self._t_us

    @property
    def true_angle_deg(self) -> float:
        """Return the true flexion angle (deg); for benchmarks, never on the wire."""
        return self.wrist.angle_deg

    @property
    def raw_last(self) -> RawSample | None:
        """Return the raw counts (ax, ay, az, gx, gy, gz) of the last sample (None before one)."""
        return self._raw_last

    def advance_us(self, dt_us: int, pw_us: float, frequency_hz: float = FREQUENCY_REF_HZ,
                   amplitude_ua: float = AMPLITUDE_REF_UA) -> None:
        """
        Advance the person by ``dt_us`` while pulses of ``pw_us`` are delivered.

        :param dt_us: time step (us, >= 0; 0 does nothing).
        :param pw_us: pulse width being delivered (us, 0 to 350; 0 = none).
        :param frequency_hz: pulse rate (Hz).
        :param amplitude_ua: pulse amplitude (uA).
        :raises ConfigError: for a negative step or a pulse width outside 0-350 us.
        """
        if dt_us < 0:
            raise ConfigError(f'dt_us={dt_us!r} is out of range: allowed >= 0 us')
        _check_pw(pw_us)
        if dt_us == 0:
            return
        self.wrist.step(pw_us, dt_us * 1e-6, frequency_hz=frequency_hz,
                        amplitude_ua=amplitude_ua)
        self._t_us += int(dt_us)

    def sample(self) -> ImuReading:
        """Read the IMU now; return the reading in SI and keep its raw counts."""
        w = self.wrist
        raw = self.imu.read(w.angle_deg, w.velocity_dps, w.acceleration_dps2)
        self._raw_last = raw
        return ImuReading(t_s=self.t_s, accel=self.scale.accel_to_si(raw[:3]),
                          gyro=self.scale.gyro_to_si(raw[3:]))

    def pulse(self, pw_us: float) -> tuple[ImuReading, ImuReading]:
        """
        Deliver one 50 Hz pulse of ``pw_us`` (already clamped) and run its 20 ms period.

        :param pw_us: pulse width (us, 0 to 350).
        :returns: the two IMU samples of the period, 10 ms and 20 ms after the pulse.
        :raises ConfigError: for a pulse width outside 0-350 us or not finite.
        """
        _check_pw(pw_us)
        self.advance_us(SAMPLE_PERIOD_US, pw_us)
        first = self.sample()
        self.advance_us(SAMPLE_PERIOD_US, pw_us)
        return first, self.sample()

    def rest(self, seconds: float) -> list[ImuReading]:
        """
        Rest without stimulation for ``seconds``; return the 100 Hz samples.

        :param seconds: rest duration (s, >= 0), rounded to whole 10 ms samples.
        :raises ConfigError: for a negative or non-finite duration.
        """
        if not (isinstance(seconds, (int, float)) and math.isfinite(seconds) and seconds >= 0):
            raise ConfigError(f'seconds={seconds!r} is out of range: allowed >= 0 s')
        readings = []
        for _ in range(int(round(seconds * 1e6 / SAMPLE_PERIOD_US))):
            self.advance_us(SAMPLE_PERIOD_US, 0.0)
            readings.append(self.sample())
        return readings


def _check_pw(pw_us: float) -> None:
    try:
        value = float(pw_us)
    except (TypeError, ValueError):
        value = math.nan
    if not (math.isfinite(value) and 0.0 <= value <= PW_HARD_LIMIT_US):
        raise ConfigError(f'pw_us={pw_us!r} is out of range: allowed 0 to '
                          f'{PW_HARD_LIMIT_US} us')
