# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Rest calibration of the angle filter: gyro bias and tare at rest, and the calibrate policy.

A :class:`BiasCalibrator` collects readings while the forearm is still (accelerometer
and gyro spread under the configured limits) and returns a :class:`CalibrationResult`
(gyro bias in rad/s, tare angle in deg) that :func:`apply_calibration` puts into a
filter state without a jump. :func:`calibrate_at_rest` is the calibration of the
``angle_filter/calibrate`` service: bias, tare, and the accelerometer offsets from the
bench (four poses) or from the flexion arc, in that order of preference (when the
service refuses before it: :mod:`wrist_fes.estimation.estimator`).
"""

from collections import deque
from dataclasses import dataclass, replace
import math

import numpy as np

from wrist_fes.errors import ConfigError
from wrist_fes.estimation.complementary import FilterConfig, FilterState
from wrist_fes.estimation.imu import ImuReading, STANDARD_GRAVITY
from wrist_fes.estimation.offsets import arc_plane_axes, ArcAccumulator, ArcFit
from wrist_fes.validate import in_range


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
        in_range('calibration_s', duration_s, 0.0, 60.0, low_open=True, unit='s')
        self.config = config
        self.duration_s = float(duration_s)
        self._window: deque[ImuReading] = deque()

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

    def mean_accel(self) -> tuple[float, float, float]:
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

    def evaluate(self, config: FilterConfig | None = None) -> CalibrationResult:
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
            return CalibrationResult(False, reason, **measures)  # type: ignore[arg-type]
        bias = float(gyr[:, cfg.gyro_index].mean())
        return CalibrationResult(True, 'at rest', bias_rad_s=bias, tare_rad=float(tilt.mean()),
                                 **measures)  # type: ignore[arg-type]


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
    arc: ArcFit | None
    arc_applied: bool
    arc_note: str

    @property
    def ok(self) -> bool:
        """Return True if the rest calibration succeeded (to be applied)."""
        return self.calibration.ok


def calibrate_at_rest(config: FilterConfig, calibrator: BiasCalibrator,
                      arc: ArcAccumulator | None = None,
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
