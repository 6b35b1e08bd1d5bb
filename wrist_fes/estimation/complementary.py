# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The wrist flexion angle from one IMU: the complementary filter of the paper, Eq. 4-6.

For every sample with a usable accelerometer::

    theta_acc  = sign * atan2(a_ax, sqrt(a_o1^2 + a_o2^2))          (Eq. 5)
    theta_gyro = theta_prev + sign * gyro_sign * (g_gx - bias) * dt   (Eq. 6)
    theta      = alpha * theta_gyro + (1 - alpha) * theta_acc         (Eq. 4)

with ``ax`` the accelerometer axis that carries flexion (``x`` by default), ``o1, o2``
the other two axes, ``gx`` the gyro axis of the flexion rotation (``y``) and ``dt``
taken from the sample stamps. The published angle is ``theta - tare`` (deg, flexion
positive): the resting angle of the last calibration is 0 deg.

Everything here is pure: :func:`update` takes the state and returns a new one. The
guards around Eq. 4:

* the first usable sample initialises theta from the accelerometer;
* a zero, negative or duplicate ``dt`` drops the sample (counted);
* a gap longer than ``gap_factor`` nominal periods re-initialises from the
  accelerometer (counted, status ``reinitialised``);
* NaN or inf anywhere, or a gyro rate beyond ``max_rate_rad_s``, rejects the sample;
* an accelerometer norm further than ``accel_norm_tolerance_g`` from 1 g skips the
  accelerometer term (gyro only, alpha = 1); once that lasts longer than
  ``accel_norm_timeout_s`` the output is marked invalid until the norm is back, and
  then theta re-initialises from the accelerometer.

:class:`BiasCalibrator` keeps the last ``duration_s`` seconds of samples and turns them
into a gyro bias (rad/s) and a tare angle, or refuses while the wrist is moving.

Accelerometer zero-g offsets come either from a bench calibration
(:func:`accel_offsets_from_flips`) or in situ from the arc the accelerometer draws while
the wrist flexes slowly (:class:`ArcAccumulator`, :func:`accel_offsets_from_arc`): in the
flexion plane the readings lie on a circle of radius 1 g around the offsets.
:func:`calibrate_at_rest` is what the node's calibrate service does with both.
"""

from collections.abc import Iterable
from dataclasses import dataclass, field, replace
import enum
import math

from wrist_fes.errors import ConfigError
from wrist_fes.estimation.imu import ImuReading, STANDARD_GRAVITY
from wrist_fes.param_spec import by_name, ParamSpec


AXES = ('x', 'y', 'z')
MPU6050_MAX_RATE_RAD_S = math.radians(2000.0)  # the largest gyro full scale, rad/s


class Status(str, enum.Enum):
    """What :func:`update` did with one sample."""

    OK = 'ok'
    INITIALISED = 'initialised'
    GYRO_ONLY = 'gyro_only'
    REINITIALISED = 'reinitialised'
    DROPPED_DT = 'dropped_dt'
    REJECTED_NONFINITE = 'rejected_nonfinite'
    REJECTED_RANGE = 'rejected_range'
    REJECTED_ACCEL_NORM = 'rejected_accel_norm'


VALID_STATUSES = frozenset({Status.OK, Status.INITIALISED, Status.GYRO_ONLY,
                            Status.REINITIALISED})


SETTINGS: tuple[ParamSpec, ...] = (
    ParamSpec('alpha', 'float', 0.0, 1.0, '-', 'gyro weight of Eq. 4 (beta = 1 - alpha)',
              default=0.95, low_open=True, high_open=True, live=True),
    ParamSpec('nominal_dt_s', 'float', 0.0, 1.0, 's', 'nominal sample period',
              default=0.01, low_open=True),
    ParamSpec('accel_axis', 'str', unit='-', doc='accelerometer axis that carries flexion',
              default='x', choices=AXES),
    ParamSpec('gyro_axis', 'str', unit='-',
              doc='gyro axis of the flexion rotation, not accel_axis', default='y',
              choices=AXES),
    ParamSpec('sign', 'int', doc='flexion sign of both axes (-1: sensor mounted reversed)',
              default=1, choices=(-1, 1)),
    ParamSpec('gyro_sign', 'int', doc='extra sign of the gyro axis relative to the '
              'accelerometer (-1 for a right-handed MPU6050 whose x tilts up in flexion)',
              default=1, choices=(-1, 1)),
    ParamSpec('gap_factor', 'float', 1.0, 1000.0, '-', 'a gap of more than this many nominal '
              'periods re-initialises from the accelerometer', default=5.0, low_open=True),
    ParamSpec('accel_norm_tolerance_g', 'float', 0.0, 1.0, 'g', 'accelerometer norm further '
              'than this from 1 g: gyro only for that sample', default=0.15, low_open=True,
              live=True),
    ParamSpec('accel_norm_timeout_s', 'float', 0.0, 60.0, 's', 'norm out of tolerance longer '
              'than this: the angle is not published', default=0.5, live=True),
    ParamSpec('max_rate_rad_s', 'float', 0.0, 1000.0, 'rad/s', 'a gyro rate beyond this '
              'rejects the sample', default=MPU6050_MAX_RATE_RAD_S, low_open=True),
    ParamSpec('rest_accel_threshold_g', 'float', 0.0, 1.0, 'g', 'calibration refuses if |a| '
              'varies by more than this in its window', default=0.15, low_open=True,
              live=True),
    ParamSpec('rest_rate_threshold_dps', 'float', 0.0, 500.0, 'deg/s', 'calibration refuses '
              'if the gyro rate varies by more than this (resting tremor stays below)',
              default=15.0, low_open=True, live=True),
    ParamSpec('rest_drift_threshold_dps', 'float', 0.0, 100.0, 'deg/s', 'calibration refuses '
              'if the accelerometer tilt drifts faster than this (a slow steady turn)',
              default=1.0, low_open=True, live=True),
    ParamSpec('accel_offset_g', 'float[]', -0.2, 0.2, 'g', 'accelerometer zero-g offsets x, '
              'y, z from a bench calibration of the sensor (docs/angle_filter.md)',
              default=[0.0, 0.0, 0.0], size=3),
)
"""The filter's settings: type, default, allowed values and unit of each field."""
_SETTING = by_name(SETTINGS)


@dataclass(frozen=True)
class FilterConfig:
    """
    Parameters of the complementary filter and of its rest calibration (:data:`SETTINGS`).

    ``alpha`` is the gyro weight of Eq. 4 (the paper: 0.95; beta = 1 - alpha). At the
    nominal period the filter's time constant is ``alpha * dt / (1 - alpha)`` (0.19 s
    at 0.95 and 100 Hz). ``accel_offset_g`` (g, per axis) is subtracted from the
    accelerometer before Eq. 5 and the norm test (see :func:`accel_offsets_from_flips`).
    """

    alpha: float = _SETTING['alpha'].default
    nominal_dt_s: float = _SETTING['nominal_dt_s'].default
    accel_axis: str = _SETTING['accel_axis'].default
    gyro_axis: str = _SETTING['gyro_axis'].default
    sign: int = _SETTING['sign'].default
    gyro_sign: int = _SETTING['gyro_sign'].default
    gap_factor: float = _SETTING['gap_factor'].default
    accel_norm_tolerance_g: float = _SETTING['accel_norm_tolerance_g'].default
    accel_norm_timeout_s: float = _SETTING['accel_norm_timeout_s'].default
    max_rate_rad_s: float = _SETTING['max_rate_rad_s'].default
    rest_accel_threshold_g: float = _SETTING['rest_accel_threshold_g'].default
    rest_rate_threshold_dps: float = _SETTING['rest_rate_threshold_dps'].default
    rest_drift_threshold_dps: float = _SETTING['rest_drift_threshold_dps'].default
    accel_offset_g: tuple[float, float, float] = tuple(_SETTING['accel_offset_g'].default)
    accel_offset_si: tuple[float, float, float] = field(init=False, repr=False, compare=False,
                                                        default=(0.0, 0.0, 0.0))
    accel_index: tuple[int, int, int] = field(init=False, repr=False, compare=False,
                                              default=(0, 1, 2))
    gyro_index: int = field(init=False, repr=False, compare=False, default=1)

    def __post_init__(self) -> None:
        """
        Check every field against :data:`SETTINGS`.

        :raises ConfigError: naming the bad field, its value and the allowed range.
        """
        for spec in SETTINGS:
            object.__setattr__(self, spec.name, spec.check(getattr(self, spec.name)))
        if self.accel_axis == self.gyro_axis:
            raise ConfigError(f'gyro_axis={self.gyro_axis!r} equals accel_axis: the flexion '
                              'rotation axis must be one of the two other axes')
        offsets = tuple(self.accel_offset_g)
        object.__setattr__(self, 'accel_offset_g', offsets)
        object.__setattr__(self, 'accel_offset_si',
                           tuple(float(v) * STANDARD_GRAVITY for v in offsets))
        i = AXES.index(self.accel_axis)
        others = tuple(k for k in range(3) if k != i)
        object.__setattr__(self, 'accel_index', (i, *others))
        object.__setattr__(self, 'gyro_index', AXES.index(self.gyro_axis))

    @property
    def time_constant_s(self) -> float:
        """Return the filter time constant alpha * dt / (1 - alpha) at the nominal dt (s)."""
        return self.alpha * self.nominal_dt_s / (1.0 - self.alpha)


@dataclass(frozen=True)
class FilterCounters:
    """Samples per outcome other than ``ok`` since the filter state was created."""

    gyro_only: int = 0
    reinitialised: int = 0
    dropped_dt: int = 0
    rejected_nonfinite: int = 0
    rejected_range: int = 0
    rejected_accel_norm: int = 0

    def bumped(self, status: Status) -> 'FilterCounters':
        """Return a copy with the counter of ``status`` incremented."""
        name = status.value
        return replace(self, **{name: getattr(self, name) + 1})


@dataclass(frozen=True)
class FilterState:
    """
    Everything :func:`update` remembers between samples.

    ``theta_rad`` is the filtered tilt before the tare (rad, flexion positive);
    ``bias_rad_s`` is the gyro bias on ``gyro_axis`` as the sensor reports it (rad/s,
    before ``sign``); ``tare_rad`` is subtracted from theta on output; ``last_t_s`` is
    the stamp of the last accepted sample (s); ``bad_norm_since_s`` the stamp where the
    current spell of accelerometer norms out of tolerance began.
    """

    theta_rad: float = 0.0
    bias_rad_s: float = 0.0
    tare_rad: float = 0.0
    initialised: bool = False
    last_t_s: float | None = None
    bad_norm_since_s: float | None = None
    counters: FilterCounters = FilterCounters()

    @property
    def angle_deg(self) -> float:
        """Return the current tared angle (deg, flexion positive)."""
        return math.degrees(self.theta_rad - self.tare_rad)


@dataclass(frozen=True)
class FilterOutput:
    """
    The result of one sample.

    ``angle_deg`` is tared flexion (deg, positive = flexion); ``rate_dps`` the
    bias-corrected gyro rate on the flexion axis (deg/s, 0 for rejected samples);
    ``t_s`` the sample's stamp (s; the last good stamp if the sample had none).
    Only outputs with ``valid`` True may be published as the wrist angle.
    """

    t_s: float
    angle_deg: float
    rate_dps: float
    status: Status

    @property
    def valid(self) -> bool:
        """Return True if the angle may be published."""
        return self.status in VALID_STATUSES


def accel_angle_rad(config: FilterConfig, accel: tuple[float, float, float]) -> float:
    """
    Return the accelerometer tilt of Eq. 5 (rad, flexion positive).

    :param accel: acceleration (m/s^2) on x, y, z; any scale works, only the direction counts.
    """
    i, o1, o2 = config.accel_index
    return config.sign * math.atan2(accel[i], math.hypot(accel[o1], accel[o2]))


def accel_norm_error_g(accel: tuple[float, float, float]) -> float:
    """Return | |a| - 1 g | in g for an acceleration in m/s^2."""
    return abs(math.hypot(accel[0], accel[1], accel[2]) / STANDARD_GRAVITY - 1.0)


def _reject(state: FilterState, reading: ImuReading, status: Status,
            **changes) -> tuple[FilterState, FilterOutput]:
    """Count a sample that gives no valid angle; the output repeats the last angle."""
    t_s = reading.t_s if math.isfinite(reading.t_s) else (state.last_t_s or 0.0)
    new = replace(state, counters=state.counters.bumped(status), **changes)
    return new, FilterOutput(t_s, new.angle_deg, 0.0, status)


def _start(state: FilterState, reading: ImuReading, theta_acc: float, rate: float,
           status: Status) -> tuple[FilterState, FilterOutput]:
    """Initialise theta from the accelerometer (first sample, gap, end of a bad-norm spell)."""
    counters = state.counters.bumped(status) if status is Status.REINITIALISED else state.counters
    new = FilterState(theta_acc, state.bias_rad_s, state.tare_rad, True, reading.t_s, None,
                      counters)
    return new, FilterOutput(reading.t_s, new.angle_deg, math.degrees(rate), status)


def update(config: FilterConfig, state: FilterState,
           reading: ImuReading) -> tuple[FilterState, FilterOutput]:
    """
    Run one sample through the complementary filter (Eq. 4-6); never raises on data.

    :param config: filter parameters.
    :param state: the state returned by the previous call (``FilterState()`` at start).
    :param reading: one IMU sample (s, m/s^2, rad/s).
    :returns: the new state and the output of this sample. The output angle is always
        finite; it is only to be published when ``output.valid``.
    """
    if not reading.is_finite():
        return _reject(state, reading, Status.REJECTED_NONFINITE)
    raw_rate = reading.gyro[config.gyro_index]
    if abs(raw_rate) > config.max_rate_rad_s:
        return _reject(state, reading, Status.REJECTED_RANGE)
    rate = config.sign * config.gyro_sign * (raw_rate - state.bias_rad_s)
    accel = reading.accel
    if config.accel_offset_g != (0.0, 0.0, 0.0):
        off = config.accel_offset_si
        accel = (accel[0] - off[0], accel[1] - off[1], accel[2] - off[2])
    norm_ok = accel_norm_error_g(accel) <= config.accel_norm_tolerance_g
    if not state.initialised:
        if not norm_ok:
            return _reject(state, reading, Status.REJECTED_ACCEL_NORM, last_t_s=reading.t_s)
        return _start(state, reading, accel_angle_rad(config, accel), rate, Status.INITIALISED)
    assert state.last_t_s is not None  # set whenever the state is initialised
    dt = reading.t_s - state.last_t_s
    if not dt > 0.0:
        return _reject(state, reading, Status.DROPPED_DT)
    if dt > config.gap_factor * config.nominal_dt_s:
        if not norm_ok:
            return _reject(state, reading, Status.REJECTED_ACCEL_NORM, initialised=False,
                           last_t_s=reading.t_s, bad_norm_since_s=None)
        return _start(state, reading, accel_angle_rad(config, accel), rate,
                      Status.REINITIALISED)
    theta_gyro = state.theta_rad + rate * dt  # Eq. 6
    since = state.bad_norm_since_s
    if norm_ok:
        if since is not None and state.last_t_s - since > config.accel_norm_timeout_s:
            return _start(state, reading, accel_angle_rad(config, accel), rate,
                          Status.REINITIALISED)
        alpha = config.alpha
        theta = alpha * theta_gyro + (1.0 - alpha) * accel_angle_rad(config, accel)  # Eq. 4
        new = FilterState(theta, state.bias_rad_s, state.tare_rad, True, reading.t_s, None,
                          state.counters)
        return new, FilterOutput(reading.t_s, new.angle_deg, math.degrees(rate), Status.OK)
    since = reading.t_s if since is None else since
    if reading.t_s - since > config.accel_norm_timeout_s:
        # theta stays: the next good sample re-initialises from the accelerometer.
        return _reject(state, reading, Status.REJECTED_ACCEL_NORM, last_t_s=reading.t_s,
                       bad_norm_since_s=since)
    new = FilterState(theta_gyro, state.bias_rad_s, state.tare_rad, True, reading.t_s, since,
                      state.counters.bumped(Status.GYRO_ONLY))
    return new, FilterOutput(reading.t_s, new.angle_deg, math.degrees(rate), Status.GYRO_ONLY)


def run(config: FilterConfig, readings: Iterable[ImuReading],
        state: FilterState | None = None) -> tuple[FilterState, list[FilterOutput]]:
    """
    Run :func:`update` over a sequence of readings (offline analysis, benchmarks).

    :returns: the final state and the list of :class:`FilterOutput`, one per reading.
    """
    state = FilterState() if state is None else state
    outputs = []
    for reading in readings:
        state, out = update(config, state, reading)
        outputs.append(out)
    return state, outputs
