# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The paper's identification ramp and a runner of the ramp protocol.

The ramp raises the pulse width from 0 to 350 us in 1 us steps, one step per
stimulation pulse, then lowers it back to 0 at the same rate (docs/paper.md,
"Identification ramp"). At 50 Hz that is 7 s up and 7 s down.
:func:`run_ramp_trials` applies it to any simulated wrist (an object with
``step(pw_us, dt_s)`` and ``angle_deg``) the way the paper did: ten trials
from rest with a rest between them, the angle sampled at 100 Hz.
"""

from dataclasses import dataclass
import math
from typing import Protocol

import numpy as np

from wrist_fes.errors import ConfigError
from wrist_fes.protocol.v1 import PW_HARD_LIMIT_US
from wrist_fes.validate import positive


def ramp_profile(peak_us: float = 350.0, step_us: float = 1.0) -> np.ndarray:
    """
    Return the identification ramp, one pulse width (us) per stimulation pulse.

    The values are 0, step, 2 step, ..., peak, ..., step, 0: ``2 * peak / step + 1``
    pulses (701 for the defaults: 7 s up and 7 s down at 50 Hz).

    :param peak_us: the top of the ramp, 0 < peak_us <= 350 us.
    :param step_us: the increment per pulse, 0 < step_us <= peak_us, and peak_us
        must be a whole number of steps.
    :raises ConfigError: naming the bad value and its allowed range.
    """
    for name, value in (('peak_us', peak_us), ('step_us', step_us)):
        if isinstance(value, bool) or not isinstance(value, (int, float)) \
                or not math.isfinite(value):
            raise ConfigError(f'{name}={value!r} must be a finite number of us')
    if not 0.0 < peak_us <= PW_HARD_LIMIT_US:
        raise ConfigError(f'peak_us={peak_us!r} is out of range: allowed above 0 up to '
                          f'{PW_HARD_LIMIT_US} us')
    if not 0.0 < step_us <= peak_us:
        raise ConfigError(f'step_us={step_us!r} is out of range: allowed above 0 up to '
                          f'peak_us={peak_us!r} us')
    steps = peak_us / step_us
    n = int(round(steps))
    if abs(steps - n) > 1e-9 * max(1.0, steps):
        raise ConfigError(f'peak_us={peak_us!r} is not a whole number of step_us={step_us!r} '
                          f'steps ({steps:g})')
    up = np.arange(n + 1, dtype=float) * step_us
    return np.concatenate([up, up[-2::-1]])


class SimulatedWrist(Protocol):
    """What :func:`run_ramp_trials` needs of a simulated wrist."""

    angle_deg: float

    def step(self, pw_us: float, dt_s: float) -> None:
        """Advance by ``dt_s`` (s) while delivering ``pw_us`` (us)."""


@dataclass(frozen=True, eq=False)
class RampTrial:
    """One recorded ramp trial: time from trial start (s), commanded pw (us), angle (deg)."""

    t_s: np.ndarray
    pw_us: np.ndarray
    angle_deg: np.ndarray


def run_ramp_trials(wrist: SimulatedWrist, trials: int = 10, rest_s: float = 30.0,
                    baseline_s: float = 1.0, profile: np.ndarray | None = None,
                    pulse_hz: float = 50.0, samples_per_pulse: int = 2) -> list[RampTrial]:
    """
    Run the ramp protocol on ``wrist`` and record each trial.

    Each trial records ``baseline_s`` of rest, then the ramp (each pulse held
    for 1/pulse_hz s, the angle sampled ``samples_per_pulse`` times per pulse).
    Between trials the wrist rests ``rest_s`` in total (the next baseline is
    part of that rest).

    :param wrist: the simulated wrist (starts at rest).
    :param trials: number of ramp trials (>= 1).
    :param rest_s: rest between the end of one ramp and the start of the next (s).
    :param baseline_s: recorded rest before each ramp (s), at most ``rest_s``.
    :param profile: pulse widths (us), one per pulse; :func:`ramp_profile` by default.
    :param pulse_hz: stimulation rate (Hz).
    :param samples_per_pulse: angle samples per pulse (2 gives 100 Hz at 50 Hz).
    :returns: one :class:`RampTrial` per trial.
    :raises ConfigError: for a bad argument, naming it.
    """
    if isinstance(trials, bool) or not isinstance(trials, int) or trials < 1:
        raise ConfigError(f'trials={trials!r} is out of range: allowed an integer >= 1')
    if isinstance(samples_per_pulse, bool) or not isinstance(samples_per_pulse, int) \
            or samples_per_pulse < 1:
        raise ConfigError(f'samples_per_pulse={samples_per_pulse!r} is out of range: '
                          'allowed an integer >= 1')
    rest_s = positive('rest_s', rest_s, 's', allow_zero=True)
    baseline_s = positive('baseline_s', baseline_s, 's')
    pulse_hz = positive('pulse_hz', pulse_hz, 'Hz')
    if trials > 1 and baseline_s > rest_s:
        raise ConfigError(f'baseline_s={baseline_s!r} is out of range: allowed up to '
                          f'rest_s={rest_s!r} s')
    pulses = ramp_profile() if profile is None else np.asarray(profile, dtype=float)
    dt = 1.0 / (pulse_hz * samples_per_pulse)
    n_base = max(1, int(round(baseline_s / dt)))
    quiet = int(round((rest_s - baseline_s) / dt))
    records = []
    for trial in range(trials):
        if trial:
            for _ in range(quiet):
                wrist.step(0.0, dt)
        commands = np.concatenate([np.zeros(n_base), np.repeat(pulses, samples_per_pulse)])
        angles = np.empty(commands.size)
        for i, pw in enumerate(commands):
            wrist.step(float(pw), dt)
            angles[i] = wrist.angle_deg
        records.append(RampTrial(t_s=np.arange(1, commands.size + 1) * dt, pw_us=commands,
                                 angle_deg=angles))
    return records
