# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Metrics of tracking a moving reference: RMSE, lag, max error, per section.

For a reference r(t) and the measured angle y(t) on the same clock (s, deg):

* RMSE: sqrt(mean((r - y)^2)) over the interval (deg);
* max error: max |r - y| (deg); bias: mean(r - y) (deg, + = the wrist stays below);
* lag: the delay tau (s) that best aligns the angle with the delayed reference,
  the minimiser of mean(((y - mean y) - (r(t - tau) - mean r))^2) over tau in
  [-max_lag, max_lag], searched on a 5 ms grid (both signals resampled linearly)
  and refined by a parabola through the best three points; positive when the
  angle follows late. NaN when the reference barely moves (sd < 0.5 deg) or the
  best shift sits on the search edge;
* RMSE after removing the lag: the RMSE of y(t) against r(t - tau), which shows how
  much of the error the lag alone explains.

:func:`section_metrics` gives one row per section of a profile (e.g. per repetition of
a repeated task) from the samples' section numbers, so the same code serves an
offline run and a recorded bag.
"""

from collections.abc import Sequence
from dataclasses import asdict, dataclass
import math
from typing import Any

import numpy as np

from wrist_fes.errors import ConfigError

LAG_GRID_S = 0.005  # s; resampling step of the lag search
MIN_MOVING_SD_DEG = 0.5  # deg; a reference with a smaller sd has no defined lag
HEADERS = ('section', 'start (s)', 'duration (s)', 'RMSE (deg)', 'max error (deg)',
           'bias (deg)', 'lag (s)', 'RMSE without lag (deg)')


@dataclass(frozen=True)
class TrajectoryMetrics:
    """The tracking metrics of one interval (see the module docstring; deg, s)."""

    label: str
    start_s: float
    duration_s: float
    rmse_deg: float
    max_error_deg: float
    bias_deg: float
    lag_s: float
    rmse_without_lag_deg: float
    samples: int


def _arrays(t_s: Any, reference_deg: Any, angle_deg: Any) -> tuple:
    t = np.asarray(t_s, dtype=float)
    r = np.asarray(reference_deg, dtype=float)
    y = np.asarray(angle_deg, dtype=float)
    if t.ndim != 1 or r.shape != t.shape or y.shape != t.shape or t.size < 2:
        raise ConfigError(f't_s, reference_deg and angle_deg must be 1-D of equal length >= 2, '
                          f'got shapes {t.shape}, {r.shape}, {y.shape}')
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(r)) and np.all(np.isfinite(y))):
        raise ConfigError('t_s, reference_deg and angle_deg must be finite (s, deg)')
    if np.any(np.diff(t) <= 0.0):
        raise ConfigError('t_s must be strictly increasing (s)')
    return t, r, y


def estimate_lag(t_s: Any, reference_deg: Any, angle_deg: Any,
                 max_lag_s: float = 1.0) -> float:
    """
    Return the lag (s) of the angle behind the reference (see the module docstring).

    :raises ConfigError: for bad arrays or ``max_lag_s`` not > 0.
    """
    t, r, y = _arrays(t_s, reference_deg, angle_deg)
    if not (math.isfinite(max_lag_s) and max_lag_s > 0.0):
        raise ConfigError(f'max_lag_s={max_lag_s!r} is out of range: allowed > 0 s')
    if float(np.std(r)) < MIN_MOVING_SD_DEG:
        return math.nan
    grid = np.arange(t[0], t[-1], LAG_GRID_S)
    n_lag = int(round(max_lag_s / LAG_GRID_S))
    if grid.size < 4 * n_lag:
        n_lag = grid.size // 4
    if n_lag < 2:
        return math.nan
    rg = np.interp(grid, t, r)
    yg = np.interp(grid, t, y)
    lags = np.arange(-n_lag, n_lag + 1)
    cost = np.empty(lags.size)
    for k, lag in enumerate(lags):
        # y(t) against r(t - lag): y from index n_lag + lag on, r from n_lag on
        ys = yg[n_lag + lag: grid.size - n_lag + lag]
        rs = rg[n_lag: grid.size - n_lag]
        d = (ys - ys.mean()) - (rs - rs.mean())
        cost[k] = float(np.mean(d * d))
    best = int(np.argmin(cost))
    if best in (0, lags.size - 1):
        return math.nan
    c0, c1, c2 = cost[best - 1], cost[best], cost[best + 1]
    denom = c0 - 2.0 * c1 + c2
    shift = 0.5 * (c0 - c2) / denom if denom > 0.0 else 0.0
    return float((lags[best] + shift) * LAG_GRID_S)


def trajectory_metrics(t_s: Any, reference_deg: Any, angle_deg: Any, label: str = '',
                       max_lag_s: float = 1.0) -> TrajectoryMetrics:
    """
    Return the metrics of one interval (times in s, angles in deg).

    :raises ConfigError: for mismatched, non-finite or unordered arrays.
    """
    t, r, y = _arrays(t_s, reference_deg, angle_deg)
    e = r - y
    lag = estimate_lag(t, r, y, max_lag_s)
    if math.isfinite(lag):
        shifted = np.interp(t - lag, t, r)
        inside = (t - lag >= t[0]) & (t - lag <= t[-1])
        aligned = float(np.sqrt(np.mean((shifted[inside] - y[inside]) ** 2)))
    else:
        aligned = math.nan
    return TrajectoryMetrics(label=label, start_s=float(t[0]), duration_s=float(t[-1] - t[0]),
                             rmse_deg=float(np.sqrt(np.mean(e * e))),
                             max_error_deg=float(np.max(np.abs(e))),
                             bias_deg=float(np.mean(e)), lag_s=lag,
                             rmse_without_lag_deg=aligned, samples=int(t.size))


def hold_reference(ref_t: Any, ref_values: Any, t_s: Any) -> np.ndarray:
    """
    Return the reference in force at each time ``t_s``: the newest message at or before it.

    Before the first message the reference is NaN.
    """
    rt = np.asarray(ref_t, dtype=float)
    rv = np.asarray(ref_values, dtype=float)
    t = np.asarray(t_s, dtype=float)
    index = np.searchsorted(rt, t, side='right') - 1
    out = np.full(t.shape, math.nan)
    ok = index >= 0
    out[ok] = rv[index[ok]]
    return out


def section_metrics(t_s: Any, reference_deg: Any, angle_deg: Any, section_ids: Any,
                    labels: Sequence[str], max_lag_s: float = 1.0) -> list[TrajectoryMetrics]:
    """
    Return one :class:`TrajectoryMetrics` per section present in the samples.

    :param section_ids: per sample, the index into ``labels`` of its section (-1: none).
    :param labels: the sections' labels (e.g. "repetition 3").
    :returns: rows in section order; sections with fewer than 2 samples are left out.
    """
    t, r, y = _arrays(t_s, reference_deg, angle_deg)
    ids = np.asarray(section_ids)
    if ids.shape != t.shape:
        raise ConfigError(f'section_ids must have one entry per sample, got {ids.shape} for '
                          f'{t.shape}')
    rows = []
    for k, label in enumerate(labels):
        inside = ids == k
        if np.count_nonzero(inside) >= 2:
            rows.append(trajectory_metrics(t[inside], r[inside], y[inside], label, max_lag_s))
    return rows


def _num(value: float, digits: int) -> str:
    return f'{value:.{digits}f}' if math.isfinite(value) else 'n/a'


def format_metrics(rows: Sequence[TrajectoryMetrics]) -> str:
    """Return a Markdown table with one row per interval."""
    lines = ['| ' + ' | '.join(HEADERS) + ' |', '|---' * len(HEADERS) + '|']
    for m in rows:
        lines.append(f'| {m.label} | {m.start_s:.2f} | {m.duration_s:.2f} | '
                     f'{_num(m.rmse_deg, 3)} | {_num(m.max_error_deg, 2)} | '
                     f'{_num(m.bias_deg, 3)} | {_num(m.lag_s, 3)} | '
                     f'{_num(m.rmse_without_lag_deg, 3)} |')
    return '\n'.join(lines) + '\n'


def metrics_dict(rows: Sequence[TrajectoryMetrics]) -> list[dict]:
    """Return the rows as JSON-ready dicts (NaN -> None)."""
    out = []
    for m in rows:
        out.append({k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                    for k, v in asdict(m).items()})
    return out


@dataclass(frozen=True)
class Segment:
    """One stretch of a played profile: [start_s, end_s), which profile and which section."""

    start_s: float
    end_s: float
    profile: int
    section: int


def running_segments(t_s: Any, running: Any, profile: Any, section: Any,
                     period_s: float = 0.1) -> list[Segment]:
    """
    Cut the progress of a profile player into segments of one section each.

    :param t_s: times of the progress messages (s), increasing.
    :param running: per message, True while the profile runs (not paused or done).
    :param profile: per message, which profile was loaded (an index, counted up each load
        or start so that two plays of one profile stay apart).
    :param section: per message, the section index (-1: none).
    :param period_s: the progress period (s): a segment ends one period after its
        last message.
    :returns: the segments in time order (runs of equal (profile, section) while running).
    """
    t = np.asarray(t_s, dtype=float)
    run = np.asarray(running, dtype=bool)
    prof = np.asarray(profile)
    sec = np.asarray(section)
    if not (t.shape == run.shape == prof.shape == sec.shape) or t.ndim != 1:
        raise ConfigError('t_s, running, profile and section must be 1-D of equal length')
    out: list[Segment] = []
    start: int | None = None
    current = (0, -1)
    for k in range(t.size):
        key = (int(prof[k]), int(sec[k]))
        if start is not None and (not run[k] or key != current):
            out.append(Segment(float(t[start]), float(t[k - 1]) + period_s, *current))
            start = None
        if run[k] and sec[k] >= 0 and start is None:
            start, current = k, key
    if start is not None:
        out.append(Segment(float(t[start]), float(t[-1]) + period_s, *current))
    return out
