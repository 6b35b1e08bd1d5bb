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

from collections import deque
from dataclasses import dataclass, field, replace
import enum
import math
from typing import Deque, Dict, Iterable, List, Optional, Sequence, Tuple

import numpy as np
from scipy.optimize import least_squares

from wrist_fes.core.errors import ConfigError
from wrist_fes.core.imu import ImuReading, STANDARD_GRAVITY, Vector3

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


def _check_range(name: str, value: float, low: float, high: float, *,
                 low_open: bool = False, high_open: bool = False, unit: str = '') -> None:
    """Raise ConfigError naming ``name`` unless ``value`` is a number in the interval."""
    ok = (isinstance(value, (int, float)) and not isinstance(value, bool)
          and math.isfinite(value)
          and (value > low if low_open else value >= low)
          and (value < high if high_open else value <= high))
    if not ok:
        interval = f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"
        raise ConfigError(f'{name}={value!r} is out of range: allowed {interval} {unit}'.rstrip())


@dataclass(frozen=True)
class FilterConfig:
    """
    Parameters of the complementary filter and of its rest calibration.

    ``alpha`` is the gyro weight of Eq. 4 (the paper: 0.95; beta = 1 - alpha). At the
    nominal period the filter's time constant is ``alpha * dt / (1 - alpha)`` (0.19 s
    at 0.95 and 100 Hz). ``accel_offset_g`` (g, per axis) is subtracted from the
    accelerometer before Eq. 5 and the norm test (see :func:`accel_offsets_from_flips`).
    """

    alpha: float = 0.95
    nominal_dt_s: float = 0.01
    accel_axis: str = 'x'
    gyro_axis: str = 'y'
    sign: int = 1
    gyro_sign: int = 1
    gap_factor: float = 5.0
    accel_norm_tolerance_g: float = 0.15
    accel_norm_timeout_s: float = 0.5
    max_rate_rad_s: float = MPU6050_MAX_RATE_RAD_S
    rest_accel_threshold_g: float = 0.15
    rest_rate_threshold_dps: float = 15.0
    rest_drift_threshold_dps: float = 1.0
    accel_offset_g: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    accel_offset_si: Tuple[float, float, float] = field(init=False, repr=False, compare=False,
                                                        default=(0.0, 0.0, 0.0))
    accel_index: Tuple[int, int, int] = field(init=False, repr=False, compare=False,
                                              default=(0, 1, 2))
    gyro_index: int = field(init=False, repr=False, compare=False, default=1)

    def __post_init__(self) -> None:
        """
        Check every field.

        :raises ConfigError: naming the bad field, its value and the allowed range.
        """
        _check_range('alpha', self.alpha, 0.0, 1.0, low_open=True, high_open=True)
        _check_range('nominal_dt_s', self.nominal_dt_s, 0.0, 1.0, low_open=True, unit='s')
        for name in ('accel_axis', 'gyro_axis'):
            value = getattr(self, name)
            if value not in AXES:
                raise ConfigError(f'{name}={value!r} is not allowed: one of x, y, z')
        if self.accel_axis == self.gyro_axis:
            raise ConfigError(f'gyro_axis={self.gyro_axis!r} equals accel_axis: the flexion '
                              'rotation axis must be one of the two other axes')
        for name in ('sign', 'gyro_sign'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value not in (-1, 1):
                raise ConfigError(f'{name}={value!r} is not allowed: one of -1, 1')
        _check_range('gap_factor', self.gap_factor, 1.0, 1000.0, low_open=True)
        _check_range('accel_norm_tolerance_g', self.accel_norm_tolerance_g, 0.0, 1.0,
                     low_open=True, unit='g')
        _check_range('accel_norm_timeout_s', self.accel_norm_timeout_s, 0.0, 60.0, unit='s')
        _check_range('max_rate_rad_s', self.max_rate_rad_s, 0.0, 1000.0, low_open=True,
                     unit='rad/s')
        _check_range('rest_accel_threshold_g', self.rest_accel_threshold_g, 0.0, 1.0,
                     low_open=True, unit='g')
        _check_range('rest_rate_threshold_dps', self.rest_rate_threshold_dps, 0.0, 500.0,
                     low_open=True, unit='deg/s')
        _check_range('rest_drift_threshold_dps', self.rest_drift_threshold_dps, 0.0, 100.0,
                     low_open=True, unit='deg/s')
        offsets = self.accel_offset_g
        if not (isinstance(offsets, (tuple, list)) and len(offsets) == 3):
            raise ConfigError(f'accel_offset_g={offsets!r} is not allowed: three offsets '
                              '(x, y, z) in g, each in [-0.2, 0.2]')
        for value in offsets:
            _check_range('accel_offset_g', value, -0.2, 0.2, unit='g (each of x, y, z)')
        object.__setattr__(self, 'accel_offset_g', tuple(float(v) for v in offsets))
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
    last_t_s: Optional[float] = None
    bad_norm_since_s: Optional[float] = None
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


def accel_angle_rad(config: FilterConfig, accel: Tuple[float, float, float]) -> float:
    """
    Return the accelerometer tilt of Eq. 5 (rad, flexion positive).

    :param accel: acceleration (m/s^2) on x, y, z; any scale works, only the direction counts.
    """
    i, o1, o2 = config.accel_index
    return config.sign * math.atan2(accel[i], math.hypot(accel[o1], accel[o2]))


def accel_norm_error_g(accel: Tuple[float, float, float]) -> float:
    """Return | |a| - 1 g | in g for an acceleration in m/s^2."""
    return abs(math.hypot(accel[0], accel[1], accel[2]) / STANDARD_GRAVITY - 1.0)


def accel_offsets_from_flips(z_up: Vector3, z_down: Vector3, x_up: Vector3,
                             x_down: Vector3) -> Tuple[float, float, float]:
    """
    Return the accelerometer zero-g offsets (g) from four resting poses of the sensor.

    A bench calibration before mounting: each argument is the mean acceleration (m/s^2)
    over a few seconds with the sensor still and the named axis pointing up or down
    (gravity then reads +1 g or -1 g on it). The offset of an axis is the mean of its
    up and down readings; y, which these poses keep horizontal, is the mean over all
    four. Feed the result to :attr:`FilterConfig.accel_offset_g`. Offsets matter because
    Eq. 5 turns them into an angle error that changes with the angle, which a tare at
    rest cannot remove.
    """
    g = STANDARD_GRAVITY
    return ((x_up[0] + x_down[0]) / (2.0 * g),
            (z_up[1] + z_down[1] + x_up[1] + x_down[1]) / (4.0 * g),
            (z_up[2] + z_down[2]) / (2.0 * g))


def _reject(state: FilterState, reading: ImuReading, status: Status,
            **changes) -> Tuple[FilterState, FilterOutput]:
    """Count a sample that gives no valid angle; the output repeats the last angle."""
    t_s = reading.t_s if math.isfinite(reading.t_s) else (state.last_t_s or 0.0)
    new = replace(state, counters=state.counters.bumped(status), **changes)
    return new, FilterOutput(t_s, new.angle_deg, 0.0, status)


def _start(state: FilterState, reading: ImuReading, theta_acc: float, rate: float,
           status: Status) -> Tuple[FilterState, FilterOutput]:
    """Initialise theta from the accelerometer (first sample, gap, end of a bad-norm spell)."""
    counters = state.counters.bumped(status) if status is Status.REINITIALISED else state.counters
    new = FilterState(theta_acc, state.bias_rad_s, state.tare_rad, True, reading.t_s, None,
                      counters)
    return new, FilterOutput(reading.t_s, new.angle_deg, math.degrees(rate), status)


def update(config: FilterConfig, state: FilterState,
           reading: ImuReading) -> Tuple[FilterState, FilterOutput]:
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
        state: Optional[FilterState] = None) -> Tuple[FilterState, List[FilterOutput]]:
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


@dataclass(frozen=True)
class CalibrationResult:
    """
    The outcome of a rest calibration.

    On success (``ok``) ``bias_rad_s`` is the mean gyro reading on the flexion axis
    (rad/s, sensor sign) and ``tare_rad`` the mean accelerometer tilt (rad, flexion
    positive). ``reason`` says why a calibration was refused. The motion measures, each
    against its own threshold of :class:`FilterConfig`: ``accel_dev_g`` = max deviation
    of |a| from its window mean (g; a constant offset of the sensor does not count);
    ``rate_dev_dps`` = max deviation of the gyro vector from its window mean (deg/s;
    tremor shows here); ``tilt_rate_dps`` = drift of the accelerometer tilt between the
    two halves of the window (deg/s; catches a slow steady turn the gyro alone would
    mistake for bias).
    """

    ok: bool
    reason: str
    bias_rad_s: float = 0.0
    tare_rad: float = 0.0
    t_end_s: float = 0.0
    duration_s: float = 0.0
    n_samples: int = 0
    accel_dev_g: float = 0.0
    rate_dev_dps: float = 0.0
    tilt_rate_dps: float = 0.0

    @property
    def bias_dps(self) -> float:
        """Return the gyro bias in deg/s."""
        return math.degrees(self.bias_rad_s)

    @property
    def tare_deg(self) -> float:
        """Return the tare (resting) angle in deg."""
        return math.degrees(self.tare_rad)


def apply_calibration(state: FilterState, result: CalibrationResult) -> FilterState:
    """
    Return the state with a successful calibration's bias and tare applied.

    theta is set to the resting tilt, so the tared output starts at 0 deg.

    :raises ConfigError: if ``result`` is a refusal.
    """
    if not result.ok:
        raise ConfigError(f'cannot apply a refused calibration: {result.reason}')
    last_t = state.last_t_s if state.last_t_s is not None else result.t_end_s
    return replace(state, bias_rad_s=result.bias_rad_s, tare_rad=result.tare_rad,
                   theta_rad=result.tare_rad, initialised=True, last_t_s=last_t,
                   bad_norm_since_s=None)


class BiasCalibrator:
    """
    A rolling window of the last ``duration_s`` seconds of IMU samples.

    :meth:`evaluate` turns the window into a gyro bias and a tare angle, or refuses if
    the window is short or the wrist moved (acceleration or rate above the config's
    rest thresholds). Non-finite samples and samples with dt <= 0 are ignored; a gap
    longer than ``gap_factor`` nominal periods empties the window (rest not proven).
    """

    def __init__(self, config: FilterConfig, duration_s: float) -> None:
        """
        Create an empty window.

        :param config: axes, sign, nominal dt, gap factor and rest thresholds.
        :param duration_s: window length (s), > 0 and <= 60.
        :raises ConfigError: if ``duration_s`` is out of range.
        """
        _check_range('calibration_s', duration_s, 0.0, 60.0, low_open=True, unit='s')
        self.config = config
        self.duration_s = float(duration_s)
        self._window: Deque[ImuReading] = deque()

    def clear(self) -> None:
        """Forget every sample."""
        self._window.clear()

    @property
    def covered_s(self) -> float:
        """Return the time the window covers (s): its span plus one nominal period."""
        if not self._window:
            return 0.0
        return self._window[-1].t_s - self._window[0].t_s + self.config.nominal_dt_s

    @property
    def full(self) -> bool:
        """Return True once the window covers ``duration_s`` (within half a period)."""
        return self.covered_s >= self.duration_s - 0.5 * self.config.nominal_dt_s

    def mean_accel(self) -> Tuple[float, float, float]:
        """Return the window's mean acceleration (m/s^2; zeros if empty)."""
        if not self._window:
            return (0.0, 0.0, 0.0)
        acc = np.mean(np.array([r.accel for r in self._window]), axis=0)
        return (float(acc[0]), float(acc[1]), float(acc[2]))

    def add(self, reading: ImuReading) -> None:
        """Append one sample and drop the ones older than the window."""
        if not reading.is_finite() or max(map(abs, reading.gyro)) > self.config.max_rate_rad_s:
            return
        window = self._window
        if window:
            dt = reading.t_s - window[-1].t_s
            if not dt > 0.0:
                return
            if dt > self.config.gap_factor * self.config.nominal_dt_s:
                window.clear()
        window.append(reading)
        period = self.config.nominal_dt_s
        while len(window) > 1 and reading.t_s - window[1].t_s + period >= self.duration_s:
            window.popleft()

    def evaluate(self, config: Optional[FilterConfig] = None) -> CalibrationResult:
        """
        Compute bias and tare from the window, or say why not.

        :param config: evaluate with this config instead of ``self.config`` (e.g. with new
            accelerometer offsets, see :func:`calibrate_at_rest`); the window is unchanged.
        :returns: a result with ``ok`` False and a ``reason`` naming the measured motion
            and its threshold if the wrist was not at rest or the window is too short.
        """
        cfg = self.config if config is None else config
        covered = self.covered_s
        if not self.full:
            return CalibrationResult(False, f'not enough rest data yet: {covered:.2f} s of '
                                     f'{self.duration_s:.2f} s', duration_s=covered,
                                     n_samples=len(self._window))
        t = np.array([r.t_s for r in self._window])
        acc = np.array([r.accel for r in self._window]) - np.array(cfg.accel_offset_si)
        gyr = np.array([r.gyro for r in self._window])
        with np.errstate(all='ignore'):  # absurd values give inf or nan: refused below
            norm = np.linalg.norm(acc, axis=1)
            accel_dev = float(np.max(np.abs(norm - norm.mean()))) / STANDARD_GRAVITY
            rate_dev = math.degrees(float(np.max(np.linalg.norm(gyr - gyr.mean(axis=0),
                                                                axis=1))))
            i, o1, o2 = cfg.accel_index
            tilt = cfg.sign * np.arctan2(acc[:, i], np.hypot(acc[:, o1], acc[:, o2]))
            half = len(tilt) // 2
            drift = float(tilt[half:].mean() - tilt[:half].mean())
            span = float(t[half:].mean() - t[:half].mean())
            tilt_rate = abs(math.degrees(drift)) / max(span, cfg.nominal_dt_s)
        measures = {'t_end_s': float(t[-1]), 'duration_s': covered, 'n_samples': len(t),
                    'accel_dev_g': accel_dev, 'rate_dev_dps': rate_dev,
                    'tilt_rate_dps': tilt_rate}
        reason = _motion_reason(cfg, accel_dev, rate_dev, tilt_rate)
        if reason:
            return CalibrationResult(False, reason, **measures)
        bias = float(gyr[:, cfg.gyro_index].mean())
        return CalibrationResult(True, 'at rest', bias_rad_s=bias, tare_rad=float(tilt.mean()),
                                 **measures)


def _motion_reason(cfg: FilterConfig, accel_dev: float, rate_dev: float,
                   tilt_rate: float) -> str:
    """Return why the window is not at rest, or '' if it is (nan counts as moving)."""
    if not accel_dev <= cfg.rest_accel_threshold_g:  # also catches nan
        return (f'wrist is moving: acceleration magnitude varies by {accel_dev:.3f} g, '
                f'above rest_accel_threshold_g {cfg.rest_accel_threshold_g:g} g')
    if not rate_dev <= cfg.rest_rate_threshold_dps:
        return (f'wrist is moving: gyro rate varies by {rate_dev:.2f} deg/s, above '
                f'rest_rate_threshold_dps {cfg.rest_rate_threshold_dps:g} deg/s')
    if not tilt_rate <= cfg.rest_drift_threshold_dps:
        return (f'wrist is moving: accelerometer tilt drifts at {tilt_rate:.2f} deg/s, above '
                f'rest_drift_threshold_dps {cfg.rest_drift_threshold_dps:g} deg/s')
    return ''


# --- Accelerometer offsets in situ: a circle fit to the flexion arc ------------------

ACCEL_OFFSET_LIMIT_G = 0.2  # the accel_offset_g parameter's range, g (each axis)
ARC_MIN_SPAN_DEG = 30.0
ARC_MIN_SAMPLES = 20
ARC_MAX_RESIDUAL_G = 0.005
ARC_RADIUS_RANGE_G = (0.9, 1.1)
NOT_ENOUGH_ARC = 'not enough arc'  # every refusal for lack of data starts with this


@dataclass(frozen=True)
class ArcFit:
    """
    The outcome of a circle fit to the flexion arc of the accelerometer.

    ``offset_g`` (g; x, y, z) holds the fitted centre on the two axes of the flexion
    plane and the given out-of-plane offset (not observable from the arc). ``span_deg``
    is the arc's angle about the fitted centre (deg), ``radius_g`` the fitted radius (g;
    1 for a perfect sensor, a scale error changes it), ``residual_g`` the rms distance of
    the points from the circle (g) and ``n_samples`` the number of points fitted. ``ok``
    False: the offsets must not be used, ``reason`` says why (naming value and limit).
    """

    ok: bool
    reason: str
    offset_g: Tuple[float, float, float] = (0.0, 0.0, 0.0)
    span_deg: float = 0.0
    radius_g: float = 0.0
    residual_g: float = 0.0
    n_samples: int = 0

    @property
    def offset_mg(self) -> Tuple[float, float, float]:
        """Return the offsets in mg."""
        return tuple(1e3 * v for v in self.offset_g)

    @property
    def enough_arc(self) -> bool:
        """Return False if the fit was refused for lack of data (short arc, few samples)."""
        return self.ok or not self.reason.startswith(NOT_ENOUGH_ARC)


def arc_plane_axes(config: FilterConfig) -> Tuple[int, int, int]:
    """
    Return the axis indices (flexion axis, other in-plane axis, rotation axis).

    Flexion turns gravity about the gyro axis, in the plane of ``accel_axis`` and the
    third axis (x and z for the default config).
    """
    i, j = config.accel_index[0], config.gyro_index
    k = next(a for a in range(3) if a not in (i, j))
    return i, k, j


def _circle_fit(u: np.ndarray, v: np.ndarray, w: np.ndarray) -> Tuple[float, float, float]:
    """Return the weighted geometric circle fit (centre u, centre v, radius), free radius."""
    # Algebraic (Kasa) start: u^2 + v^2 = 2 bu u + 2 bv v + c, then geometric refinement.
    sw = np.sqrt(w)
    a = np.column_stack([2.0 * u, 2.0 * v, np.ones_like(u)]) * sw[:, None]
    sol, *_ = np.linalg.lstsq(a, (u * u + v * v) * sw, rcond=None)
    r0 = math.sqrt(max(sol[2] + sol[0] ** 2 + sol[1] ** 2, 1e-12))
    start = np.array([sol[0], sol[1], r0])
    if not np.all(np.isfinite(start)) or not 0.5 < r0 < 2.0:
        start = np.array([0.0, 0.0, 1.0])
    fit = least_squares(lambda p: sw * (np.hypot(u - p[0], v - p[1]) - p[2]), start,
                        method='lm')
    bu, bv, r = (float(x) for x in fit.x)
    return bu, bv, abs(r)


def accel_offsets_from_arc(config: FilterConfig, accel: Sequence[Vector3], *,
                           weights: Optional[Sequence[float]] = None,
                           out_of_plane_offset_g: float = 0.0,
                           min_span_deg: float = ARC_MIN_SPAN_DEG,
                           min_samples: int = ARC_MIN_SAMPLES,
                           max_residual_g: float = ARC_MAX_RESIDUAL_G,
                           radius_range_g: Tuple[float, float] = ARC_RADIUS_RANGE_G) -> ArcFit:
    """
    Return the accelerometer offsets (g) from samples of a slow flexion arc, or a refusal.

    While the wrist flexes, gravity turns in the flexion plane (x-z by default), so the
    readings of those two axes lie on a circle of radius 1 g whose centre is their
    zero-g offsets. The fit is geometric with a free radius (which absorbs a common
    scale error of the sensor). The samples must be free of the hand's own acceleration:
    pass smoothed, slow samples, e.g. :meth:`ArcAccumulator.points`.

    :param config: axes of the filter (the flexion plane).
    :param accel: accelerometer samples (m/s^2, x, y, z), not offset-corrected.
    :param out_of_plane_offset_g: the offset of the rotation axis (g), copied to the
        result (it enters Eq. 5 only to second order and the arc does not show it).
    :returns: an :class:`ArcFit`; ``ok`` False with the reason for a short arc (below
        ``min_span_deg``), fewer than ``min_samples`` points, a radius outside
        ``radius_range_g``, an rms residual above ``max_residual_g`` or an offset
        outside [-0.2, 0.2] g.
    """
    pts = np.asarray(accel, dtype=float).reshape(-1, 3) / STANDARD_GRAVITY
    w = (np.ones(len(pts)) if weights is None
         else np.asarray(weights, dtype=float).reshape(-1))
    if len(w) != len(pts):
        raise ConfigError(f'weights: {len(w)} values for {len(pts)} samples; need one each')
    good = np.all(np.isfinite(pts), axis=1) & np.isfinite(w) & (w > 0.0)
    pts, w = pts[good], w[good] / max(float(np.max(w[good], initial=0.0)), 1e-300)
    n = len(pts)
    if n < min_samples:
        return ArcFit(False, f'{NOT_ENOUGH_ARC} samples: {n} points, need at least '
                      f'{min_samples} (flex the wrist slowly, e.g. identification ramps)',
                      n_samples=n)
    i, k, j = arc_plane_axes(config)
    u, v = pts[:, i], pts[:, k]
    raw_span = _span_deg(u, v)
    if raw_span < min_span_deg:
        return ArcFit(False, f'{NOT_ENOUGH_ARC}: span {raw_span:.1f} deg, need at least '
                      f'{min_span_deg:g} deg (flex the wrist slowly through it)',
                      span_deg=raw_span, n_samples=n)
    bu, bv, r = _circle_fit(u, v, w)
    residual = float(np.sqrt(np.average((np.hypot(u - bu, v - bv) - r) ** 2, weights=w)))
    span = _span_deg(u - bu, v - bv)
    offset = [0.0, 0.0, 0.0]
    offset[i], offset[k], offset[j] = bu, bv, float(out_of_plane_offset_g)
    found = {'offset_g': tuple(offset), 'span_deg': span, 'radius_g': r,
             'residual_g': residual, 'n_samples': n}
    reason = ''
    if not all(math.isfinite(x) for x in (bu, bv, r, residual)):
        reason = 'circle fit failed (not finite)'
    elif span < min_span_deg:
        reason = (f'{NOT_ENOUGH_ARC}: span {span:.1f} deg about the fitted centre, need '
                  f'at least {min_span_deg:g} deg')
    elif not radius_range_g[0] <= r <= radius_range_g[1]:
        reason = (f'fitted radius {r:.4f} g is implausible: allowed {radius_range_g[0]:g} '
                  f'to {radius_range_g[1]:g} g (a scale error or movement acceleration)')
    elif residual > max_residual_g:
        reason = (f'fit residual {1e3 * residual:.2f} mg rms above {1e3 * max_residual_g:g} '
                  'mg: the points are not on a circle (movement acceleration?)')
    else:
        for name, value in zip(AXES, offset):
            if abs(value) > ACCEL_OFFSET_LIMIT_G:
                reason = (f'fitted offset {name} = {value:+.3f} g is out of range: allowed '
                          f'[-{ACCEL_OFFSET_LIMIT_G:g}, {ACCEL_OFFSET_LIMIT_G:g}] g')
                break
    if reason:
        return ArcFit(False, reason, **found)
    return ArcFit(True, 'ok', **found)


def _span_deg(u: np.ndarray, v: np.ndarray) -> float:
    """Return the angular span (deg) of the points (u, v) about the origin."""
    phi = np.arctan2(u, v)
    mean = math.atan2(float(np.mean(np.sin(phi))), float(np.mean(np.cos(phi))))
    rel = np.angle(np.exp(1j * (phi - mean)))  # wrapped to (-pi, pi] about the mean
    return math.degrees(float(rel.max() - rel.min())) if len(rel) else 0.0


class ArcAccumulator:
    """
    Slow, smoothed accelerometer samples of a session, kept in bins of flexion angle.

    :meth:`add` takes every IMU reading. A moving average over ``smooth_s`` removes
    tremor and noise; a smoothed sample is kept only if the wrist moved slowly in its
    window (mean rate within ``max_rate_dps``, rate change within
    ``max_angular_accel_dps2``, |a| within ``norm_tolerance_g`` of 1 g), so that the
    hand's own acceleration stays small. Kept samples go into bins of ``bin_deg`` of
    raw accelerometer tilt in the flexion plane; each bin holds a running mean that
    forgets with a memory of ``bin_memory`` samples. Memory is bounded: at most
    ``360 / bin_deg`` bins plus the smoothing window, however long the session.
    :meth:`fit` fits the circle to the bin means, each weighted by its sample count
    (at most ``bin_memory``): the angles where the wrist dwelt (rest, the top of a
    ramp) have the least movement acceleration. The moving average of a turning vector
    is shorter than the vector; that is undone from the mean rate. Not corrected: the
    centripetal acceleration of the sensor (``r * rate^2`` along the hand, 1.5 mg at
    26 deg/s and 7 cm), which pushes the mid-range points out: on the virtual rig (S1,
    S2, seeds 0-5, 3 ramps) the centre came out 3-5 mg off, always towards the arc.
    """

    def __init__(self, config: FilterConfig, smooth_s: float = 0.25, bin_deg: float = 1.0,
                 bin_memory: int = 1000, max_rate_dps: float = 40.0,
                 max_angular_accel_dps2: float = 30.0,
                 norm_tolerance_g: float = 0.25) -> None:
        """
        Create an empty accumulator.

        :param config: axes, nominal dt and gap factor of the filter.
        :param smooth_s: moving-average length (s), in [0.02, 5].
        :param bin_deg: bin width (deg), in [0.1, 10].
        :param bin_memory: samples per bin after which older ones fade (also the largest
            weight of a bin in the fit), in [1, 1e6].
        :param max_rate_dps: largest |mean flexion rate| kept (deg/s), > 0.
        :param max_angular_accel_dps2: largest |rate change| / window kept (deg/s^2), > 0.
        :param norm_tolerance_g: largest | |a| - 1 g | kept (g), in (0, 1].
        :raises ConfigError: naming a value out of range.
        """
        _check_range('smooth_s', smooth_s, 0.02, 5.0, unit='s')
        _check_range('bin_deg', bin_deg, 0.1, 10.0, unit='deg')
        _check_range('bin_memory', bin_memory, 1.0, 1e6)
        _check_range('max_rate_dps', max_rate_dps, 0.0, 2000.0, low_open=True, unit='deg/s')
        _check_range('max_angular_accel_dps2', max_angular_accel_dps2, 0.0, 1e5,
                     low_open=True, unit='deg/s^2')
        _check_range('norm_tolerance_g', norm_tolerance_g, 0.0, 1.0, low_open=True, unit='g')
        self.config = config
        self.window_n = max(2, int(round(smooth_s / config.nominal_dt_s)))
        self.bin_deg = float(bin_deg)
        self.bin_memory = float(bin_memory)
        self.max_rate_rad_s = math.radians(max_rate_dps)
        self.max_angular_accel_rad_s2 = math.radians(max_angular_accel_dps2)
        self.norm_tolerance_g = float(norm_tolerance_g)
        self._window: Deque[Tuple[float, float, float, float, float]] = deque()
        self._sums = [0.0, 0.0, 0.0, 0.0]
        self._since_resum = 0
        self._bins: Dict[int, List[float]] = {}  # bin -> [weight, sum ax, sum ay, sum az]
        self.n_kept = 0
        self.n_rejected_motion = 0

    def clear(self) -> None:
        """Forget every sample and bin."""
        self._window.clear()
        self._sums = [0.0, 0.0, 0.0, 0.0]
        self._bins.clear()
        self.n_kept = 0
        self.n_rejected_motion = 0

    @property
    def n_bins(self) -> int:
        """Return the number of angle bins holding data."""
        return len(self._bins)

    @property
    def span_deg(self) -> float:
        """Return the span of raw tilt covered by the bins (deg; 0 if empty)."""
        if not self._bins:
            return 0.0
        return (max(self._bins) - min(self._bins) + 1) * self.bin_deg

    def add(self, reading: ImuReading, bias_rad_s: float = 0.0) -> None:
        """
        Take one IMU reading (s, m/s^2, rad/s; raw, not offset-corrected).

        :param bias_rad_s: the current gyro bias on the flexion axis (rad/s), for the
            rate gate only.
        """
        cfg = self.config
        window = self._window
        if not reading.is_finite():
            self._reset_window()  # lost data: the average would straddle a hole
            return
        if window:
            dt = reading.t_s - window[-1][0]
            if not dt > 0.0:
                return
            if dt > cfg.gap_factor * cfg.nominal_dt_s:
                self._reset_window()
        a = reading.accel
        item = (reading.t_s, a[0], a[1], a[2], reading.gyro[cfg.gyro_index])
        window.append(item)
        sums = self._sums
        for m in range(4):
            sums[m] += item[m + 1]
        if len(window) > self.window_n:
            old = window.popleft()
            for m in range(4):
                sums[m] -= old[m + 1]
            self._since_resum += 1
            if self._since_resum >= 10 * self.window_n:  # bound the rounding drift
                self._sums = sums = [sum(w[m + 1] for w in window) for m in range(4)]
                self._since_resum = 0
        if len(window) == self.window_n:
            self._keep(sums, bias_rad_s)

    def _reset_window(self) -> None:
        self._window.clear()
        self._sums = [0.0, 0.0, 0.0, 0.0]
        self._since_resum = 0

    def _keep(self, sums: List[float], bias_rad_s: float) -> None:
        window = self._window
        n = len(window)
        ax, ay, az, rate = (s / n for s in sums)
        span = window[-1][0] - window[0][0]
        angular_accel = abs(window[-1][4] - window[0][4]) / max(span, self.config.nominal_dt_s)
        norm = math.sqrt(ax * ax + ay * ay + az * az) / STANDARD_GRAVITY
        if (abs(rate - bias_rad_s) > self.max_rate_rad_s
                or angular_accel > self.max_angular_accel_rad_s2
                or abs(norm - 1.0) > self.norm_tolerance_g):
            self.n_rejected_motion += 1
            return
        # The mean of a vector turning by phi per sample is shorter by the factor
        # sin(n phi / 2) / (n sin(phi / 2)) (0.7 mg at 30 deg/s over 0.25 s): undo it in
        # the flexion plane (the offset is scaled too, by less than 0.1 % of itself).
        phi = (rate - bias_rad_s) * span / max(n - 1, 1)
        shrink = (math.sin(n * phi / 2.0) / (n * math.sin(phi / 2.0))
                  if abs(phi) > 1e-9 else 1.0)
        i, k, _ = arc_plane_axes(self.config)
        mean = [ax, ay, az]
        mean[i] /= shrink
        mean[k] /= shrink
        ax, ay, az = mean
        key = math.floor(math.degrees(math.atan2(mean[i], mean[k])) / self.bin_deg)
        cell = self._bins.get(key)
        if cell is None:
            self._bins[key] = [1.0, ax, ay, az]
        else:
            if cell[0] >= self.bin_memory:  # a running mean that forgets old samples
                keep = (self.bin_memory - 1.0) / self.bin_memory
                for m in range(4):
                    cell[m] *= keep
            cell[0] += 1.0
            cell[1] += ax
            cell[2] += ay
            cell[3] += az
        self.n_kept += 1

    def points(self) -> np.ndarray:
        """Return the bin means, one row (ax, ay, az) per bin (m/s^2), by angle."""
        if not self._bins:
            return np.zeros((0, 3))
        return np.array([[c[1] / c[0], c[2] / c[0], c[3] / c[0]]
                         for _, c in sorted(self._bins.items())])

    def weights(self) -> np.ndarray:
        """Return each bin's weight (samples, at most ``bin_memory``), as :meth:`points`."""
        return np.array([c[0] for _, c in sorted(self._bins.items())])

    def fit(self, out_of_plane_offset_g: float = 0.0, **limits) -> ArcFit:
        """Fit the circle to the bin means (see :func:`accel_offsets_from_arc`)."""
        return accel_offsets_from_arc(self.config, self.points(), weights=self.weights(),
                                      out_of_plane_offset_g=out_of_plane_offset_g, **limits)


@dataclass(frozen=True)
class RestCalibration:
    """
    What :func:`calibrate_at_rest` decided.

    ``config`` is the filter config to use from now on (new offsets if ``arc_applied``),
    ``calibration`` the rest calibration to apply (if ``ok``; computed with ``config``),
    ``arc`` the arc fit (None if none was tried) and ``arc_note`` says in words what was
    done with the offsets, or why nothing.
    """

    config: FilterConfig
    calibration: CalibrationResult
    arc: Optional[ArcFit]
    arc_applied: bool
    arc_note: str

    @property
    def ok(self) -> bool:
        """Return True if the rest calibration succeeded (to be applied)."""
        return self.calibration.ok


def calibrate_at_rest(config: FilterConfig, calibrator: BiasCalibrator,
                      arc: Optional[ArcAccumulator] = None,
                      offsets_fixed: bool = False) -> RestCalibration:
    """
    Compute bias and tare at rest and, if the arc fit is good, new accelerometer offsets.

    The offsets only change here, when the window is at rest: then bias and tare are
    recomputed with the new offsets, so applying the result (:func:`apply_calibration`)
    keeps the resting angle at 0 deg and nothing jumps.

    :param config: the current filter config.
    :param calibrator: the rest window.
    :param arc: the session's arc samples, or None (arc offsets off).
    :param offsets_fixed: True if the offsets come from a bench calibration, which wins.
    """
    result = calibrator.evaluate(config)
    if not result.ok:
        return RestCalibration(config, result, None, False, 'offsets unchanged (not at rest)')
    if arc is None:
        return RestCalibration(config, result, None, False, 'arc offsets off')
    if offsets_fixed:
        return RestCalibration(config, result, None, False,
                               'arc offsets not applied: accel_offset_g is set (the bench '
                               'calibration wins)')
    _, _, j = arc_plane_axes(config)
    fit = arc.fit(out_of_plane_offset_g=config.accel_offset_g[j])
    if not fit.ok:
        return RestCalibration(config, result, fit, False,
                               f'arc offsets not applied: {fit.reason}')
    new_config = replace(config, accel_offset_g=fit.offset_g)
    again = calibrator.evaluate(new_config)
    if not again.ok:
        return RestCalibration(config, result, fit, False, 'arc offsets not applied: with '
                               f'them the rest check refused: {again.reason}')
    x, y, z = fit.offset_mg
    return RestCalibration(new_config, again, fit, True,
                           f'accel offsets from the arc applied: x {x:+.1f} mg, y {y:+.1f} '
                           f'mg, z {z:+.1f} mg (span {fit.span_deg:.1f} deg, radius '
                           f'{fit.radius_g:.4f} g, residual {1e3 * fit.residual_g:.2f} mg, '
                           f'{fit.n_samples} points)')
