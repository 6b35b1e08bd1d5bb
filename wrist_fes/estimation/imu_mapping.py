# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Checks that an IMU's axis mapping fits the forearm, for IMUs from any driver.

The filter (paper Eq. 4-6, :mod:`wrist_fes.estimation.complementary`) is told which
accelerometer axis carries flexion (``accel_axis``), which gyro axis turns with it
(``gyro_axis``) and the signs. A driver with another axis convention needs other
values; a wrong choice would give a wrong angle, so two checks turn it into an
error instead:

* :func:`rest_gravity_problem`, at start, on the mean acceleration at rest (forearm
  lying flat on the rig, wrist relaxed): the flexion rotation axis must be
  horizontal, so it carries little gravity (under 0.5 g, i.e. within 30 deg of
  horizontal), and the flexion axis must show a small resting tilt (under 60 deg);
  gravity then lies mostly on the third axis.
* :class:`GyroSignCheck`, during motion: the gyro-integrated angle change and the
  accelerometer tilt change of one movement must have the same sign (a wrong
  ``gyro_sign``). The overall ``sign`` (flexion positive) cannot be seen by an IMU
  alone; the identification's first ramp shows it (docs/angle_filter.md).
"""

from dataclasses import dataclass
import math

from wrist_fes.estimation.complementary import accel_angle_rad, FilterConfig

AXES = 'xyz'
ROTATION_AXIS_MAX_G = 0.5  # of |a|: the rotation axis within 30 deg of horizontal
REST_TILT_MAX_DEG = 60.0
NORM_RANGE_G = (0.8, 1.2)
STANDARD_GRAVITY = 9.80665
SIGN_CHECK_MIN_DEG = 15.0  # movements smaller than this are not judged
SIGN_CHECK_MAX_GAP_S = 0.05  # s; a longer gap between samples starts a new movement


def rest_gravity_problem(config: FilterConfig,
                         mean_accel: tuple[float, float, float]) -> str | None:
    """
    Return why the mapping does not fit gravity at rest (None if it fits).

    :param mean_accel: mean acceleration at rest (m/s^2) on x, y, z.
    """
    norm = math.hypot(*mean_accel)
    g = norm / STANDARD_GRAVITY
    if not NORM_RANGE_G[0] <= g <= NORM_RANGE_G[1]:
        return (f'|a| at rest is {g:.2f} g, allowed {NORM_RANGE_G[0]} to {NORM_RANGE_G[1]} g: '
                "not an accelerometer at rest in m/s^2 (check the driver's units)")
    share = [abs(a) / norm for a in mean_accel]
    down = AXES[max(range(3), key=lambda k: share[k])]
    gyro = config.gyro_index
    if share[gyro] > ROTATION_AXIS_MAX_G:
        others = ', '.join(a for a in AXES if a != AXES[gyro])
        return (f'gyro_axis={config.gyro_axis} carries {share[gyro]:.2f} of gravity at rest '
                f'(allowed under {ROTATION_AXIS_MAX_G}): the flexion rotation axis must be '
                f'horizontal; gravity is mostly on {down}, so gyro_axis is one of {others}')
    tilt = math.degrees(accel_angle_rad(config, mean_accel))
    if abs(tilt) > REST_TILT_MAX_DEG:
        return (f'accel_axis={config.accel_axis} gives a resting tilt of {tilt:+.1f} deg '
                f'(allowed within +-{REST_TILT_MAX_DEG:g} deg): at rest gravity is mostly on '
                f'{down}; accel_axis must be the horizontal axis that turns toward gravity in '
                f'flexion, neither {down} nor gyro_axis={config.gyro_axis}')
    return None


@dataclass(frozen=True)
class SignVerdict:
    """The gyro-vs-accelerometer comparison of one movement (deg)."""

    accel_change_deg: float
    gyro_change_deg: float

    @property
    def contradicts(self) -> bool:
        """Return True if the gyro turned the other way by a third of the movement or more."""
        return (self.accel_change_deg * self.gyro_change_deg < 0.0
                and abs(self.gyro_change_deg) >= abs(self.accel_change_deg) / 3.0)


class GyroSignCheck:
    """
    Compare gyro integration with the accelerometer tilt over movements.

    Feed every sample with :meth:`add` (tilt from the accelerometer, deg; signed
    gyro rate as the filter uses it, deg/s; dt, s). Once the tilt has moved by
    more than ``min_deg`` from where the current movement began, a verdict is
    returned and a new movement begins. A gap in the samples longer than
    ``max_gap_s`` (a bridge restart, a lost link) starts a new movement there: the
    gyro cannot be integrated over samples that never came, and the wrist moved
    meanwhile (a false refusal otherwise).
    """

    def __init__(self, min_deg: float = SIGN_CHECK_MIN_DEG,
                 max_gap_s: float = SIGN_CHECK_MAX_GAP_S) -> None:
        self.min_deg = min_deg
        self.max_gap_s = max_gap_s
        self._start_tilt: float | None = None
        self._gyro = 0.0

    def add(self, tilt_deg: float, rate_dps: float, dt_s: float) -> SignVerdict | None:
        """Return a verdict when a movement of more than ``min_deg`` completed, else None."""
        if self._start_tilt is None or not 0.0 <= dt_s <= self.max_gap_s:
            self._start_tilt, self._gyro = tilt_deg, 0.0
            return None
        self._gyro += rate_dps * dt_s
        change = tilt_deg - self._start_tilt
        if abs(change) < self.min_deg:
            return None
        verdict = SignVerdict(change, self._gyro)
        self._start_tilt, self._gyro = tilt_deg, 0.0
        return verdict
