# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The dynamics fit: delay, activation and limb second order from the excitation trials.

The excitation trials (pulse-width steps among a few levels,
:mod:`wrist_fes.identification.excitation`) are fitted with
:class:`~wrist_fes.model.dynamics.LimbDynamics`. The static part is not taken from the
ramps: every trial gets its own steady-state angle for each of its pulse-width levels
(linear parameters, solved exactly for each trial by least squares: variable
projection), because the static gain moves from trial to trial (fatigue, the
recruitment threshold of each burst) by more than the step dynamics can be allowed to
absorb. The nonlinear parameters (delay, rise and fall time constants, natural
frequency, damping ratio) minimise the output error over all trials: first with the
delay fixed on a grid (0 to 200 ms in 25 ms steps), each grid point from the same
start, then all five free from the best point. ``gain`` is the least-squares ratio of
the fitted levels to the ramp model's static curve at those pulse widths.

Scores (% best fit, Eq. 3): in-sample with each trial's own levels; held out, with two
or more trials, by fitting without one trial (warm start) and predicting it from the
ramp model's static curve times that fit's gain: a prediction with no parameter taken
from the trial it scores.
"""

from collections.abc import Sequence
from dataclasses import dataclass
import math
from typing import Any

import numpy as np
from scipy import optimize

from wrist_fes.errors import IdentificationError, ModelError
from wrist_fes.identification.scoring import best_fit_percent
from wrist_fes.identification.trials import Trial
from wrist_fes.model.dynamics import LimbDynamics
from wrist_fes.model.structures import SAMPLE_TIME_S
from wrist_fes.model.wiener import WienerModel

DELAY_GRID_S = tuple(0.025 * k for k in range(9))  # 0 to 200 ms
# (delay s, ln tau_rise s, ln tau_fall s, ln wn rad/s, zeta): the start and the bounds
START = (0.06, math.log(0.15), math.log(0.1), math.log(8.0), 0.8)
LOW = (0.0, math.log(0.005), math.log(0.005), math.log(1.0), 0.1)
HIGH = (0.4, math.log(2.0), math.log(2.0), math.log(60.0), 3.0)
MIN_RESPONSE_DEG = 2.0  # an excitation trial must move at least this much
GRID_NFEV = 30
FINAL_NFEV = 150


@dataclass(frozen=True)
class DynamicsFit:
    """
    The fitted dynamics and how well they describe and predict the trials.

    ``fit_percent``: % best fit of the joint fit on each trial (its own levels);
    ``held_out_percent``: each trial predicted by the fit without it (empty with one
    trial); ``rms_deg``: RMS residual of the joint fit (deg); ``trials``: names used.
    """

    dynamics: LimbDynamics
    fit_percent: tuple[float, ...]
    held_out_percent: tuple[float, ...]
    rms_deg: float
    trials: tuple[str, ...]
    n_evaluations: int

    @property
    def score_percent(self) -> float:
        """Return the held-out mean % best fit, or the in-sample one with one trial."""
        return float(np.mean(self.held_out_percent or self.fit_percent))

    def to_json(self) -> dict[str, Any]:
        """Return the fit as a JSON-ready dict (units in the names)."""
        return {**{k.split('.', 1)[1]: v for k, v in self.dynamics.to_values().items()},
                'fit_percent': [round(p, 3) for p in self.fit_percent],
                'held_out_percent': [round(p, 3) for p in self.held_out_percent],
                'score_percent': round(self.score_percent, 3), 'rms_deg': round(self.rms_deg, 4),
                'trials': list(self.trials), 'n_evaluations': self.n_evaluations}

    def subject_values(self) -> dict[str, float]:
        """Return the ``dynamics.*`` subject keys (fit_percent clipped to the schema's range)."""
        return {**self.dynamics.to_values(),
                'dynamics.fit_percent': float(min(max(self.score_percent, -1000.0), 100.0))}


@dataclass(frozen=True, eq=False)
class _TrialData:
    """One trial for the fit: static curve per sample (deg), angle above rest (deg)."""

    name: str
    v: np.ndarray
    y: np.ndarray


def _prepare(trials: Sequence[Trial], model: WienerModel) -> list[_TrialData]:
    rest = model.rest_angle_deg
    return [_TrialData(t.name, (np.asarray(model.static_curve(t.pw_us), dtype=float) - rest)
                       * (t.pw_us > 0.0), t.angle_rel_deg) for t in trials]


def _dynamics(theta: np.ndarray, gain: float = 1.0) -> LimbDynamics:
    return LimbDynamics(delay_s=float(theta[0]), activation_tau_s=math.exp(theta[1]),
                        deactivation_tau_s=math.exp(theta[2]),
                        natural_frequency_rad_s=math.exp(theta[3]),
                        damping_ratio=float(theta[4]), gain=gain)


def _levels(dynamics: LimbDynamics,
            trial: _TrialData) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Return (basis, fitted level angles, static-curve levels) of one trial."""
    basis, levels = dynamics.basis(trial.v, SAMPLE_TIME_S)
    if levels.size == 0:
        return basis, levels, levels
    fitted, *_ = np.linalg.lstsq(basis, trial.y, rcond=None)
    return basis, fitted, levels


def _residual(theta: np.ndarray, trials: Sequence[_TrialData]) -> np.ndarray:
    dynamics = _dynamics(theta)
    out = []
    for trial in trials:
        basis, fitted, _ = _levels(dynamics, trial)
        out.append(basis @ fitted - trial.y)
    return np.concatenate(out)


def _solve(trials: Sequence[_TrialData], theta0: np.ndarray, free: np.ndarray,
           max_nfev: int) -> tuple[np.ndarray, float, int]:
    """Least squares over the ``free`` coordinates; return (theta, cost, evaluations)."""
    low, high = np.asarray(LOW), np.asarray(HIGH)
    fixed = np.asarray(theta0, dtype=float).copy()

    def residual(z: np.ndarray) -> np.ndarray:
        theta = fixed.copy()
        theta[free] = z
        return _residual(theta, trials)
    z0 = np.clip(fixed[free], low[free] + 1e-9, high[free] - 1e-9)
    result = optimize.least_squares(residual, z0, bounds=(low[free], high[free]),
                                    x_scale='jac', method='trf', max_nfev=max_nfev)
    theta = fixed.copy()
    theta[free] = result.x
    return theta, float(result.cost), int(result.nfev)


def _fit(trials: Sequence[_TrialData], start: np.ndarray | None) -> tuple[np.ndarray, int]:
    """Return the fitted theta and the number of model evaluations."""
    evaluations = 0
    if start is None:
        free = np.array([False, True, True, True, True])
        best: tuple[np.ndarray, float] | None = None
        for delay in DELAY_GRID_S:
            theta0 = np.array(START, dtype=float)
            theta0[0] = delay
            theta, cost, n = _solve(trials, theta0, free, GRID_NFEV)
            evaluations += n
            if best is None or cost < best[1]:
                best = (theta, cost)
        assert best is not None
        start = best[0]
    theta, _, n = _solve(trials, start, np.ones(5, dtype=bool), FINAL_NFEV)
    return theta, evaluations + n


def _gain(theta: np.ndarray, trials: Sequence[_TrialData]) -> float:
    """Return the least-squares ratio of the fitted levels to the static-curve levels."""
    dynamics = _dynamics(theta)
    fitted, static = [], []
    for trial in trials:
        _, levels_fit, levels_static = _levels(dynamics, trial)
        fitted.append(levels_fit)
        static.append(levels_static)
    f, s = np.concatenate(fitted), np.concatenate(static)
    return float(np.dot(f, s) / np.dot(s, s)) if np.dot(s, s) > 0.0 else 1.0


def _checked(theta: np.ndarray, gain: float) -> LimbDynamics:
    try:
        return _dynamics(theta, gain)
    except ModelError as err:
        raise IdentificationError(f'the dynamics fit left the model range: {err}') from err


def usable_excitation(trials: Sequence[Trial]) -> list[Trial]:
    """Return the trials that can enter the dynamics fit (usable, moved >= 2 deg)."""
    return [t for t in trials if t.usable and t.max_flexion_deg >= MIN_RESPONSE_DEG]


def fit_dynamics(trials: Sequence[Trial], model: WienerModel) -> DynamicsFit:
    """
    Fit the step dynamics to excitation trials (see the module docstring).

    :param trials: excitation trials (from
        :func:`~wrist_fes.identification.pipeline.load_session`); only usable ones that
        moved 2 deg enter.
    :param model: the kept ramp model (its static curve gives the gain and the
        held-out predictions).
    :raises IdentificationError: if no trial is usable or the fit leaves the model range.
    """
    usable = usable_excitation(trials)
    if not usable:
        raise IdentificationError(f'no usable excitation trial among {len(trials)}: none '
                                  f'moved {MIN_RESPONSE_DEG:g} deg')
    data = _prepare(usable, model)
    theta, evaluations = _fit(data, None)
    dynamics = _checked(theta, min(max(_gain(theta, data), 0.2), 5.0))
    fit_scores = []
    residuals = []
    for trial in data:
        basis, fitted, _ = _levels(dynamics, trial)
        prediction = basis @ fitted
        fit_scores.append(best_fit_percent(trial.y, prediction))
        residuals.append(prediction - trial.y)
    held_out = []
    if len(data) >= 2:
        for i, trial in enumerate(data):
            rest = [t for k, t in enumerate(data) if k != i]
            theta_i, n = _fit(rest, theta)
            evaluations += n
            other = _checked(theta_i, min(max(_gain(theta_i, rest), 0.2), 5.0))
            held_out.append(best_fit_percent(trial.y, other.simulate(trial.v, SAMPLE_TIME_S)))
    residual = np.concatenate(residuals)
    return DynamicsFit(dynamics=dynamics, fit_percent=tuple(fit_scores),
                       held_out_percent=tuple(held_out),
                       rms_deg=float(np.sqrt(np.mean(residual ** 2))),
                       trials=tuple(t.name for t in data), n_evaluations=int(evaluations))
