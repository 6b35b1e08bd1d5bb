# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Ramp trials cut from a recording: pulse width (us) and wrist angle (deg) on the model's grid.

:func:`find_trials` finds each 0 -> pw_max -> 0 us ramp in the pulse-width series,
resamples both signals on the model's sample time (zero-order hold) and marks trials
whose angle never rose (electrode off) or has gaps (no angle).
"""

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from wrist_fes.errors import IdentificationError
from wrist_fes.hardware import ELECTRODE_OFF_DEG
from wrist_fes.model.structures import SAMPLE_TIME_S


MIN_FLEXION_DEG = ELECTRODE_OFF_DEG  # a trial rising less than this: electrode off
STATUS_OK = 'ok'
STATUS_ELECTRODE_OFF = 'electrode_off'
STATUS_NO_ANGLE = 'no_angle'
STATUS_EXCLUDED = 'excluded_by_session'  # the recording flagged it (e.g. cut short)
STATUSES = (STATUS_OK, STATUS_ELECTRODE_OFF, STATUS_NO_ANGLE, STATUS_EXCLUDED)


@dataclass(frozen=True, eq=False)
class Trial:
    """
    One ramp trial on the 50 Hz pulse grid: times (s), pulse width (us), angle (deg).

    ``status`` is 'ok', 'electrode_off' (the angle never rose 2 deg) or
    'no_angle' (the angle stream does not cover the trial); only 'ok' trials
    are fitted.
    """

    name: str
    t_s: np.ndarray
    pw_us: np.ndarray
    angle_deg: np.ndarray
    status: str = STATUS_OK

    def __post_init__(self) -> None:
        """Normalise to float arrays; check lengths and status."""
        arrays = [np.asarray(getattr(self, n), dtype=float) for n in ('t_s', 'pw_us', 'angle_deg')]
        if any(a.ndim != 1 for a in arrays) or len({a.size for a in arrays}) != 1 \
                or arrays[0].size < 2:
            raise IdentificationError(f'trial {self.name}: t_s, pw_us and angle_deg must be '
                                      '1-D of one length >= 2, got shapes '
                                      + ', '.join(str(a.shape) for a in arrays))
        if self.status not in STATUSES:
            raise IdentificationError(f'trial {self.name}: status {self.status!r} unknown: '
                                      'allowed ' + ', '.join(STATUSES))
        for name, arr in zip(('t_s', 'pw_us', 'angle_deg'), arrays):
            object.__setattr__(self, name, arr)

    @property
    def electrode_off(self) -> bool:
        """Return True if the angle never rose by 2 deg (no response)."""
        return self.status == STATUS_ELECTRODE_OFF

    @property
    def usable(self) -> bool:
        """Return True if the trial enters the fit."""
        return self.status == STATUS_OK

    @property
    def rest_angle_deg(self) -> float:
        """Return the median angle (deg) before the first pulse (the first angle if none)."""
        active = np.flatnonzero(self.pw_us > 0.0)
        before = self.angle_deg[:active[0]] if active.size else self.angle_deg
        before = before[np.isfinite(before)]
        return float(np.median(before)) if before.size else float(self.angle_deg[0])

    @property
    def angle_rel_deg(self) -> np.ndarray:
        """Return the angle above rest (deg)."""
        return self.angle_deg - self.rest_angle_deg

    @property
    def max_flexion_deg(self) -> float:
        """Return the largest angle above rest (deg); nan without angle data."""
        rel = self.angle_rel_deg
        return float(np.nanmax(rel)) if np.any(np.isfinite(rel)) else float('nan')


def _hold(t_src: np.ndarray, v_src: np.ndarray, t_grid: np.ndarray) -> np.ndarray:
    """Zero-order hold: the last source value at or before each grid time."""
    idx = np.searchsorted(t_src, t_grid, side='right') - 1
    return v_src[np.clip(idx, 0, len(v_src) - 1)]


def _excursions(active: np.ndarray, min_gap: int) -> list[tuple[int, int]]:
    """Return [start, end) index runs of ``active``, merging gaps shorter than min_gap."""
    edges = np.diff(np.concatenate([[0], active.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    runs: list[tuple[int, int]] = []
    for start, end in zip(starts, ends):
        if runs and start - runs[-1][1] < min_gap:
            runs[-1] = (runs[-1][0], int(end))
        else:
            runs.append((int(start), int(end)))
    return runs


def _sorted_series(t_s: ArrayLike, values: ArrayLike,
                   name: str) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t_s, dtype=float)
    v = np.asarray(values, dtype=float)
    if t.ndim != 1 or t.shape != v.shape:
        raise IdentificationError(f'{name}: times and values must be 1-D of the same length, '
                                  f'got {t.shape} and {v.shape}')
    keep = np.isfinite(t) & np.isfinite(v)
    t, v = t[keep], v[keep]
    order = np.argsort(t, kind='stable')
    return t[order], v[order]


def _coverage(t_src: np.ndarray, grid: np.ndarray, max_gap_s: float) -> np.ndarray:
    """Return True where a grid time lies between two source samples at most max_gap apart."""
    idx = np.searchsorted(t_src, grid, side='right')
    prev = np.clip(idx - 1, 0, len(t_src) - 1)
    nxt = np.clip(idx, 0, len(t_src) - 1)
    exact = t_src[prev] == grid
    inside = (idx > 0) & (idx < len(t_src)) & (t_src[nxt] - t_src[prev] <= max_gap_s)
    return exact | inside


def find_trials(t_s: ArrayLike, pw_us: ArrayLike, angle_t_s: ArrayLike,
                angle_deg: ArrayLike, sample_time_s: float = SAMPLE_TIME_S,
                rest_before_s: float = 1.0, rest_after_s: float = 1.0,
                min_gap_s: float = 0.5, min_duration_s: float = 0.5,
                max_gap_s: float = 0.25,
                min_flexion_deg: float = MIN_FLEXION_DEG,
                hold_offset_s: float = 0.0) -> list[Trial]:
    """
    Cut ramp trials out of a pulse-width stream and an angle stream.

    Each excursion of the pulse width that leaves 0 and returns to 0 is one
    trial: zero gaps shorter than ``min_gap_s`` are bridged; an excursion
    shorter than ``min_duration_s``, or not seen at 0 before and after (the
    record starts or ends, or the stream has a hole longer than ``max_gap_s``)
    is left out. The pulse width is held (zero-order) and the angle interpolated
    linearly onto a grid of ``sample_time_s``. Each trial keeps up to
    ``rest_before_s`` / ``rest_after_s`` of rest around the excursion, as far as
    both streams cover it (a session bag may record only ~1 s before a ramp).

    :param t_s: pulse-width times (s), e.g. bag receive times.
    :param pw_us: pulse widths (us).
    :param angle_t_s: angle times (s), same clock as ``t_s``.
    :param angle_deg: angles (deg, flexion +).
    :param hold_offset_s: the pulse width of grid point k is the one in force at
        ``t_k + hold_offset_s`` (s). 0 holds the value sent at or before t_k; half a
        sample time takes a command sent within half a sample of t_k as applying
        from t_k, so that steps sent on a regular tick (which the grid starts on) do
        not fall a whole sample early or late by rounding.
    :returns: trials in time order, named trial01, trial02, ...; a trial whose angle
        never rises ``min_flexion_deg`` above rest gets status 'electrode_off', one
        that the angle stream does not cover gets 'no_angle'.
    :raises IdentificationError: if the pulse-width stream has fewer than 2 samples.
    """
    t_pw, pw = _sorted_series(t_s, pw_us, 'pulse width')
    t_ang, ang = _sorted_series(angle_t_s, angle_deg, 'angle')
    if t_pw.size < 2:
        raise IdentificationError(f'pulse-width stream has {t_pw.size} samples: need a ramp')
    grid = np.arange(t_pw[0], t_pw[-1] + 0.5 * sample_time_s, sample_time_s)
    pw_ok = _coverage(t_pw, grid, max_gap_s)
    pw_grid = np.where(pw_ok, _hold(t_pw, pw, grid + hold_offset_s), np.nan)
    if t_ang.size >= 2:
        ang_ok = _coverage(t_ang, grid, max_gap_s)
        ang_grid = np.where(ang_ok, np.interp(grid, t_ang, ang), np.nan)
    else:
        ang_ok = np.zeros(grid.shape, dtype=bool)
        ang_grid = np.full(grid.shape, np.nan)
    runs = _excursions(pw_grid > 0.0, max(1, int(round(min_gap_s / sample_time_s))))
    before = int(round(rest_before_s / sample_time_s))
    after = int(round(rest_after_s / sample_time_s))
    both = pw_ok & ang_ok
    trials: list[Trial] = []
    for start, end in runs:
        if start == 0 or end >= len(grid) or not (pw_ok[start - 1] and pw_ok[end]) \
                or not np.all(pw_ok[start:end]) or (end - start) * sample_time_s < min_duration_s:
            continue
        lo, hi = start, end + 1
        while lo > max(0, start - before) and both[lo - 1] and pw_grid[lo - 1] == 0.0:
            lo -= 1
        while hi < min(len(grid), end + after) and both[hi] and pw_grid[hi] == 0.0:
            hi += 1
        name = f'trial{len(trials) + 1:02d}'
        status = STATUS_OK if np.all(ang_ok[lo:hi]) else STATUS_NO_ANGLE
        trial = Trial(name, grid[lo:hi], pw_grid[lo:hi], ang_grid[lo:hi], status)
        if status == STATUS_OK and not trial.max_flexion_deg >= min_flexion_deg:
            trial = Trial(name, trial.t_s, trial.pw_us, trial.angle_deg, STATUS_ELECTRODE_OFF)
        trials.append(trial)
    return trials
