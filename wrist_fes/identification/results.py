# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Result objects of an identification: per iteration, per structure, the whole report (JSON)."""

from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from typing import Any, Union

import numpy as np

from wrist_fes.errors import IdentificationError
from wrist_fes.identification.characteristics import RampCharacteristics
from wrist_fes.model.narx import NarxModel
from wrist_fes.model.structures import WIENER_STRUCTURES
from wrist_fes.model.wiener import WienerModel
from wrist_fes.paper import KEPT_FIT

Model = Union[WienerModel, NarxModel]


def _mean_sd(values: Sequence[float]) -> tuple[float, float]:
    arr = np.asarray(values, dtype=float)
    return float(np.mean(arr)), float(np.std(arr, ddof=1)) if arr.size > 1 else 0.0


@dataclass(frozen=True)
class IterationResult:
    """One structure on one split: trials, % best fit per validation trial, model."""

    iteration: int
    identification_trials: tuple[str, ...]
    validation_trials: tuple[str, ...]
    best_fit_percent: tuple[float, ...]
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
    iterations: tuple[IterationResult, ...]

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
    def held_out(self) -> tuple[float, float]:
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
    trials: tuple[str, ...]
    excluded: tuple[tuple[str, str], ...]
    characteristics: tuple[tuple[str, RampCharacteristics], ...]
    summary: tuple[tuple[str, tuple[float, float]], ...]
    structures: tuple[StructureResult, ...]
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
        model = self.kept_result.model
        assert isinstance(model, WienerModel), 'only Wiener structures can be kept'
        return model

    @property
    def summary_dict(self) -> dict[str, tuple[float, float]]:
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
            'paper_best_fit_percent': dict(KEPT_FIT),
        }
