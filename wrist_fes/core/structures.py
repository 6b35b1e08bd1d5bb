# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Model structures fitted to ramp trials, the paper's and richer ones.

Every Wiener-type structure is fitted by output-error least squares
(``scipy.optimize.least_squares`` on the free-run simulated angle of every
identification trial, each simulated from rest). Inside the fit the linear
block has unit DC gain, so the sigmoid's centre ``c`` and width ``w`` are in
us of the static curve and all parameters are of similar size; the result is
converted to the paper's convention (B = 1, Eq. 1-2) by :func:`to_model`.

Structures (the first four are controller-usable, see wrist_fes.core.subject):

- ``wiener1``: the paper's first-order linear block (nk = 1) and sigmoid.
- ``wiener1_delay``: the same with a pure delay of ``d`` extra samples (grid).
- ``wiener2_delay``: second-order linear block (two real poles, one zero) + delay.
- ``hammerstein_wiener``: monotone cubic input polynomial, first-order block
  with delay, sigmoid.
- ``narx``: an outside baseline, a polynomial NARX model (degree 2) selected
  by FROLS in SysIdentPy and scored in free-run simulation (comparison only).
"""

from dataclasses import dataclass
import math
from typing import Callable, Dict, List, Sequence, Tuple

import numpy as np
from scipy import optimize, signal
from scipy.special import expit

from wrist_fes.core.errors import IdentificationError
from wrist_fes.core.wiener import INPUT_SCALE_US, LinearBlock, Sigmoid, WienerModel

SAMPLE_TIME_S = 0.02  # one stimulation pulse at 50 Hz
DELAY_GRID = (0, 1, 2, 3, 4, 5, 6, 8, 10)  # extra pure delay tried (samples)
WIENER_STRUCTURES = ('wiener1', 'wiener1_delay', 'wiener2_delay', 'hammerstein_wiener')
ALL_STRUCTURES = WIENER_STRUCTURES + ('narx',)
_MAX_NFEV = 200
_MAX_NFEV_DELAY = 40  # per delay candidate (warm-started)


@dataclass(frozen=True)
class FitData:
    """
    Trials stacked for the fit: pulse width (us) and angle above rest (deg).

    Arrays are (n_trials, max_len), zero-padded at the end; ``mask`` marks real
    samples. Padding comes after each trial, so it never affects its simulation.
    """

    u_us: np.ndarray
    y_rel_deg: np.ndarray
    mask: np.ndarray

    @classmethod
    def stack(cls, inputs: Sequence[np.ndarray], outputs: Sequence[np.ndarray]) -> 'FitData':
        """
        Stack per-trial pulse widths (us) and angles above rest (deg).

        :raises IdentificationError: if there is no trial or lengths differ.
        """
        if not inputs or len(inputs) != len(outputs):
            raise IdentificationError(f'need at least one trial with input and output, got '
                                      f'{len(inputs)} inputs and {len(outputs)} outputs')
        length = max(len(u) for u in inputs)
        u_all = np.zeros((len(inputs), length))
        y_all = np.zeros((len(inputs), length))
        mask = np.zeros((len(inputs), length), dtype=bool)
        for i, (u, y) in enumerate(zip(inputs, outputs)):
            if len(u) != len(y):
                raise IdentificationError(f'trial {i}: {len(u)} pulse widths but {len(y)} angles')
            u_all[i, :len(u)] = u
            y_all[i, :len(y)] = y
            mask[i, :len(u)] = True
        return cls(u_us=u_all, y_rel_deg=y_all, mask=mask)

    @property
    def n_trials(self) -> int:
        """Return the number of stacked trials."""
        return int(self.u_us.shape[0])


@dataclass(frozen=True)
class InitialGuess:
    """
    Starting point of the fit, from the ramp characteristics (Table 1).

    ``a_deg``: ceiling above rest (deg); ``centre_us`` / ``width_us``: the static
    curve's half-way pulse width and sigmoid width (us); ``tau_s``: time constant (s).
    """

    a_deg: float
    centre_us: float
    width_us: float
    tau_s: float


def _pole(log_tau: float) -> float:
    return math.exp(-SAMPLE_TIME_S / math.exp(log_tau))


def _bernstein_gain(beta1: float, frac: float) -> Tuple[float, float, float]:
    """Return (c1, c2, c3) of v/350 = c1 s + c2 s^2 + c3 s^3 from Bernstein coefficients."""
    beta2 = beta1 + (1.0 - beta1) * frac
    return (3.0 * beta1, -6.0 * beta1 + 3.0 * beta2, 3.0 * beta1 - 3.0 * beta2 + 1.0)


@dataclass(frozen=True)
class Structure:
    """
    One Wiener-type structure: parameter vector <-> model, guess and bounds.

    Parameter vectors: (ln tau1 [, ln tau2, r] [, beta1, frac], a, c, w) with tau in
    s, r the zero's weight (B = r + (1 - r) z^-1), beta1 and frac the monotone
    Bernstein input-polynomial shape, a in deg, c and w in us.
    """

    name: str
    order: int = 1
    polynomial: bool = False
    delays: Tuple[int, ...] = (0,)

    @property
    def n_params(self) -> int:
        """Return the number of continuous parameters (plus one for a delay grid)."""
        return 4 + (2 if self.order == 2 else 0) + (2 if self.polynomial else 0) + \
            (1 if len(self.delays) > 1 else 0)

    def initial(self, guess: InitialGuess) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (theta0, lower, upper) for ``guess``."""
        lt = math.log(min(max(guess.tau_s, 0.05), 5.0))
        theta = [lt]
        low = [math.log(0.02)]
        high = [math.log(10.0)]
        if self.order == 2:
            theta += [math.log(min(max(0.15 * guess.tau_s, 0.03), 1.0)), 1.0]
            low += [math.log(0.005), -2.0]
            high += [math.log(3.0), 3.0]
        if self.polynomial:
            theta += [1.0 / 3.0, 0.5]
            low += [0.0, 0.0]
            high += [1.0, 1.0]
        theta += [guess.a_deg, guess.centre_us, guess.width_us]
        low += [1.0, 0.0, 1.0]
        high += [90.0, 1000.0, 400.0]
        theta_arr = np.clip(np.asarray(theta, dtype=float), low, high)
        return theta_arr, np.asarray(low, dtype=float), np.asarray(high, dtype=float)

    def _split(self, theta: np.ndarray) -> Tuple[np.ndarray, np.ndarray, Tuple[float, ...],
                                                 float, float, float]:
        """Return unit-DC numerator, denominator, input gain, a, c, w."""
        p1 = _pole(theta[0])
        i = 1
        if self.order == 2:
            p2 = _pole(theta[1])
            r = theta[2]
            i = 3
            k = (1.0 - p1) * (1.0 - p2)
            num = np.array([k * r, k * (1.0 - r)])
            den = np.array([1.0, -(p1 + p2), p1 * p2])
        else:
            num = np.array([1.0 - p1])
            den = np.array([1.0, -p1])
        gain: Tuple[float, ...] = (1.0,)
        if self.polynomial:
            gain = _bernstein_gain(theta[i], theta[i + 1])
            i += 2
        return num, den, gain, theta[i], theta[i + 1], theta[i + 2]

    def predict_rel(self, theta: np.ndarray, delay: int, u_us: np.ndarray) -> np.ndarray:
        """
        Return the simulated angle above the model's rest angle (deg), from rest.

        :param u_us: pulse widths (us), shape (n_trials, n_samples) or (n_samples,).
        """
        num, den, gain, a, c, w = self._split(theta)
        v = u_us
        if gain != (1.0,):
            s = u_us / INPUT_SCALE_US
            v = INPUT_SCALE_US * s * (gain[0] + s * (gain[1] + s * gain[2]))
        full_num = np.concatenate([np.zeros(1 + delay), num])
        z = signal.lfilter(full_num, den, v, axis=-1)
        return a * (expit((z - c) / w) - expit(-c / w))

    def to_model(self, theta: np.ndarray, delay: int) -> WienerModel:
        """Return the fitted model in the paper's convention (B(1) = 1, Eq. 1-2)."""
        num, den, gain, a, c, w = self._split(theta)
        scale = float(np.sum(num))  # B(1) = F(1) of the unit-DC block
        b = tuple(float(v) / scale for v in num)
        f = tuple(float(-v) for v in den[1:])
        x_per_z = 1.0 / scale  # with B(1) = 1, x = z / F(1)
        return WienerModel(linear=LinearBlock(b=b, f=f, delay_samples=delay),
                           sigmoid=Sigmoid(a_deg=float(a), b=float(w * x_per_z),
                                           x0=float(c * x_per_z)),
                           input_gain=gain, sample_time_s=SAMPLE_TIME_S, structure=self.name)


STRUCTURES: Dict[str, Structure] = {
    'wiener1': Structure('wiener1'),
    'wiener1_delay': Structure('wiener1_delay', delays=DELAY_GRID),
    'wiener2_delay': Structure('wiener2_delay', order=2, delays=DELAY_GRID),
    'hammerstein_wiener': Structure('hammerstein_wiener', polynomial=True, delays=DELAY_GRID),
}


def _residual_fn(structure: Structure, delay: int, data: FitData) -> Callable:
    mask = data.mask
    target = data.y_rel_deg[mask]

    def residual(theta: np.ndarray) -> np.ndarray:
        return structure.predict_rel(theta, delay, data.u_us)[mask] - target
    return residual


def _solve(structure: Structure, delay: int, data: FitData, theta0: np.ndarray,
           bounds: Tuple[np.ndarray, np.ndarray], max_nfev: int) -> optimize.OptimizeResult:
    theta0 = np.clip(theta0, bounds[0] + 1e-9, bounds[1] - 1e-9)
    return optimize.least_squares(_residual_fn(structure, delay, data), theta0, bounds=bounds,
                                  x_scale='jac', method='trf', max_nfev=max_nfev)


@dataclass(frozen=True)
class WienerFit:
    """A fitted Wiener-type structure: model, delay and identification cost."""

    model: WienerModel
    delay_samples: int
    cost: float
    n_evaluations: int


def fit_wiener(name: str, data: FitData, guess: InitialGuess) -> WienerFit:
    """
    Fit structure ``name`` by output-error least squares on ``data``.

    With a delay grid, the delay-free fit comes first; each delay candidate is then
    warm-started from the best fit so far, and the lowest cost wins.

    :raises IdentificationError: for an unknown structure name.
    """
    if name not in STRUCTURES:
        raise IdentificationError(f'structure {name!r} unknown: allowed '
                                  + ', '.join(ALL_STRUCTURES))
    structure = STRUCTURES[name]
    theta0, low, high = structure.initial(guess)
    best = _solve(structure, 0, data, theta0, (low, high), _MAX_NFEV)
    best_delay, evaluations = 0, best.nfev
    for delay in structure.delays:
        if delay == 0:
            continue
        result = _solve(structure, delay, data, best.x, (low, high), _MAX_NFEV_DELAY)
        evaluations += result.nfev
        if result.cost < best.cost:
            best, best_delay = result, delay
    if best_delay:
        best = _solve(structure, best_delay, data, best.x, (low, high), _MAX_NFEV)
        evaluations += best.nfev
    return WienerFit(model=structure.to_model(best.x, best_delay), delay_samples=best_delay,
                     cost=float(best.cost), n_evaluations=int(evaluations))


@dataclass(frozen=True)
class NarxModel:
    """
    A polynomial NARX model from SysIdentPy's FROLS (comparison baseline only).

    Simulated in free run from ``max_lag`` samples of rest (angle above rest, deg).
    ``terms`` are SysIdentPy's regressor codes, ``theta`` their coefficients.
    """

    estimator: object
    max_lag: int
    terms: Tuple[Tuple[int, ...], ...]
    theta: Tuple[float, ...]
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


def fit_narx(data: FitData, ylag: int = 2, xlag: int = 4, n_terms: int = 12) -> NarxModel:
    """
    Fit a polynomial (degree 2) NARX baseline with FROLS on the concatenated trials.

    The number of terms is fixed (no information-criterion loop) to bound the time.
    """
    from sysidentpy.basis_function import Polynomial
    from sysidentpy.model_structure_selection import FROLS
    from sysidentpy.parameter_estimation import LeastSquares

    u = np.concatenate([data.u_us[i, data.mask[i]] for i in range(data.n_trials)])
    y = np.concatenate([data.y_rel_deg[i, data.mask[i]] for i in range(data.n_trials)])
    model = FROLS(order_selection=False, n_terms=n_terms, ylag=ylag, xlag=xlag,
                  estimator=LeastSquares(), basis_function=Polynomial(degree=2),
                  model_type='NARMAX')
    model.fit(X=(u / INPUT_SCALE_US).reshape(-1, 1), y=y.reshape(-1, 1))
    terms = tuple(tuple(int(c) for c in row) for row in np.asarray(model.final_model))
    theta = tuple(float(v) for v in np.asarray(model.theta).ravel())
    return NarxModel(estimator=model, max_lag=int(model.max_lag), terms=terms, theta=theta)


def structure_names(names: Sequence[str]) -> List[str]:
    """
    Return ``names`` checked against :data:`ALL_STRUCTURES`.

    :raises IdentificationError: naming an unknown structure and the allowed ones.
    """
    for name in names:
        if name not in ALL_STRUCTURES:
            raise IdentificationError(f'structure {name!r} unknown: allowed '
                                      + ', '.join(ALL_STRUCTURES))
    if not names:
        raise IdentificationError('no structure to fit: allowed ' + ', '.join(ALL_STRUCTURES))
    return list(names)
