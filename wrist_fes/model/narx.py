# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The NARX baseline of the identification (polynomial NARX by FROLS, through ``sysidentpy``).

``sysidentpy`` is an optional extra (``pip install wrist_fes[narx]``): without it
:func:`narx_available` is false and the identification skips this structure.
"""

from collections.abc import Sequence
from dataclasses import dataclass
import importlib.util
import math
from typing import Any

import numpy as np

from wrist_fes.errors import IdentificationError
from wrist_fes.model.structures import FitData
from wrist_fes.model.wiener import INPUT_SCALE_US


NARX_LAGS = (2, 2)  # (output lag, input lag) of the NARX baseline (samples)
NARX_TERM_COUNTS = (3, 4, 5, 6, 8)  # candidate numbers of FROLS terms


@dataclass(frozen=True)
class NarxModel:
    """
    A polynomial NARX model from SysIdentPy's FROLS (comparison baseline only).

    Simulated in free run from ``max_lag`` samples of rest (angle above rest, deg).
    ``terms`` are SysIdentPy's regressor codes, ``theta`` their coefficients.
    """

    estimator: Any  # a fitted sysidentpy FROLS model
    max_lag: int
    terms: tuple[tuple[int, ...], ...]
    theta: tuple[float, ...]
    structure: str = 'narx'

    def simulate_rel(self, u_us: np.ndarray) -> np.ndarray:
        """Return the free-run simulated angle above rest (deg), from rest."""
        u = np.asarray(u_us, dtype=float).reshape(-1, 1) / INPUT_SCALE_US
        y0 = np.zeros((len(u), 1))
        with np.errstate(all='ignore'):
            y = self.estimator.predict(X=u, y=y0)
        y = np.asarray(y, dtype=float).ravel()[:len(u)]
        return np.clip(np.nan_to_num(y, nan=0.0, posinf=180.0, neginf=-180.0), -180.0, 180.0)

    def describe(self) -> dict:
        """Return a JSON-ready description (regressor codes and coefficients)."""
        return {'structure': 'narx', 'max_lag': self.max_lag,
                'terms': [list(t) for t in self.terms], 'theta': list(self.theta)}


def narx_available() -> bool:
    """Return True if the optional ``sysidentpy`` (extra ``narx``) is importable."""
    return importlib.util.find_spec('sysidentpy') is not None


def _narx_candidate(u: np.ndarray, y: np.ndarray, n_terms: int) -> object:
    try:
        from sysidentpy.basis_function import Polynomial
        from sysidentpy.model_structure_selection import FROLS
        from sysidentpy.parameter_estimation import LeastSquares
    except ImportError as err:
        raise IdentificationError(
            f'structure narx needs the optional extra narx (sysidentpy): {err}; install it '
            "with pip install 'wrist_fes[narx]' or fit the Wiener structures only") from err

    model = FROLS(order_selection=False, n_terms=n_terms, ylag=NARX_LAGS[0],
                  xlag=NARX_LAGS[1], estimator=LeastSquares(),
                  basis_function=Polynomial(degree=2), model_type='NARMAX')
    model.fit(X=(u / INPUT_SCALE_US).reshape(-1, 1), y=y.reshape(-1, 1))
    return model


def _wrap_narx(estimator: Any) -> NarxModel:
    terms = tuple(tuple(int(c) for c in row) for row in np.asarray(estimator.final_model))
    theta = tuple(float(v) for v in np.asarray(estimator.theta).ravel())
    return NarxModel(estimator=estimator, max_lag=int(estimator.max_lag), terms=terms,
                     theta=theta)


def fit_narx(data: FitData, term_counts: Sequence[int] = NARX_TERM_COUNTS) -> NarxModel:
    """
    Fit the polynomial NARX baseline (degree 2, lags y 2 / u 2) with SysIdentPy's FROLS.

    FROLS estimates one-step-ahead on the concatenated identification trials;
    the number of terms is chosen from ``term_counts`` by the free-run % best
    fit on (up to) the first two identification trials, so the choice uses no
    validation data and the time stays bounded.
    """
    u = np.concatenate([data.u_us[i, data.mask[i]] for i in range(data.n_trials)])
    y = np.concatenate([data.y_rel_deg[i, data.mask[i]] for i in range(data.n_trials)])
    check = [(data.u_us[i, data.mask[i]], data.y_rel_deg[i, data.mask[i]])
             for i in range(min(2, data.n_trials))]
    best, best_score = None, -math.inf
    for n_terms in term_counts:
        model = _wrap_narx(_narx_candidate(u, y, n_terms))
        score = sum(_nrmse_fit(yc, model.simulate_rel(uc)) for uc, yc in check)
        if best is None or score > best_score:
            best, best_score = model, score
    assert best is not None
    return best


def _nrmse_fit(y: np.ndarray, y_hat: np.ndarray) -> float:
    spread = float(np.linalg.norm(y - np.mean(y)))
    return 100.0 * (1.0 - float(np.linalg.norm(y - y_hat)) / spread) if spread else -math.inf
