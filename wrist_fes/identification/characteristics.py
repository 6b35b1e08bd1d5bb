# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Table 1 characteristics of one ramp trial (paper Table 1, docs/paper.md).

Definitions, for one trial of the identification ramp (angle in deg, + = flexion):

* resting angle: the median angle before the first non-zero pulse width
  (the first sample if the command is non-zero from the start);
* max flexion (deg): the largest angle over the trial minus the resting angle;
* rise time (s): time from 10 % to 90 % of max flexion on the ascending part
  (the samples up to the largest angle), crossings interpolated linearly;
* pw_thresh (us): the commanded pulse width when the angle first exceeds 5 %
  of max flexion;
* pw_sat (us): the commanded pulse width when the angle first reaches 95 % of
  max flexion.

All levels are relative to the resting angle.
"""

from collections.abc import Sequence
from dataclasses import dataclass, fields
import math

import numpy as np
from numpy.typing import ArrayLike

from wrist_fes.errors import IdentificationError
from wrist_fes.hardware import ELECTRODE_OFF_DEG

MIN_FLEXION_DEG = ELECTRODE_OFF_DEG  # a trial rising less than this has no usable response


@dataclass(frozen=True)
class RampCharacteristics:
    """Table 1 characteristics of one ramp trial."""

    max_flexion_deg: float
    rise_time_s: float
    pw_thresh_us: float
    pw_sat_us: float


def _arrays(t_s, pw_us, angle_deg) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    arrays = [np.asarray(a, dtype=float) for a in (t_s, pw_us, angle_deg)]
    names = ('t_s', 'pw_us', 'angle_deg')
    for name, arr in zip(names, arrays):
        if arr.ndim != 1:
            raise IdentificationError(f'{name} must be 1-D, got shape {arr.shape}')
        if not np.all(np.isfinite(arr)):
            raise IdentificationError(f'{name} holds non-finite values')
    sizes = {arr.size for arr in arrays}
    if len(sizes) != 1:
        raise IdentificationError(
            't_s, pw_us and angle_deg must have the same length, got '
            + ', '.join(str(a.size) for a in arrays))
    if arrays[0].size < 3:
        raise IdentificationError(f'a ramp trial needs at least 3 samples, got {arrays[0].size}')
    if np.any(np.diff(arrays[0]) <= 0.0):
        raise IdentificationError('t_s must be strictly increasing')
    return arrays[0], arrays[1], arrays[2]


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float) -> float:
    """Return the interpolated time at which y first reaches ``level`` (y[0] < level)."""
    idx = int(np.argmax(y >= level))
    if idx == 0:
        return float(t[0])
    y0, y1 = y[idx - 1], y[idx]
    frac = (level - y0) / (y1 - y0) if y1 != y0 else 1.0
    return float(t[idx - 1] + frac * (t[idx] - t[idx - 1]))


def ramp_characteristics(t_s: ArrayLike, pw_us: ArrayLike,
                         angle_deg: ArrayLike) -> RampCharacteristics:
    """
    Return the Table 1 characteristics of one ramp trial (definitions in the module doc).

    :param t_s: sample times (s), strictly increasing.
    :param pw_us: commanded pulse width at each sample (us).
    :param angle_deg: flexion angle at each sample (deg).
    :raises IdentificationError: if the arrays are unusable or the angle rises less
        than 2 deg (no response: electrode off?).
    """
    t, pw, angle = _arrays(t_s, pw_us, angle_deg)
    active = np.flatnonzero(pw > 0.0)
    if active.size == 0:
        raise IdentificationError('the pulse width is 0 throughout: no ramp in this trial')
    before = angle[:active[0]]
    rest = float(np.median(before)) if before.size else float(angle[0])
    rise = angle - rest
    peak = int(np.argmax(rise))
    max_flexion = float(rise[peak])
    if max_flexion < MIN_FLEXION_DEG:
        raise IdentificationError(
            f'max flexion {max_flexion:.2f} deg is below {MIN_FLEXION_DEG} deg: '
            'no response to the ramp (electrode off?)')
    t_up, y_up = t[:peak + 1], rise[:peak + 1]
    t10 = _first_crossing(t_up, y_up, 0.10 * max_flexion)
    t90 = _first_crossing(t_up, y_up, 0.90 * max_flexion)
    t05 = _first_crossing(t_up, y_up, 0.05 * max_flexion)
    t95 = _first_crossing(t_up, y_up, 0.95 * max_flexion)
    return RampCharacteristics(
        max_flexion_deg=max_flexion, rise_time_s=t90 - t10,
        pw_thresh_us=float(np.interp(t05, t, pw)), pw_sat_us=float(np.interp(t95, t, pw)))


def summarize(chars: Sequence[RampCharacteristics]) -> dict[str, tuple[float, float]]:
    """
    Return (mean, sample sd) of each characteristic over trials (sd 0 for one trial).

    :raises IdentificationError: if ``chars`` is empty.
    """
    if not chars:
        raise IdentificationError('no ramp trials to summarize')
    out = {}
    for item in fields(RampCharacteristics):
        values = np.array([getattr(c, item.name) for c in chars], dtype=float)
        sd = float(np.std(values, ddof=1)) if values.size > 1 else 0.0
        out[item.name] = (float(np.mean(values)), sd if math.isfinite(sd) else 0.0)
    return out
