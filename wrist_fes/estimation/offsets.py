# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Accelerometer offsets (g) of the IMU: from four bench poses, or fitted to the flexion arc.

During flexion the accelerometer's gravity vector turns in the sagittal plane, so its
samples lie on a circle of radius 1 g; a free-radius circle fit to those samples gives
the offsets of the two in-plane axes. :class:`ArcAccumulator` keeps a bounded, evenly
spread set of samples of the identification ramps for that fit.
"""

from collections import deque
from dataclasses import dataclass
import math

import numpy as np
from numpy.typing import ArrayLike
from scipy.optimize import least_squares

from wrist_fes.errors import ConfigError
from wrist_fes.estimation.complementary import AXES, FilterConfig
from wrist_fes.estimation.imu import ImuReading, STANDARD_GRAVITY, Vector3
from wrist_fes.validate import in_range


def accel_offsets_from_flips(z_up: Vector3, z_down: Vector3, x_up: Vector3,
                             x_down: Vector3) -> tuple[float, float, float]:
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
    offset_g: tuple[float, float, float] = (0.0, 0.0, 0.0)
    span_deg: float = 0.0
    radius_g: float = 0.0
    residual_g: float = 0.0
    n_samples: int = 0

    @property
    def offset_mg(self) -> tuple[float, float, float]:
        """Return the offsets in mg."""
        x, y, z = self.offset_g
        return (1e3 * x, 1e3 * y, 1e3 * z)

    @property
    def enough_arc(self) -> bool:
        """Return False if the fit was refused for lack of data (short arc, few samples)."""
        return self.ok or not self.reason.startswith(NOT_ENOUGH_ARC)


def arc_plane_axes(config: FilterConfig) -> tuple[int, int, int]:
    """
    Return the axis indices (flexion axis, other in-plane axis, rotation axis).

    Flexion turns gravity about the gyro axis, in the plane of ``accel_axis`` and the
    third axis (x and z for the default config).
    """
    i, j = config.accel_index[0], config.gyro_index
    k = next(a for a in range(3) if a not in (i, j))
    return i, k, j


def _circle_fit(u: np.ndarray, v: np.ndarray, w: np.ndarray) -> tuple[float, float, float]:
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


def accel_offsets_from_arc(config: FilterConfig, accel: ArrayLike, *,
                           weights: ArrayLike | None = None,
                           out_of_plane_offset_g: float = 0.0,
                           min_span_deg: float = ARC_MIN_SPAN_DEG,
                           min_samples: int = ARC_MIN_SAMPLES,
                           max_residual_g: float = ARC_MAX_RESIDUAL_G,
                           radius_range_g: tuple[float, float] = ARC_RADIUS_RANGE_G) -> ArcFit:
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
        return ArcFit(False, reason, **found)  # type: ignore[arg-type]
    return ArcFit(True, 'ok', **found)  # type: ignore[arg-type]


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
        in_range('smooth_s', smooth_s, 0.02, 5.0, unit='s')
        in_range('bin_deg', bin_deg, 0.1, 10.0, unit='deg')
        in_range('bin_memory', bin_memory, 1.0, 1e6)
        in_range('max_rate_dps', max_rate_dps, 0.0, 2000.0, low_open=True, unit='deg/s')
        in_range('max_angular_accel_dps2', max_angular_accel_dps2, 0.0, 1e5,
                 low_open=True, unit='deg/s^2')
        in_range('norm_tolerance_g', norm_tolerance_g, 0.0, 1.0, low_open=True, unit='g')
        self.config = config
        self.window_n = max(2, int(round(smooth_s / config.nominal_dt_s)))
        self.bin_deg = float(bin_deg)
        self.bin_memory = float(bin_memory)
        self.max_rate_rad_s = math.radians(max_rate_dps)
        self.max_angular_accel_rad_s2 = math.radians(max_angular_accel_dps2)
        self.norm_tolerance_g = float(norm_tolerance_g)
        self._window: deque[tuple[float, float, float, float, float]] = deque()
        self._sums = [0.0, 0.0, 0.0, 0.0]
        self._since_resum = 0
        self._bins: dict[int, list[float]] = {}  # bin -> [weight, sum ax, sum ay, sum az]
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

    def _keep(self, sums: list[float], bias_rad_s: float) -> None:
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
