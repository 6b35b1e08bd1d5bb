# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The excitation block: small pulse-width steps after the ramps, to see the step dynamics.

The paper's slow ramps pin down the static curve but hardly the delay, time constants
or damping. After the ramps the session therefore runs a few short trials of steps
between pulse-width levels that the ramps have shown to be safe: from just above the
recruitment threshold to a fraction of the saturation pulse width (docs/identification.md,
"Excitation block"). The levels come from the session's own ramps
(:func:`levels_from_ramps`, Table 1's pw_thresh and pw_sat); each trial is a seeded
sequence of steps among three levels (:func:`excitation_profile`), one value per
stimulation pulse, that starts with a step from 0 us and ends with a step back to 0 us.
"""

from collections.abc import Sequence
from dataclasses import dataclass
import math

import numpy as np

from wrist_fes.errors import ConfigError, IdentificationError
from wrist_fes.identification.characteristics import ramp_characteristics
from wrist_fes.protocol.v1 import PW_HARD_LIMIT_US
from wrist_fes.validate import is_number

LABEL = 'excitation'  # bag part label prefix of an excitation trial ("excitation 1", ...)
FIRST_HOLD_S = 1.0  # the first level is held this long (the step from 0 us settles)
HOLD_RANGE_S = (0.5, 1.2)  # every later level is held for a seeded time in this range
MIN_SPAN_US = 6.0  # levels closer than this cannot show a step above the noise


@dataclass(frozen=True)
class ExcitationLevels:
    """
    Pulse widths (us) of the excitation steps, from the ramps' Table 1 figures.

    ``threshold_us``/``saturation_us``: median pw_thresh and pw_sat of the kept ramps;
    ``low_us``/``high_us``: the lowest and highest step level.
    """

    threshold_us: float
    saturation_us: float
    low_us: float
    high_us: float

    @property
    def levels_us(self) -> tuple[float, float, float]:
        """Return the three step levels (us): low, middle, high."""
        return (self.low_us, 0.5 * (self.low_us + self.high_us), self.high_us)


def is_excitation(label: str) -> bool:
    """Return True if a bag part label names an excitation trial."""
    return label.startswith(LABEL)


def _check_fraction(name: str, value: float) -> float:
    if not is_number(value) or not 0.0 <= value <= 1.0:
        raise ConfigError(f'{name}={value!r} is out of range: allowed 0 to 1 of the span '
                          'pw_thresh -> pw_sat')
    return float(value)


def levels_between(threshold_us: float, saturation_us: float, low_fraction: float,
                   high_fraction: float, peak_us: float = PW_HARD_LIMIT_US
                   ) -> ExcitationLevels:
    """
    Return the step levels ``threshold + f (saturation - threshold)`` for the two fractions.

    :param threshold_us: recruitment threshold (us).
    :param saturation_us: saturation pulse width (us), above the threshold.
    :param low_fraction: fraction of the span for the low level (0 to 1).
    :param high_fraction: fraction for the high level (above ``low_fraction``, at most 1).
    :param peak_us: no level above this (the ramps' peak, us).
    :raises ConfigError: for fractions out of order or out of 0-1.
    :raises IdentificationError: if the levels are not at least 6 us apart.
    """
    low_f = _check_fraction('excitation_low', low_fraction)
    high_f = _check_fraction('excitation_high', high_fraction)
    if not low_f < high_f:
        raise ConfigError(f'excitation_low={low_f!r} must be below excitation_high={high_f!r}')
    span = saturation_us - threshold_us
    if not (math.isfinite(span) and span > 0.0):
        raise IdentificationError(f'pw_sat {saturation_us!r} us is not above pw_thresh '
                                  f'{threshold_us!r} us: no range to excite')
    low = min(threshold_us + low_f * span, peak_us)
    high = min(threshold_us + high_f * span, peak_us)
    if high - low < MIN_SPAN_US:
        raise IdentificationError(f'excitation levels {low:.1f} and {high:.1f} us are less than '
                                  f'{MIN_SPAN_US:g} us apart (pw_thresh {threshold_us:.1f}, '
                                  f'pw_sat {saturation_us:.1f}, peak {peak_us:g} us)')
    return ExcitationLevels(float(threshold_us), float(saturation_us), float(low), float(high))


def levels_from_ramps(ramps: Sequence[tuple[Sequence[float], Sequence[float], Sequence[float]]],
                      low_fraction: float, high_fraction: float,
                      peak_us: float = PW_HARD_LIMIT_US) -> ExcitationLevels:
    """
    Return the step levels from recorded ramps: (t_s, commanded pw_us, angle_deg) each.

    pw_thresh and pw_sat are Table 1's (the commanded pulse width where the angle first
    passes 5 % and 95 % of its maximum), medians over the ramps that show a response.

    :raises IdentificationError: if no ramp shows a response or the levels collapse.
    """
    thresholds, saturations = [], []
    for t_s, pw_us, angle_deg in ramps:
        t = np.asarray(t_s, dtype=float)
        keep = np.concatenate([[True], np.diff(t) > 0.0]) if t.size else np.zeros(0, bool)
        try:
            chars = ramp_characteristics(t[keep], np.asarray(pw_us, dtype=float)[keep],
                                         np.asarray(angle_deg, dtype=float)[keep])
        except IdentificationError:
            continue
        thresholds.append(chars.pw_thresh_us)
        saturations.append(chars.pw_sat_us)
    if not thresholds:
        raise IdentificationError(f'none of {len(ramps)} ramp(s) shows a response: no safe '
                                  'levels for the excitation block')
    return levels_between(float(np.median(thresholds)), float(np.median(saturations)),
                          low_fraction, high_fraction, peak_us)


def excitation_profile(levels: ExcitationLevels, duration_s: float, rate_hz: float,
                       seed: int) -> np.ndarray:
    """
    Return one excitation trial: one pulse width (us) per stimulation pulse.

    The low level for 1 s (a step up from 0 us), then steps among the three levels,
    each a different level from the one before, held for a seeded 0.5-1.2 s, until
    ``duration_s``; the session sends 0 us after the last value (a step down).

    :param duration_s: length of the trial (s, 1 to 60).
    :param rate_hz: stimulation pulses per second (Hz).
    :param seed: seed of the level order and the hold times.
    :raises ConfigError: for a duration or rate out of range.
    """
    if isinstance(duration_s, bool) or not isinstance(duration_s, (int, float)) \
            or not math.isfinite(duration_s) or not 1.0 <= duration_s <= 60.0:
        raise ConfigError(f'excitation_s={duration_s!r} is out of range: allowed 1 to 60 s')
    if not (isinstance(rate_hz, (int, float)) and math.isfinite(rate_hz) and rate_hz > 0.0):
        raise ConfigError(f'rate_hz={rate_hz!r} is out of range: allowed > 0 Hz')
    rng = np.random.default_rng([int(seed), 0xE1C])
    total = int(round(duration_s * rate_hz))
    values = levels.levels_us
    current = 0
    out = [values[0]] * min(total, int(round(FIRST_HOLD_S * rate_hz)))
    while len(out) < total:
        current = int(rng.choice([i for i in range(len(values)) if i != current]))
        hold = int(round(rng.uniform(*HOLD_RANGE_S) * rate_hz))
        out += [values[current]] * max(1, min(hold, total - len(out)))
    return np.asarray(out, dtype=float)
