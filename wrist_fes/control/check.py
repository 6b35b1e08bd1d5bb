# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The tuning check on the person: a few small steps, judged on the measured angle.

After tuning (which runs on models of the person), ``wrist-fes check`` (and the
main job) makes :attr:`CheckSettings.steps` steps from rest to
:attr:`CheckSettings.fraction` of the person's span, each
:attr:`CheckSettings.step_s` long, and judges each on the measured angle
(:func:`judge_step`):

* **overshoot** above :attr:`CheckSettings.overshoot_pct` % of the step;
* **oscillation**: :attr:`CheckSettings.sign_changes` or more error sign changes
  beyond a band of max(0.5 deg, 5 % of the step) (the hysteresis count of
  :mod:`wrist_fes.control.oscillation`);
* **unsettled**: the angle is not inside the 5 % band at the end of the step;
* **guard**: the controller's run-time oscillation guard acted during the step.

Any of these fails the round: every PID gain and the dead-zone offset are
multiplied by :attr:`CheckSettings.detune_factor` (an offset close to a threshold
that moved lower drives the wrist up by itself; lower gains alone would correct
it later, not sooner) and the round repeats, at most
:attr:`CheckSettings.max_rounds` rounds (:class:`TuningCheck`); a round that
failed only for not settling ends the check (lower gains would settle later). Settling slower
than :attr:`CheckSettings.settling_s` is reported ('slow') but does not fail a
round: detuning cannot make it faster, and a slow, stable loop is safe. The
gains of the first round that passes are the verified gains; if none passes,
the check fails and nothing is verified. Pure: the caller runs the steps on the
graph and hands over the samples.
"""

from collections.abc import Sequence
from dataclasses import dataclass, field
import math
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from wrist_fes.control.pid import PidGains
from wrist_fes.control.tracking import trial_metrics
from wrist_fes.errors import ConfigError

SETTLING_BAND = 0.05
MIN_BAND_DEG = 0.5


@dataclass(frozen=True)
class CheckSettings:
    """
    The check's steps and bounds (units in the names).

    :param fraction: step target as a fraction of the span (0.1 to 0.8).
    :param steps: check steps per round (1 to 5).
    :param step_s: length of each step (s, 3 to 20).
    :param rest_s: rest at 0 us between steps (s, 1 to 60).
    :param max_rounds: rounds at most, the first with the tuned gains (1 to 5).
    :param detune_factor: gain factor after a failed round (0.2 to 0.9).
    :param overshoot_pct: overshoot bound (% of the step).
    :param settling_s: settling bound (s, reported only).
    :param sign_changes: error sign changes that make an oscillation (2 to 20).
    """

    fraction: float = 0.4
    steps: int = 2
    step_s: float = 6.0
    rest_s: float = 4.0
    max_rounds: int = 3
    detune_factor: float = 0.6
    overshoot_pct: float = 5.0
    settling_s: float = 1.5
    sign_changes: int = 3

    def __post_init__(self) -> None:
        """Check every field's range; the message names it."""
        for name, low, high in (('fraction', 0.1, 0.8), ('step_s', 3.0, 20.0),
                                ('rest_s', 1.0, 60.0), ('detune_factor', 0.2, 0.9),
                                ('overshoot_pct', 0.5, 50.0), ('settling_s', 0.2, 10.0)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not (math.isfinite(value) and low <= value <= high):
                raise ConfigError(f'check {name}={value!r} is out of range: allowed '
                                  f'{low:g} to {high:g}')
        for name, low, high in (('steps', 1, 5), ('max_rounds', 1, 5), ('sign_changes', 2, 20)):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or not low <= value <= high:
                raise ConfigError(f'check {name}={value!r} is out of range: allowed an '
                                  f'integer {low} to {high}')


def check_reference_deg(reach_deg: float, angle_max_deg: float,
                        settings: CheckSettings = CheckSettings()) -> float:
    """
    Return the check steps' reference (deg): the fraction of the span, within safe bounds.

    :param reach_deg: the largest steady angle the person reaches (deg above rest,
        e.g. the model's static curve at pw_max).
    :param angle_max_deg: the safety limit (deg); the reference stays 5 deg below it.
    :raises ConfigError: if the span leaves no room for a step of at least 3 deg.
    """
    target = min(settings.fraction * reach_deg, angle_max_deg - 5.0)
    if not (math.isfinite(target) and target >= 3.0):
        raise ConfigError(f'no room for a check step: span {reach_deg:.3g} deg, '
                          f'angle_max {angle_max_deg:.3g} deg (a step needs >= 3 deg)')
    return float(target)


def sign_changes(error_deg: np.ndarray, band_deg: float) -> int:
    """Return how often the error goes from beyond +band to beyond -band or back."""
    side, count = 0, 0
    for e in error_deg:
        now = 1 if e > band_deg else (-1 if e < -band_deg else 0)
        if now and now != side:
            if side:
                count += 1
            side = now
    return count


@dataclass(frozen=True)
class StepResult:
    """One check step judged on the measured angle (deg, %, s)."""

    reference_deg: float
    start_deg: float
    overshoot_pct: float
    settling_s: float
    ss_rmse_deg: float
    sign_changes: int
    guard_acted: bool
    failures: tuple[str, ...]
    slow: bool

    @property
    def passed(self) -> bool:
        """Return True if nothing failed (a slow step passes)."""
        return not self.failures


def judge_step(t_s: ArrayLike, angle_deg: ArrayLike, reference_deg: float,
               start_deg: float, settings: CheckSettings = CheckSettings(),
               guard_acted: bool = False) -> StepResult:
    """
    Judge one check step (module docstring).

    :param t_s: sample times from the reference step (s), increasing.
    :param angle_deg: measured angles (deg).
    :param reference_deg: the step's reference (deg).
    :param start_deg: the angle when the reference stepped (deg).
    :param guard_acted: the controller's oscillation guard reported an event in the step.
    """
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(angle_deg, dtype=float)
    m = trial_metrics(t, reference_deg, y, step_time_s=0.0, start_deg=start_deg,
                      ss_window_s=min(2.0, 0.5 * float(t[-1])), band=SETTLING_BAND)
    step = abs(reference_deg - start_deg)
    changes = sign_changes(reference_deg - y, max(MIN_BAND_DEG, SETTLING_BAND * step))
    failures = []
    if m.overshoot_pct > settings.overshoot_pct:
        failures.append('overshoot')
    if changes >= settings.sign_changes:
        failures.append('oscillation')
    if not math.isfinite(m.settling_time_s):
        failures.append('unsettled')
    if guard_acted:
        failures.append('guard')
    slow = math.isfinite(m.settling_time_s) and m.settling_time_s > settings.settling_s
    return StepResult(float(reference_deg), float(start_deg), m.overshoot_pct,
                      m.settling_time_s, m.ss_rmse_deg, changes, guard_acted,
                      tuple(failures), slow)


@dataclass(frozen=True)
class CheckRound:
    """The gains and dead-zone offset (us) of one round and how each step went."""

    gains: PidGains
    factor: float
    steps: tuple[StepResult, ...]
    offset_us: float = 0.0

    @property
    def passed(self) -> bool:
        """Return True if every step passed."""
        return all(s.passed for s in self.steps)


@dataclass
class TuningCheck:
    """
    The bounded detune loop: tuned gains first, then x detune_factor per failed round.

    :param tuned: the gains the tuner chose.
    :param settings: steps and bounds.
    :param tuned_offset_us: the dead-zone offset the tuner chose (us); detuned alike.
    """

    tuned: PidGains
    settings: CheckSettings = CheckSettings()
    rounds: list[CheckRound] = field(default_factory=list)
    tuned_offset_us: float = 0.0

    @property
    def factor(self) -> float:
        """Return the gain factor of the next round (1 for the first)."""
        return self.settings.detune_factor ** len(self.rounds)

    @property
    def gains(self) -> PidGains:
        """Return the gains to run the next round with."""
        f, g = self.factor, self.tuned
        return PidGains(g.kp * f, g.ki * f, g.kd * f, g.n)

    @property
    def offset_us(self) -> float:
        """Return the dead-zone offset (us) to run the next round with."""
        return round(self.tuned_offset_us * self.factor, 1)

    @property
    def done(self) -> bool:
        """
        Return True once a round passed, the rounds are used up, or detuning cannot help.

        A round that failed only because the angle did not settle (no overshoot, no
        oscillation, no guard event) is too slow already: lower gains would be slower.
        """
        if self.verified is not None or len(self.rounds) >= self.settings.max_rounds:
            return True
        last = self.rounds[-1] if self.rounds else None
        return last is not None and {f for s in last.steps for f in s.failures} == {'unsettled'}

    @property
    def verified(self) -> CheckRound | None:
        """Return the round that passed (its gains are the verified ones), or None."""
        return next((r for r in self.rounds if r.passed), None)

    def record(self, steps: Sequence[StepResult]) -> CheckRound:
        """
        Record the steps of the round just run (with :attr:`gains`); return the round.

        :raises ConfigError: if the check is already done or no step is given.
        """
        if self.done:
            raise ConfigError('the tuning check is done: no more rounds')
        if not steps:
            raise ConfigError('a check round needs at least one step')
        result = CheckRound(self.gains, self.factor, tuple(steps), self.offset_us)
        self.rounds.append(result)
        return result

    def summary(self) -> str:
        """Return one line: verified (with the factor) or failed, and each round's failures."""
        parts = []
        for k, r in enumerate(self.rounds, 1):
            failed = sorted({f for s in r.steps for f in s.failures})
            parts.append(f'round {k} (gains x{r.factor:.3g}): '
                         + ('passed' if r.passed else 'failed: ' + ', '.join(failed)))
        head = (f'verified with the gains x{self.verified.factor:.3g}' if self.verified
                else 'not verified')
        return f'{head}; ' + '; '.join(parts)

    def report(self) -> dict[str, Any]:
        """
        Return the check's figures for the subject file's ``check:`` section.

        Flat scalars and lists of numbers only (a ROS parameter file must parse it).
        """
        final = self.verified or (self.rounds[-1] if self.rounds else None)
        out: dict[str, Any] = {'result': 'verified' if self.verified else 'failed',
                               'rounds': len(self.rounds),
                               'gain_factor': float(final.factor) if final else 1.0,
                               'offset_us': float(final.offset_us) if final else 0.0,
                               'summary': self.summary()}
        if final is not None:
            out.update({
                'reference_deg': float(final.steps[0].reference_deg),
                'overshoot_pct': [round(s.overshoot_pct, 3) for s in final.steps],
                'settling_s': [round(s.settling_s, 3) if math.isfinite(s.settling_s)
                               else -1.0 for s in final.steps],
                'ss_rmse_deg': [round(s.ss_rmse_deg, 4) for s in final.steps],
                'sign_changes': [float(s.sign_changes) for s in final.steps],
                'slow': any(s.slow for s in final.steps),
                'bounds': f'overshoot <= {self.settings.overshoot_pct:g} %, fewer than '
                          f'{self.settings.sign_changes} sign changes, settled within '
                          f'{self.settings.step_s:g} s; settling <= '
                          f'{self.settings.settling_s:g} s reported only',
            })
        return out
