# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Identification from ramp trials: trials, 8/2 splits, output-error fit, % best fit.

The paper's procedure (docs/paper.md, Eq. 3, Tables 1-3): ten ramp trials;
three iterations, each a random split into identification and validation
trials (8/2); the model is fitted on the identification trials and scored on
each validation trial with the % best fit of Eq. 3,
``100 (1 - ||y - y_hat|| / ||y - mean(y)||)``; the best iteration's model is
kept. Here every structure of wrist_fes.model.structures is fitted on the same
splits, side by side.

Angle offset: each trial is simulated from rest, and both the measured angle
and the model output are taken relative to their rest level (the measured
median before the first pulse; the model's output at u = 0), so a trial that
starts at, say, 1.5 deg is compared by its flexion above rest. Eq. 3 is
unchanged by a common offset.
"""

from collections.abc import Mapping, Sequence
import time

import numpy as np

from wrist_fes.errors import IdentificationError
from wrist_fes.identification.characteristics import ramp_characteristics, RampCharacteristics
from wrist_fes.identification.characteristics import summarize
from wrist_fes.identification.results import IdentificationReport, IterationResult, Model
from wrist_fes.identification.results import StructureResult
from wrist_fes.identification.scoring import _validation_count, best_fit_percent, Split, splits
from wrist_fes.identification.trials import Trial
from wrist_fes.model.narx import fit_narx, narx_available, NarxModel
from wrist_fes.model.structures import ALL_STRUCTURES, fit_wiener, FitData, InitialGuess
from wrist_fes.model.structures import SAMPLE_TIME_S, structure_names, STRUCTURES
from wrist_fes.model.structures import WIENER_STRUCTURES
from wrist_fes.paper import KEPT_FIT


SELECTION_MARGIN_PERCENT = 0.5  # a richer structure must beat a simpler one by this much
PAPER_BEST_FIT_PERCENT = dict(KEPT_FIT)  # Table 3, the chosen iterations
# narx is an outside baseline from an optional extra: fitted by default only where installed
DEFAULT_STRUCTURES = ALL_STRUCTURES if narx_available() else WIENER_STRUCTURES


def _half_crossings(trial: Trial) -> tuple[float, float, float] | None:
    """Return (u up, u down, ramp rate in us/s) where the angle crosses half its maximum."""
    rel = trial.angle_rel_deg
    peak = int(np.argmax(rel))
    half = 0.5 * rel[peak]
    up = np.flatnonzero(rel[:peak + 1] >= half)
    down = np.flatnonzero(rel[peak:] < half)
    rate = np.abs(np.diff(trial.pw_us))
    rate = rate[rate > 0]
    if not (up.size and down.size and rate.size):
        return None
    return (float(trial.pw_us[up[0]]), float(trial.pw_us[peak + down[0]]),
            float(np.median(rate)) / SAMPLE_TIME_S)


def initial_guess(trials: Sequence[Trial],
                  chars: Mapping[str, tuple[float, float]]) -> InitialGuess:
    """
    Return the fit's starting point from the ramp characteristics.

    The ceiling comes from the max flexion, the sigmoid width from
    pw_sat - pw_thresh (5 % and 95 % of max flexion, ~ 6 widths apart), the
    time constant and centre from the ramp's hysteresis: on a ramp of rate R the
    response lags by ~ tau, so the half-way angle is crossed at u_c + R tau going
    up and u_c - R tau coming down.
    """
    a = min(max(1.02 * chars['max_flexion_deg'][0], 2.0), 90.0)
    thresh, sat = chars['pw_thresh_us'][0], chars['pw_sat_us'][0]
    width = min(max((sat - thresh) / 6.0, 3.0), 150.0)
    tau, centre = 0.5, 0.5 * (thresh + sat)
    crossings = [c for c in (_half_crossings(t) for t in trials) if c is not None]
    if crossings:
        u_up = float(np.median([c[0] for c in crossings]))
        u_down = float(np.median([c[1] for c in crossings]))
        rate = float(np.median([c[2] for c in crossings]))
        tau = min(max((u_up - u_down) / (2.0 * rate), 0.05), 5.0)
        centre = 0.5 * (u_up + u_down)
    return InitialGuess(a_deg=a, centre_us=centre, width_us=width, tau_s=tau)


def _predict_rel(model: Model, trial: Trial) -> np.ndarray:
    if isinstance(model, NarxModel):
        return model.simulate_rel(trial.pw_us)
    return model.simulate(trial.pw_us) - model.rest_angle_deg


def model_prediction_deg(model: Model, trial: Trial) -> np.ndarray:
    """Return the model's angle (deg) for ``trial``, aligned to the trial's rest angle."""
    return _predict_rel(model, trial) + trial.rest_angle_deg


def fit_structure(name: str, trials: Sequence[Trial],
                  guess: InitialGuess | None = None) -> Model:
    """
    Fit structure ``name`` on ``trials`` (output-error least squares, from rest).

    :param guess: the starting point; from the trials' ramp characteristics if None.
    :returns: a :class:`WienerModel` (or a :class:`NarxModel` for 'narx').
    :raises IdentificationError: for an unknown structure or unusable trials.
    """
    structure_names([name])
    usable = [t for t in trials if t.usable]
    if not usable:
        raise IdentificationError('no usable trial to fit (all electrode_off or no_angle)')
    data = FitData.stack([t.pw_us for t in usable], [t.angle_rel_deg for t in usable])
    if name == 'narx':
        return fit_narx(data)
    if guess is None:
        guess = initial_guess(usable, summarize(_characteristics(usable)))
    return fit_wiener(name, data, guess).model


def _characteristics(trials: Sequence[Trial]) -> list[RampCharacteristics]:
    return [ramp_characteristics(t.t_s, t.pw_us, t.angle_deg) for t in trials]


def _select(results: Sequence[StructureResult], keep: str | None) -> str:
    usable = [r for r in results if r.controller_usable]
    if not usable:
        raise IdentificationError('no controller-usable structure was fitted: fit one of '
                                  + ', '.join(WIENER_STRUCTURES))
    if keep is not None:
        if keep not in {r.name for r in usable}:
            raise IdentificationError(f'keep={keep!r} was not fitted: fitted '
                                      + ', '.join(r.name for r in usable))
        return keep
    ordered = sorted(usable, key=lambda r: STRUCTURES[r.name].n_params)
    chosen = ordered[0]
    for result in ordered[1:]:
        if result.held_out[0] > chosen.held_out[0] + SELECTION_MARGIN_PERCENT:
            chosen = result
    return chosen.name


def identify(trials: Sequence[Trial], seed: int = 0,
             structures: Sequence[str] = DEFAULT_STRUCTURES, iterations: int = 3,
             n_validation: int | None = None, keep: str | None = None
             ) -> IdentificationReport:
    """
    Fit every structure on the same seeded splits and score it on held-out trials.

    :param trials: from :func:`find_trials`; only usable trials enter the fit.
    :param seed: seed of the random splits.
    :param structures: names from wrist_fes.model.structures.ALL_STRUCTURES.
    :param iterations: number of random splits (the paper: 3).
    :param n_validation: validation trials per split (default: 20 % of the trials,
        at least 1; 2 of 10 as in the paper).
    :param keep: force the kept structure (None: the best, see
        :class:`IdentificationReport`).
    :raises IdentificationError: with fewer than 2 usable trials or a bad name.
    """
    names = structure_names(list(structures))
    usable = [t for t in trials if t.usable]
    excluded = tuple((t.name, t.status) for t in trials if not t.usable)
    if len(usable) < 2:
        raise IdentificationError(f'{len(usable)} usable trial(s) of {len(trials)}: need at '
                                  'least 2 (one to fit, one to validate)')
    chars = _characteristics(usable)
    summary = summarize(chars)
    guess = initial_guess(usable, summary)
    plan = splits(len(usable), seed, iterations,
                  n_validation if n_validation is not None else _validation_count(len(usable)))
    results = [StructureResult(name, tuple(_run_iteration(name, usable, i + 1, split, guess)
                                           for i, split in enumerate(plan)))
               for name in names]
    return IdentificationReport(
        seed=seed, trials=tuple(t.name for t in usable), excluded=excluded,
        characteristics=tuple((t.name, c) for t, c in zip(usable, chars)),
        summary=tuple(summary.items()), structures=tuple(results),
        kept=_select(results, keep))


def _run_iteration(name: str, trials: Sequence[Trial], iteration: int, split: Split,
                   guess: InitialGuess) -> IterationResult:
    ident = [trials[i] for i in split.identification]
    valid = [trials[i] for i in split.validation]
    start = time.perf_counter()
    model = fit_structure(name, ident, guess)
    elapsed = time.perf_counter() - start
    scores = tuple(best_fit_percent(t.angle_rel_deg, _predict_rel(model, t)) for t in valid)
    return IterationResult(iteration=iteration,
                           identification_trials=tuple(t.name for t in ident),
                           validation_trials=tuple(t.name for t in valid),
                           best_fit_percent=scores, fit_time_s=elapsed, model=model)
