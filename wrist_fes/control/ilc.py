# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Iterative learning control over repetitions of one task: a learned feedforward (us).

A repeated task (:class:`~wrist_fes.control.profiles.Repeat`) is played sample by
sample at the control period; repetition j adds the correction ``c_j[k]`` (us) to
the controller's output at sample k of the repetition. After the repetition the
correction is learned from its tracking error e_j = r - y (deg) (P-type ILC with a
phase lead and a robustness filter, e.g. Bristow, Tharayil and Alleyne 2006)::

    d[k]     = gain * s[k + lead] * e_j[k + lead]                (us)
    d[k]     = clip(d[k], -max_step, +max_step)                  (learning-rate limit)
    c_j+1    = c_j + clip(Q(c_j + d) - c_j, -max_step, +max_step) (zero-phase low-pass)
    c_j+1[k] = clip(c_j+1[k], -base[k], pw_max - base[k])        (never beyond 0 or pw_max)

``s[k]`` (us per deg) is the local inverse slope of the plant at the reference,
which the caller gives per sample (the identified model's static slope, scaled by
the current capacity estimate), so the gain is a fraction of one model inversion
(0 < gain <= 1 learns without overshooting a correct model). ``lead`` covers the
delay from command to angle. ``Q`` is a second-order Butterworth low-pass run
forwards and backwards (no phase), which keeps the learning from amplifying the
high-frequency error a delayed plant cannot follow. ``base[k]`` is the output the
controller gave without the correction, so the corrected command stays within
[0, pw_max] us; where the output sat at pw_max with the angle still short, the
correction is not raised (anti-windup of the learning).

The correction belongs to one task: :meth:`IterativeLearning.begin` with another
task key (a new profile) or another length starts from zero, and a repetition
that was cut short (fewer than ``min_coverage`` of its samples recorded) teaches
nothing.
"""

from dataclasses import dataclass
import math

import numpy as np
from scipy import signal

from wrist_fes.errors import ConfigError
from wrist_fes.hardware import CONTROL_PERIOD_S, PW_HARD_MAX_US
from wrist_fes.validate import in_range

MAX_SAMPLES = 50_000  # samples of one repetition (1000 s at 50 Hz)


@dataclass(frozen=True)
class IlcConfig:
    """
    Settings of the learning (units in the names).

    :param pw_max_us: the corrected command never exceeds this (us).
    :param gain: fraction of one inversion learned per repetition (0, 1.5].
    :param lead_s: the error ``lead_s`` later updates the sample (s), 0 to 1 s.
    :param q_cutoff_hz: cutoff of the zero-phase robustness filter (Hz), 0.1 to 20.
    :param max_step_us: largest change of the correction per repetition and sample (us).
    :param min_coverage: fraction of a repetition's samples needed to learn from it.
    :param period_s: sample period of the repetition (s).
    """

    pw_max_us: float
    gain: float = 1.0
    lead_s: float = 0.16
    q_cutoff_hz: float = 4.0
    max_step_us: float = 40.0
    min_coverage: float = 0.9
    period_s: float = CONTROL_PERIOD_S

    def __post_init__(self) -> None:
        """Check every field against its range."""
        in_range('ilc pw_max_us', self.pw_max_us, 0.0, PW_HARD_MAX_US, unit='us', low_open=True)
        in_range('ilc.gain', self.gain, 0.0, 1.5, low_open=True)
        in_range('ilc.lead_s', self.lead_s, 0.0, 1.0, unit='s')
        in_range('ilc.q_cutoff_hz', self.q_cutoff_hz, 0.1, 20.0, unit='Hz')
        in_range('ilc.max_step_us', self.max_step_us, 0.0, PW_HARD_MAX_US, unit='us',
                 low_open=True)
        in_range('ilc min_coverage', self.min_coverage, 0.0, 1.0, low_open=True)
        in_range('ilc period_s', self.period_s, 0.0, 1.0, unit='s', low_open=True)
        if self.q_cutoff_hz >= 0.5 / self.period_s:
            raise ConfigError(f'ilc.q_cutoff_hz={self.q_cutoff_hz!r} is out of range: allowed '
                              f'below the Nyquist frequency {0.5 / self.period_s:g} Hz')

    @property
    def lead_samples(self) -> int:
        """Return the lead in whole samples."""
        return int(round(self.lead_s / self.period_s))


@dataclass(frozen=True)
class IlcUpdate:
    """
    What one repetition taught: its number, error, and the correction's change.

    ``learned`` is False when the repetition was cut short (nothing changed);
    ``rmse_deg`` is over the recorded samples; ``max_change_us`` the largest change
    of the correction; ``peak_us`` the largest |correction| after the update.
    """

    task_key: str
    repetition: int
    learned: bool
    coverage: float
    rmse_deg: float
    max_change_us: float
    peak_us: float


class IterativeLearning:
    """
    The learned correction of one repeated task (see the module docstring).

    Use per repetition: :meth:`begin`, then per sample :meth:`correction_us` and
    :meth:`record`, then :meth:`end`.
    """

    def __init__(self, config: IlcConfig) -> None:
        """Start with no task (every correction 0 us)."""
        self.config = config
        nyquist = 0.5 / config.period_s
        self._sos = signal.butter(2, config.q_cutoff_hz / nyquist, output='sos')
        self.reset()

    def reset(self) -> None:
        """Forget the task and its correction."""
        self.task_key = ''
        self._table = np.zeros(0)
        self._active = False
        self._repetition = 0

    @property
    def table_us(self) -> np.ndarray:
        """Return a copy of the current correction per sample (us)."""
        return self._table.copy()

    @property
    def active(self) -> bool:
        """Return True between :meth:`begin` and :meth:`end`."""
        return self._active

    def begin(self, task_key: str, repetition: int, samples: int) -> None:
        """
        Start recording repetition ``repetition`` of task ``task_key`` (``samples`` long).

        Another task key or length than the correction's resets it to zero.

        :raises ConfigError: for an empty key or a length outside 2 to 50000 samples.
        """
        if not isinstance(task_key, str) or not task_key:
            raise ConfigError(f'task_key={task_key!r} must be a non-empty string')
        if isinstance(samples, bool) or not isinstance(samples, int) \
                or not 2 <= samples <= MAX_SAMPLES:
            raise ConfigError(f'samples={samples!r} is out of range: allowed an integer 2 to '
                              f'{MAX_SAMPLES}')
        if task_key != self.task_key or samples != self._table.size:
            self.task_key = task_key
            self._table = np.zeros(samples)
        self._repetition = int(repetition)
        self._error = np.full(samples, np.nan)
        self._slope = np.zeros(samples)
        self._base = np.zeros(samples)
        self._high = np.zeros(samples, dtype=bool)
        self._active = True

    def correction_us(self, k: int) -> float:
        """Return the correction (us) at sample ``k`` of the repetition (0 outside it)."""
        if not self._active or not 0 <= k < self._table.size:
            return 0.0
        return float(self._table[k])

    def record(self, k: int, error_deg: float, slope_us_per_deg: float, base_us: float,
               saturated_high: bool) -> None:
        """
        Record sample ``k`` of the repetition.

        ``error_deg`` is r - y (deg), ``slope_us_per_deg`` the inverse slope,
        ``base_us`` the output without the correction (us), ``saturated_high``
        whether the command sat at pw_max.

        Samples outside the repetition or with non-finite values are ignored.
        """
        if not self._active or not 0 <= k < self._table.size:
            return
        if not (math.isfinite(error_deg) and math.isfinite(slope_us_per_deg)
                and math.isfinite(base_us)):
            return
        self._error[k] = error_deg
        self._slope[k] = max(slope_us_per_deg, 0.0)
        self._base[k] = min(max(base_us, 0.0), self.config.pw_max_us)
        self._high[k] = bool(saturated_high)

    def end(self) -> IlcUpdate:
        """
        Finish the repetition and learn from it (see the module docstring).

        :raises ConfigError: if no repetition was begun.
        """
        if not self._active:
            raise ConfigError('end() without begin(): no repetition to learn from')
        self._active = False
        cfg = self.config
        seen = np.isfinite(self._error)
        coverage = float(np.count_nonzero(seen)) / self._table.size
        rmse = float(np.sqrt(np.mean(self._error[seen] ** 2))) if np.any(seen) else math.nan
        if coverage < cfg.min_coverage:
            return IlcUpdate(self.task_key, self._repetition, False, coverage, rmse, 0.0,
                             float(np.max(np.abs(self._table), initial=0.0)))
        error = np.where(seen, self._error, 0.0)
        lead = cfg.lead_samples
        n = self._table.size
        ahead = np.minimum(np.arange(n) + lead, n - 1)
        delta = cfg.gain * self._slope[ahead] * error[ahead]
        delta = np.clip(delta, -cfg.max_step_us, cfg.max_step_us)
        delta = np.where(self._high & (delta > 0.0), 0.0, delta)
        filtered = self._filter(self._table + delta)
        updated = self._table + np.clip(filtered - self._table, -cfg.max_step_us,
                                        cfg.max_step_us)
        updated = np.clip(updated, -self._base, cfg.pw_max_us - self._base)
        change = float(np.max(np.abs(updated - self._table)))
        self._table = updated
        return IlcUpdate(self.task_key, self._repetition, True, coverage, rmse, change,
                         float(np.max(np.abs(updated))))

    def _filter(self, values: np.ndarray) -> np.ndarray:
        """Return ``values`` through the zero-phase Q filter (unfiltered if too short)."""
        padlen = min(values.size - 1, 3 * (2 * len(self._sos) + 1))
        if values.size < 4:
            return values
        return signal.sosfiltfilt(self._sos, values, padlen=padlen)
