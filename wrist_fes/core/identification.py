# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Identification from ramp trials: trials, 8/2 splits, output-error fit, % best fit.

The paper's procedure (PAPER_NOTES.md, Eq. 3, Tables 1-3): ten ramp trials;
three iterations, each a random split into identification and validation
trials (8/2); the model is fitted on the identification trials and scored on
each validation trial with the % best fit of Eq. 3,
``100 (1 - ||y - y_hat|| / ||y - mean(y)||)``; the best iteration's model is
kept. Here every structure of wrist_fes.core.structures is fitted on the same
splits, side by side.

Angle offset: each trial is simulated from rest, and both the measured angle
and the model output are taken relative to their rest level (the measured
median before the first pulse; the model's output at u = 0), so a trial that
starts at, say, 1.5 deg is compared by its flexion above rest. Eq. 3 is
unchanged by a common offset.
"""

from dataclasses import dataclass, field, fields
import math
import time
from typing import Any, Dict, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np

from wrist_fes.core.characteristics import ramp_characteristics, RampCharacteristics, summarize
from wrist_fes.core.errors import IdentificationError
from wrist_fes.core.paper import KEPT_FIT
from wrist_fes.core.structures import (ALL_STRUCTURES, fit_narx, fit_wiener, FitData,
                                       InitialGuess, NarxModel, SAMPLE_TIME_S,
                                       structure_names, STRUCTURES, WIENER_STRUCTURES)
from wrist_fes.core.subject import paper_subject, validate
from wrist_fes.core.wiener import PW_HARD_MAX_US, WienerModel

MIN_FLEXION_DEG = 2.0  # a trial rising less than this: electrode off
ANGLE_MARGIN_DEG = 5.0  # safety.angle_max_deg = mean max flexion + this (capped at 90)
ANGLE_CAP_DEG = 90.0
SELECTION_MARGIN_PERCENT = 0.5  # a richer structure must beat a simpler one by this much
PAPER_BEST_FIT_PERCENT = dict(KEPT_FIT)  # Table 3, the chosen iterations
DEFAULT_STRUCTURES = ALL_STRUCTURES
STATUS_OK = 'ok'
STATUS_ELECTRODE_OFF = 'electrode_off'
STATUS_NO_ANGLE = 'no_angle'
STATUS_EXCLUDED = 'excluded_by_session'  # the recording flagged it (e.g. cut short)
STATUSES = (STATUS_OK, STATUS_ELECTRODE_OFF, STATUS_NO_ANGLE, STATUS_EXCLUDED)

Model = Union[WienerModel, NarxModel]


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


def _excursions(active: np.ndarray, min_gap: int) -> List[Tuple[int, int]]:
    """Return [start, end) index runs of ``active``, merging gaps shorter than min_gap."""
    edges = np.diff(np.concatenate([[0], active.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    runs: List[Tuple[int, int]] = []
    for start, end in zip(starts, ends):
        if runs and start - runs[-1][1] < min_gap:
            runs[-1] = (runs[-1][0], int(end))
        else:
            runs.append((int(start), int(end)))
    return runs


def _sorted_series(t_s: Sequence[float], values: Sequence[float],
                   name: str) -> Tuple[np.ndarray, np.ndarray]:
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


def find_trials(t_s: Sequence[float], pw_us: Sequence[float], angle_t_s: Sequence[float],
                angle_deg: Sequence[float], sample_time_s: float = SAMPLE_TIME_S,
                rest_before_s: float = 1.0, rest_after_s: float = 1.0,
                min_gap_s: float = 0.5, min_duration_s: float = 0.5,
                max_gap_s: float = 0.25,
                min_flexion_deg: float = MIN_FLEXION_DEG) -> List[Trial]:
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
    pw_grid = np.where(pw_ok, _hold(t_pw, pw, grid), np.nan)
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
    trials: List[Trial] = []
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


def best_fit_percent(y: Sequence[float], y_hat: Sequence[float]) -> float:
    """
    Return the % best fit of Eq. 3: 100 (1 - ||y - y_hat|| / ||y - mean(y)||).

    100 is a perfect fit; 0 is no better than the mean; it can be negative.

    :raises IdentificationError: if the shapes differ or y is constant.
    """
    y_arr = np.asarray(y, dtype=float)
    yh_arr = np.asarray(y_hat, dtype=float)
    if y_arr.shape != yh_arr.shape or y_arr.size == 0:
        raise IdentificationError(f'best fit needs y and y_hat of one non-empty shape, got '
                                  f'{y_arr.shape} and {yh_arr.shape}')
    spread = float(np.linalg.norm(y_arr - np.mean(y_arr)))
    if spread == 0.0:
        raise IdentificationError('best fit is undefined for a constant measured angle')
    return 100.0 * (1.0 - float(np.linalg.norm(y_arr - yh_arr)) / spread)


@dataclass(frozen=True)
class Split:
    """One iteration's trial indices: identification and validation (disjoint)."""

    identification: Tuple[int, ...]
    validation: Tuple[int, ...]


def splits(n_trials: int, seed: int, iterations: int = 3, n_validation: int = 2) -> List[Split]:
    """
    Return random identification/validation splits, seeded, one per iteration.

    Each split holds ``n_validation`` validation trials and the rest for
    identification; validation sets differ between iterations while enough
    combinations exist.

    :raises IdentificationError: if ``n_validation`` is not in 1 .. n_trials - 1.
    """
    if not 1 <= n_validation < n_trials:
        raise IdentificationError(f'n_validation={n_validation} is out of range for '
                                  f'{n_trials} trials: allowed 1 to {n_trials - 1}')
    if iterations < 1:
        raise IdentificationError(f'iterations={iterations} is out of range: allowed >= 1')
    rng = np.random.default_rng(seed)
    n_sets = math.comb(n_trials, n_validation)
    seen: set = set()
    out: List[Split] = []
    while len(out) < iterations:
        validation = tuple(sorted(int(i) for i in rng.choice(n_trials, n_validation,
                                                             replace=False)))
        if validation in seen and len(seen) < n_sets:
            continue
        seen.add(validation)
        identification = tuple(i for i in range(n_trials) if i not in validation)
        out.append(Split(identification, validation))
    return out


def _validation_count(n_trials: int) -> int:
    """Return the paper's 2 of 10 share of validation trials (at least 1)."""
    return max(1, int(round(0.2 * n_trials)))


def _half_crossings(trial: Trial) -> Optional[Tuple[float, float, float]]:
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
                  chars: Mapping[str, Tuple[float, float]]) -> InitialGuess:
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
                  guess: Optional[InitialGuess] = None) -> Model:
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


def _characteristics(trials: Sequence[Trial]) -> List[RampCharacteristics]:
    return [ramp_characteristics(t.t_s, t.pw_us, t.angle_deg) for t in trials]


def _mean_sd(values: Sequence[float]) -> Tuple[float, float]:
    arr = np.asarray(values, dtype=float)
    return float(np.mean(arr)), float(np.std(arr, ddof=1)) if arr.size > 1 else 0.0


@dataclass(frozen=True)
class IterationResult:
    """One structure on one split: trials, % best fit per validation trial, model."""

    iteration: int
    identification_trials: Tuple[str, ...]
    validation_trials: Tuple[str, ...]
    best_fit_percent: Tuple[float, ...]
    fit_time_s: float
    model: Any = field(compare=False, repr=False)

    @property
    def mean_percent(self) -> float:
        """Return the mean % best fit over the validation trials."""
        return _mean_sd(self.best_fit_percent)[0]

    @property
    def sd_percent(self) -> float:
        """Return the sample sd of the % best fit over the validation trials."""
        return _mean_sd(self.best_fit_percent)[1]

    def to_json(self) -> dict:
        """Return a JSON-ready dict."""
        return {
            'iteration': self.iteration,
            'identification_trials': list(self.identification_trials),
            'validation': [{'trial': n, 'best_fit_percent': p}
                           for n, p in zip(self.validation_trials, self.best_fit_percent)],
            'mean_percent': self.mean_percent, 'sd_percent': self.sd_percent,
            'fit_time_s': self.fit_time_s, 'model': _describe(self.model),
        }


def _describe(model: Model) -> dict:
    if isinstance(model, NarxModel):
        return model.describe()
    return model.to_subject_values()


@dataclass(frozen=True)
class StructureResult:
    """One structure over all iterations; the best iteration's model is kept."""

    name: str
    iterations: Tuple[IterationResult, ...]

    @property
    def controller_usable(self) -> bool:
        """Return True if the controller can run on this structure (not NARX)."""
        return self.name in WIENER_STRUCTURES

    @property
    def best(self) -> IterationResult:
        """Return the iteration with the highest mean validation % best fit."""
        return max(self.iterations, key=lambda it: it.mean_percent)

    @property
    def model(self) -> Model:
        """Return the best iteration's model."""
        return self.best.model

    @property
    def held_out(self) -> Tuple[float, float]:
        """Return (mean, sd) of the per-iteration mean % best fit."""
        return _mean_sd([it.mean_percent for it in self.iterations])

    @property
    def fit_time_s(self) -> float:
        """Return the total fit time over the iterations (s, wall clock)."""
        return float(sum(it.fit_time_s for it in self.iterations))

    def to_json(self) -> dict:
        """Return a JSON-ready dict."""
        mean, sd = self.held_out
        return {'controller_usable': self.controller_usable,
                'held_out_mean_percent': mean, 'held_out_sd_percent': sd,
                'best_iteration': self.best.iteration, 'fit_time_s': self.fit_time_s,
                'iterations': [it.to_json() for it in self.iterations],
                'model': _describe(self.model)}


@dataclass(frozen=True)
class IdentificationReport:
    """
    The whole identification: per structure and iteration, the kept model, Table 1.

    ``kept`` is the controller-usable structure with the best held-out mean (a richer
    structure must beat every simpler one by 0.5 % to be kept); its best iteration's
    model is :attr:`kept_model`.
    """

    seed: int
    trials: Tuple[str, ...]
    excluded: Tuple[Tuple[str, str], ...]
    characteristics: Tuple[Tuple[str, RampCharacteristics], ...]
    summary: Tuple[Tuple[str, Tuple[float, float]], ...]
    structures: Tuple[StructureResult, ...]
    kept: str

    def __str__(self) -> str:
        """Return a one-line summary: kept structure, iteration and % best fit."""
        kept = self.kept_result
        mean, sd = kept.held_out
        return (f'kept {kept.name}, iteration {kept.best.iteration}: '
                f'{kept.best.mean_percent:.2f} +- {kept.best.sd_percent:.2f} % best fit on '
                f'{", ".join(kept.best.validation_trials)}; held-out over iterations '
                f'{mean:.2f} +- {sd:.2f} %; {len(self.trials)} trials'
                + (f', {len(self.excluded)} excluded' if self.excluded else ''))

    def structure(self, name: str) -> StructureResult:
        """
        Return the result of structure ``name``.

        :raises IdentificationError: if it was not fitted.
        """
        for result in self.structures:
            if result.name == name:
                return result
        raise IdentificationError(f'structure {name!r} was not fitted: fitted '
                                  + ', '.join(r.name for r in self.structures))

    @property
    def kept_result(self) -> StructureResult:
        """Return the kept structure's result."""
        return self.structure(self.kept)

    @property
    def kept_model(self) -> WienerModel:
        """Return the kept model (the kept structure's best iteration)."""
        return self.kept_result.model

    @property
    def summary_dict(self) -> Dict[str, Tuple[float, float]]:
        """Return the Table 1 characteristics as {field: (mean, sd)}."""
        return dict(self.summary)

    def to_json(self) -> dict:
        """Return the report as one JSON-ready dict."""
        kept = self.kept_result
        mean, sd = kept.held_out
        return {
            'seed': self.seed,
            'trials': list(self.trials),
            'excluded_trials': [{'trial': n, 'reason': r} for n, r in self.excluded],
            'characteristics': {
                'mean_sd': {k: list(v) for k, v in self.summary},
                'per_trial': [{'trial': n, **{f.name: getattr(c, f.name)
                                              for f in fields(RampCharacteristics)}}
                              for n, c in self.characteristics]},
            'structures': {r.name: r.to_json() for r in self.structures},
            'kept': {'structure': kept.name, 'iteration': kept.best.iteration,
                     'validation_trials': list(kept.best.validation_trials),
                     'best_fit_percent': list(kept.best.best_fit_percent),
                     'mean_percent': kept.best.mean_percent,
                     'sd_percent': kept.best.sd_percent,
                     'held_out_mean_percent': mean, 'held_out_sd_percent': sd,
                     'parameters': self.kept_model.to_subject_values()},
            'paper_best_fit_percent': dict(PAPER_BEST_FIT_PERCENT),
        }


def _select(results: Sequence[StructureResult], keep: Optional[str]) -> str:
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
             n_validation: Optional[int] = None, keep: Optional[str] = None
             ) -> IdentificationReport:
    """
    Fit every structure on the same seeded splits and score it on held-out trials.

    :param trials: from :func:`find_trials`; only usable trials enter the fit.
    :param seed: seed of the random splits.
    :param structures: names from wrist_fes.core.structures.ALL_STRUCTURES.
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


def _default_gains(model: WienerModel, pw_mid_us: float) -> Dict[str, float]:
    """
    Return the paper-model default gains rescaled to this model's small-signal gain.

    The gain from u to x is the DC gain times the input polynomial's slope at the
    middle of the response range (1 for a plain Wiener model); the defaults keep
    the paper model's loop gain. ``wrist-fes tune`` replaces them.
    """
    paper = paper_subject('S1')
    slope = 0.5 * (float(model.input_map(pw_mid_us + 1.0))
                   - float(model.input_map(pw_mid_us - 1.0)))
    gain = model.linear.dc_gain * max(slope, 1e-3)
    scale = WienerModel.paper('S1').linear.dc_gain / gain
    return {'control.kp': min(paper['control.kp'] * scale, 1e3),
            'control.ki': min(paper['control.ki'] * scale, 1e4),
            'control.kd': min(paper['control.kd'] * scale, 1e3),
            'control.n': paper['control.n']}


def subject_values(report: IdentificationReport, subject_id: str,
                   base: Optional[Mapping[str, Any]] = None) -> Dict[str, Any]:
    """
    Return validated flat subject values from the identification.

    Model keys from the kept model; ``stimulation.pw_max_us`` = mean measured
    pw_sat (never above 350 us); ``safety.angle_max_deg`` = mean max flexion +
    5 deg (capped at 90 deg); control gains = defaults scaled to the model's DC
    gain (``wrist-fes tune`` replaces them). Other keys come from ``base`` (e.g.
    the previous subject file) or the schema defaults.

    :raises ConfigError: if the result does not pass the subject schema.
    """
    model = report.kept_model
    summary = report.summary_dict
    values: Dict[str, Any] = {k: v for k, v in paper_subject('S1').items()
                              if not k.startswith(('model.', 'control.kp', 'control.ki',
                                                   'control.kd', 'control.n'))}
    if base:
        values.update({k: v for k, v in base.items() if not k.startswith('model.')})
    values.update(model.to_subject_values())
    values.update(_default_gains(model, 0.5 * (summary['pw_thresh_us'][0]
                                               + summary['pw_sat_us'][0])))
    values['subject.id'] = subject_id
    values['stimulation.pw_max_us'] = float(min(max(summary['pw_sat_us'][0], 1.0),
                                                PW_HARD_MAX_US))
    values['safety.angle_max_deg'] = float(min(max(summary['max_flexion_deg'][0]
                                                   + ANGLE_MARGIN_DEG, 5.0), ANGLE_CAP_DEG))
    return validate(values, 'identified subject')


def subject_report(report: IdentificationReport) -> Dict[str, Any]:
    """Return the flat fit report for the subject file's ``fit:`` section (units in names)."""
    kept = report.kept_result
    out: Dict[str, Any] = {
        'structure': kept.name, 'iteration': kept.best.iteration, 'seed': report.seed,
        'trials': list(report.trials),
        'excluded_trials': [f'{n} ({r})' for n, r in report.excluded],
        'validation_trials': list(kept.best.validation_trials),
        'best_fit_percent': [round(p, 3) for p in kept.best.best_fit_percent],
        'best_fit_mean_sd_percent': [round(kept.best.mean_percent, 3),
                                     round(kept.best.sd_percent, 3)],
    }
    for name, (mean, sd) in report.summary:
        out[f'{name}_mean_sd'] = [round(mean, 4), round(sd, 4)]
    for result in report.structures:
        mean, sd = result.held_out
        out[f'held_out_{result.name}_mean_sd_percent'] = [round(mean, 3), round(sd, 3)]
    return out
