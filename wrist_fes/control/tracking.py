# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Tracking metrics of step trials, as the paper's Tables 4 and 5 report them.

Definitions (t measured from the reference step, y0 the angle at the step, r the
reference, step = r - y0):

* rise time: from the first crossing of y0 + 10 % step to the first crossing of
  y0 + 90 % step (s, linear interpolation between samples); NaN if not reached;
* settling time: from the step until y enters the band |y - r| <= 5 % |step| for
  the last time and stays inside to the end of the trial (s); NaN if the last
  sample is outside the band;
* overshoot: the largest excursion beyond r, in % of |step| (0 if none);
* steady-state RMSE: sqrt(mean((r - y)^2)) over the last 5 s of the trial (deg).
  The paper does not define its window; every report here says "steady-state RMSE
  over the last 5 s of each 10 s trial";
* IAE: the integral of |r - y| over the trial (deg s, trapezoidal).

Each step of the reference to a new non-zero value starts a trial
(:func:`find_tracking_trials`); a step to 0 is a rest.
"""

from collections import OrderedDict
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
import math
from typing import Any

import numpy as np

from wrist_fes.errors import ConfigError

SS_NOTE = 'steady-state RMSE over the last 5 s of each 10 s trial'
METRIC_FIELDS = ('rise_time_s', 'settling_time_s', 'overshoot_pct', 'ss_rmse_deg', 'iae_deg_s')
METRIC_HEADERS = ('rise 10-90 % (s)', 'settling 5 % (s)', 'overshoot (%)',
                  'ss RMSE (deg)', 'IAE (deg s)')


@dataclass(frozen=True)
class TrackingMetrics:
    """The metrics of one step trial (see the module docstring for definitions)."""

    reference_deg: float
    rise_time_s: float
    settling_time_s: float
    overshoot_pct: float
    ss_rmse_deg: float
    iae_deg_s: float
    duration_s: float


def _arrays(t_s: Any, angle_deg: Any) -> tuple:
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(angle_deg, dtype=float)
    if t.ndim != 1 or y.shape != t.shape or t.size < 2:
        raise ConfigError(f't_s and angle_deg must be 1-D of equal length >= 2, got shapes '
                          f'{t.shape} and {y.shape}')
    if not (np.all(np.isfinite(t)) and np.all(np.isfinite(y))):
        raise ConfigError('t_s and angle_deg must be finite (s, deg)')
    if np.any(np.diff(t) <= 0.0):
        raise ConfigError('t_s must be strictly increasing (s)')
    return t, y


def _first_crossing(t: np.ndarray, s: np.ndarray, level: float) -> float:
    """Return the first time the (rising) normalised response ``s`` reaches ``level``."""
    above = np.nonzero(s >= level)[0]
    if above.size == 0:
        return math.nan
    k = int(above[0])
    if k == 0:
        return float(t[0])
    s0, s1 = s[k - 1], s[k]
    return float(t[k - 1] + (level - s0) / (s1 - s0) * (t[k] - t[k - 1]))


def _settling_time(t: np.ndarray, dev: np.ndarray, band: float, t0: float) -> float:
    """Return when the normalised deviation ``dev`` last enters [0, band] for good."""
    outside = np.nonzero(dev > band)[0]
    if outside.size == 0:
        return max(0.0, float(t[0]) - t0)
    k = int(outside[-1])
    if k == t.size - 1:
        return math.nan
    d0, d1 = dev[k], dev[k + 1]
    t_cross = t[k] + (d0 - band) / (d0 - d1) * (t[k + 1] - t[k])
    return float(t_cross) - t0


def trial_metrics(t_s: Any, reference_deg: float, angle_deg: Any,
                  step_time_s: float | None = None, start_deg: float | None = None,
                  ss_window_s: float = 5.0, band: float = 0.05) -> TrackingMetrics:
    """
    Return the metrics of one step trial.

    :param t_s: sample times (s), strictly increasing.
    :param reference_deg: the step's reference r (deg), constant over the trial.
    :param angle_deg: measured angle at ``t_s`` (deg).
    :param step_time_s: when the reference stepped (s); default ``t_s[0]``.
    :param start_deg: the angle at the step y0 (deg); default ``angle_deg[0]``.
    :param ss_window_s: the steady-state window at the end of the trial (s).
    :param band: the settling band as a fraction of the step (0.05: 5 %).
    :raises ConfigError: for mismatched, non-finite or unordered arrays, or a zero step.
    """
    t, y = _arrays(t_s, angle_deg)
    r = float(reference_deg)
    t0 = float(t[0]) if step_time_s is None else float(step_time_s)
    y0 = float(y[0]) if start_deg is None else float(start_deg)
    step = r - y0
    if not math.isfinite(step) or abs(step) < 1e-9:
        raise ConfigError(f'reference {r!r} deg equals the start angle {y0!r} deg: no step '
                          'to measure')
    direction = 1.0 if step > 0 else -1.0
    s = (y - y0) / step  # 0 at the start, 1 at the reference
    rise = _first_crossing(t, s, 0.9) - _first_crossing(t, s, 0.1)
    settling = _settling_time(t, np.abs(y - r) / abs(step), band, t0)
    overshoot = max(0.0, float(np.max(direction * (y - r)))) / abs(step) * 100.0
    window = t >= t[-1] - ss_window_s
    ss_rmse = float(np.sqrt(np.mean((r - y[window]) ** 2)))
    err = np.abs(r - y)
    iae = float(np.sum(0.5 * (err[1:] + err[:-1]) * np.diff(t)))
    return TrackingMetrics(reference_deg=r, rise_time_s=float(rise),
                           settling_time_s=float(settling), overshoot_pct=overshoot,
                           ss_rmse_deg=ss_rmse, iae_deg_s=iae,
                           duration_s=float(t[-1] - t0))


@dataclass(frozen=True, eq=False)
class TrackingTrial:
    """
    One trial cut out of a recording: the step's time and value, then the angle.

    ``t_s`` is measured from the step (s); ``start_deg`` is the angle at the step;
    ``complete`` is False when the next reference change came before ``duration_s``.
    """

    start_s: float
    reference_deg: float
    start_deg: float
    t_s: np.ndarray = field(repr=False)
    angle_deg: np.ndarray = field(repr=False)
    complete: bool = True

    def metrics(self) -> TrackingMetrics:
        """Return this trial's :class:`TrackingMetrics`."""
        return trial_metrics(self.t_s, self.reference_deg, self.angle_deg, step_time_s=0.0,
                             start_deg=self.start_deg)


def _steps(ref_t: np.ndarray, ref_v: np.ndarray, tol: float) -> list[tuple]:
    """Return (time, value) of every change of the reference (non-finite values skipped)."""
    changes: list[tuple] = []
    previous = 0.0
    for t, v in zip(ref_t, ref_v):
        if not (math.isfinite(t) and math.isfinite(v)):
            continue
        if abs(v - previous) > tol:
            changes.append((float(t), float(v)))
            previous = float(v)
    return changes


def find_tracking_trials(ref_t: Any, ref_values: Any, angle_t: Any, angle_values: Any,
                         duration_s: float = 10.0, tol_deg: float = 1e-6) -> list[TrackingTrial]:
    """
    Cut step trials out of a recording of the reference and the angle.

    Each change of the reference to a new non-zero value starts a trial, which
    lasts ``duration_s`` or until the next change; changes to 0 are rests.

    :param ref_t: reference message times (s).
    :param ref_values: reference values (deg).
    :param angle_t: angle sample times (s, same clock).
    :param angle_values: angles (deg).
    :param duration_s: trial length (s); the paper's trials last 10 s.
    :param tol_deg: smallest change that counts as a step (deg).
    :returns: the trials in time order (with fewer than 2 angle samples: left out).
    """
    ref_t, ref_v = np.asarray(ref_t, dtype=float), np.asarray(ref_values, dtype=float)
    ang_t, ang_v = np.asarray(angle_t, dtype=float), np.asarray(angle_values, dtype=float)
    order = np.argsort(ang_t, kind='stable')
    ang_t, ang_v = ang_t[order], ang_v[order]
    keep = np.isfinite(ang_t) & np.isfinite(ang_v)
    ang_t, ang_v = ang_t[keep], ang_v[keep]
    ref_order = np.argsort(ref_t, kind='stable')
    changes = _steps(ref_t[ref_order], ref_v[ref_order], tol_deg)
    trials: list[TrackingTrial] = []
    for k, (start, value) in enumerate(changes):
        if abs(value) <= tol_deg:
            continue
        end = start + duration_s
        complete = True
        if k + 1 < len(changes) and changes[k + 1][0] < end:
            end, complete = changes[k + 1][0], False
        inside = (ang_t >= start) & (ang_t < end)
        if np.count_nonzero(inside) < 2:
            continue
        y0 = float(np.interp(start, ang_t, ang_v))
        trials.append(TrackingTrial(start_s=start, reference_deg=value, start_deg=y0,
                                    t_s=ang_t[inside] - start, angle_deg=ang_v[inside],
                                    complete=complete))
    return trials


@dataclass(frozen=True)
class ReferenceSummary:
    """
    Mean and sample sd of the metrics of the trials at one reference (like Table 4).

    NaN metrics (a trial that never reached 90 % or never settled) are left out of
    mean and sd and counted in ``n_unsettled``.
    """

    reference_deg: float
    n: int
    n_unsettled: int
    mean: dict[str, float]
    sd: dict[str, float]


def _mean_sd(values: Sequence[float]) -> tuple:
    finite = [v for v in values if math.isfinite(v)]
    if not finite:
        return math.nan, math.nan
    mean = sum(finite) / len(finite)
    if len(finite) < 2:
        return mean, 0.0
    var = sum((v - mean) ** 2 for v in finite) / (len(finite) - 1)
    return mean, math.sqrt(var)


def summarize_by_reference(metrics: Sequence[TrackingMetrics],
                           decimals: int = 1) -> list[ReferenceSummary]:
    """
    Group trials by reference (rounded to ``decimals``) and return mean +- sd of each metric.

    :returns: one summary per reference, in increasing reference order.
    """
    groups: dict[float, list[TrackingMetrics]] = OrderedDict()
    for m in sorted(metrics, key=lambda m: m.reference_deg):
        groups.setdefault(round(m.reference_deg, decimals), []).append(m)
    out = []
    for ref, group in groups.items():
        mean, sd = {}, {}
        for name in METRIC_FIELDS:
            mean[name], sd[name] = _mean_sd([getattr(m, name) for m in group])
        unsettled = sum(1 for m in group if not (math.isfinite(m.settling_time_s)
                                                 and math.isfinite(m.rise_time_s)))
        out.append(ReferenceSummary(reference_deg=ref, n=len(group), n_unsettled=unsettled,
                                    mean=mean, sd=sd))
    return out


def _num(value: float, digits: int = 2) -> str:
    return f'{value:.{digits}f}' if math.isfinite(value) else 'n/a'


def format_trials(metrics: Sequence[TrackingMetrics], starts_s: Sequence[float] = ()) -> str:
    """Return a Markdown table with one row per trial (and the steady-state RMSE note)."""
    lines = [f'Per trial ({SS_NOTE}):', '',
             '| trial | start (s) | reference (deg) | ' + ' | '.join(METRIC_HEADERS) + ' |',
             '|---' * (3 + len(METRIC_HEADERS)) + '|']
    for k, m in enumerate(metrics):
        start = _num(starts_s[k], 2) if k < len(starts_s) else ''
        cells = [_num(getattr(m, name)) for name in METRIC_FIELDS]
        lines.append(f'| {k + 1} | {start} | {m.reference_deg:g} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def format_summary(summaries: Sequence[ReferenceSummary]) -> str:
    """Return a Markdown table of mean +- sd per reference, like Table 4 (with the note)."""
    lines = [f'Mean +- sd per reference ({SS_NOTE}):', '',
             '| reference (deg) | n | ' + ' | '.join(METRIC_HEADERS) + ' |',
             '|---' * (2 + len(METRIC_HEADERS)) + '|']
    for s in summaries:
        cells = [f'{_num(s.mean[n])} +- {_num(s.sd[n])}' for n in METRIC_FIELDS]
        count = f'{s.n}' + (f' ({s.n_unsettled} unsettled)' if s.n_unsettled else '')
        lines.append(f'| {s.reference_deg:g} | {count} | ' + ' | '.join(cells) + ' |')
    return '\n'.join(lines) + '\n'


def _json_number(value: float) -> float | None:
    return float(value) if math.isfinite(value) else None


def report_dict(metrics: Sequence[TrackingMetrics],
                summaries: Sequence[ReferenceSummary]) -> dict[str, Any]:
    """Return trials and summaries as one JSON-ready dict (NaN -> None, with the note)."""
    trials = [{f.name: (_json_number(getattr(m, f.name)))
               for f in fields(TrackingMetrics)} for m in metrics]
    summary = [{'reference_deg': s.reference_deg, 'n': s.n, 'n_unsettled': s.n_unsettled,
                'mean': {k: _json_number(v) for k, v in s.mean.items()},
                'sd': {k: _json_number(v) for k, v in s.sd.items()}} for s in summaries]
    return {'note': SS_NOTE, 'trials': trials, 'by_reference': summary}
