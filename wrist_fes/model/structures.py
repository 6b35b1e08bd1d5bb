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

Structures (the first four are controller-usable, see wrist_fes.storage.subject):

- ``wiener1``: the paper's first-order linear block (nk = 1) and sigmoid.
- ``wiener1_delay``: the same with a pure delay of ``d`` extra samples (grid).
- ``wiener2_delay``: second-order linear block (two real poles, one zero) + delay.
- ``hammerstein_wiener``: monotone input polynomial (degree 5, Bernstein form),
  first-order block with delay, sigmoid.
- ``narx``: an outside baseline, a polynomial NARX model (degree 2) selected
  by FROLS in SysIdentPy and scored in free-run simulation (comparison only).
"""

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from functools import lru_cache
import math

import numpy as np
from numpy.typing import ArrayLike
from scipy import optimize, signal
from scipy.special import expit

from wrist_fes.errors import IdentificationError
from wrist_fes.hardware import CONTROL_PERIOD_S
from wrist_fes.model.wiener import INPUT_SCALE_US, LinearBlock, Sigmoid, WienerModel


SAMPLE_TIME_S = CONTROL_PERIOD_S  # one stimulation pulse at 50 Hz
DELAY_GRID = (0, 1, 2, 3, 4, 5, 6, 8, 10)  # extra pure delay tried (samples)
WIENER_STRUCTURES = ('wiener1', 'wiener1_delay', 'wiener2_delay', 'hammerstein_wiener')
ALL_STRUCTURES = WIENER_STRUCTURES + ('narx',)
POLY_DEGREE = 5  # degree of the Hammerstein input polynomial
SHAPE_WEIGHT_DEG = 10.0  # ridge weight of the input polynomial shape (deg)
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


@lru_cache(maxsize=8)
def _bernstein_matrix(degree: int) -> np.ndarray:
    """Return M with power coefficients c = beta @ M of a degree-n Bernstein polynomial."""
    m = np.zeros((degree + 1, degree + 1))
    for k in range(degree + 1):
        for j in range(k, degree + 1):
            m[k, j] = math.comb(degree, k) * math.comb(degree - k, j - k) * (-1) ** (j - k)
    return m


def bernstein_gain(fractions: ArrayLike) -> tuple[float, ...]:
    """
    Return the input polynomial (c1 .. cn on u/350) of a monotone Bernstein shape.

    Bernstein coefficients beta_0 = 0 <= beta_1 <= ... <= beta_n = 1 with
    beta_i = beta_(i-1) + (1 - beta_(i-1)) t_i, t_i in [0, 1] (``fractions``): the
    polynomial is non-decreasing on [0, 350] us and maps 350 us to 350.
    """
    beta = [0.0]
    for frac in np.asarray(fractions, dtype=float).ravel():
        beta.append(beta[-1] + (1.0 - beta[-1]) * float(frac))
    beta.append(1.0)
    coefs = np.asarray(beta) @ _bernstein_matrix(len(beta) - 1)
    return tuple(float(c) for c in coefs[1:])


def identity_fractions(degree: int) -> tuple[float, ...]:
    """Return the Bernstein fractions t_i of the identity polynomial (beta_k = k / n)."""
    return tuple(1.0 / (degree - i + 1) for i in range(1, degree))


@dataclass(frozen=True)
class Structure:
    """
    One Wiener-type structure: parameter vector <-> model, guess and bounds.

    Parameter vector: (ln tau1 [, ln tau2, r] [, t_1 .. t_(n-1)], a, c, w): tau in s
    (pole exp(-T/tau)), r the zero's weight (B ~ r + (1 - r) z^-1), t_i the
    Bernstein fractions of the monotone input polynomial of degree n, a in deg,
    c and w (sigmoid centre and width) in us of the static curve.
    """

    name: str
    order: int = 1
    degree: int = 0
    delays: tuple[int, ...] = (0,)

    @property
    def n_params(self) -> int:
        """Return the number of parameters (a delay grid counts as one)."""
        return 4 + (2 if self.order == 2 else 0) + max(0, self.degree - 1) + \
            (1 if len(self.delays) > 1 else 0)

    def initial(self, guess: InitialGuess) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Return (theta0, lower, upper) for ``guess`` (identity input polynomial)."""
        theta = [math.log(min(max(guess.tau_s, 0.05), 5.0))]
        low = [math.log(0.02)]
        high = [math.log(10.0)]
        if self.order == 2:
            theta += [math.log(min(max(0.1 * guess.tau_s, 0.01), 1.0)), 1.0]
            low += [math.log(0.005), -2.0]
            high += [math.log(3.0), 3.0]
        if self.degree > 1:
            theta += list(identity_fractions(self.degree))
            low += [0.0] * (self.degree - 1)
            high += [1.0] * (self.degree - 1)
        theta += [guess.a_deg, guess.centre_us, guess.width_us]
        low += [1.0, 0.0, 1.0]
        high += [90.0, 1000.0, 400.0]
        low_arr, high_arr = np.asarray(low), np.asarray(high)
        return np.clip(np.asarray(theta, dtype=float), low_arr, high_arr), low_arr, high_arr

    def from_first_order(self, theta1: np.ndarray, guess: InitialGuess) -> np.ndarray:
        """Return a start for this structure that reproduces a first-order fit theta1."""
        theta, _, _ = self.initial(InitialGuess(a_deg=theta1[1], centre_us=theta1[2],
                                                width_us=theta1[3],
                                                tau_s=math.exp(theta1[0])))
        return theta

    def shape_penalty(self, theta: np.ndarray) -> np.ndarray:
        """
        Return SHAPE_WEIGHT_DEG * (beta - beta_identity) for the interior Bernstein coefficients.

        The split of the static curve between the input polynomial and the sigmoid is
        not unique; this small ridge term picks the split nearest to a plain Wiener
        model, so the sigmoid (which the controller inverts) carries the shape.
        """
        i = 3 if self.order == 2 else 1
        beta, prev = [], 0.0
        for frac in theta[i:i + self.degree - 1]:
            prev = prev + (1.0 - prev) * frac
            beta.append(prev)
        identity = np.arange(1, self.degree) / self.degree
        return SHAPE_WEIGHT_DEG * (np.asarray(beta) - identity)

    def _split(self, theta: np.ndarray) -> tuple[np.ndarray, np.ndarray, tuple[float, ...],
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
        gain: tuple[float, ...] = (1.0,)
        if self.degree > 1:
            gain = bernstein_gain(theta[i:i + self.degree - 1])
            i += self.degree - 1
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
            v = INPUT_SCALE_US * s * np.polyval(gain[::-1], s)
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


STRUCTURES: dict[str, Structure] = {
    'wiener1': Structure('wiener1'),
    'wiener1_delay': Structure('wiener1_delay', delays=DELAY_GRID),
    'wiener2_delay': Structure('wiener2_delay', order=2, delays=DELAY_GRID),
    'hammerstein_wiener': Structure('hammerstein_wiener', degree=POLY_DEGREE, delays=DELAY_GRID),
}


def _residual_fn(structure: Structure, delay: int, data: FitData) -> Callable:
    mask = data.mask
    target = data.y_rel_deg[mask]

    def residual(theta: np.ndarray) -> np.ndarray:
        error = structure.predict_rel(theta, delay, data.u_us)[mask] - target
        if structure.degree > 1:
            return np.concatenate([error, structure.shape_penalty(theta)])
        return error
    return residual


def _solve(structure: Structure, delay: int, data: FitData, theta0: np.ndarray,
           bounds: tuple[np.ndarray, np.ndarray], max_nfev: int) -> optimize.OptimizeResult:
    theta0 = np.clip(theta0, bounds[0] + 1e-9, bounds[1] - 1e-9)
    return optimize.least_squares(_residual_fn(structure, delay, data), theta0, bounds=bounds,
                                  x_scale='jac', method='trf', tr_solver='lsmr', max_nfev=max_nfev)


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

    The paper's first-order fit (delay 0) comes first. With a delay grid, each
    delay is tried on the first-order structure, warm-started from the best so
    far; the richer structure is then fitted at the best delay, starting from
    the first-order solution (so it starts where the simpler model ended).

    :raises IdentificationError: for an unknown structure name.
    """
    if name not in STRUCTURES:
        raise IdentificationError(f'structure {name!r} unknown: allowed '
                                  + ', '.join(ALL_STRUCTURES))
    structure = STRUCTURES[name]
    first = STRUCTURES['wiener1']
    theta0, low, high = first.initial(guess)
    best = _solve(first, 0, data, theta0, (low, high), _MAX_NFEV)
    delay, evaluations = 0, best.nfev
    for candidate in structure.delays:
        if candidate == 0:
            continue
        result = _solve(first, candidate, data, best.x, (low, high), _MAX_NFEV_DELAY)
        evaluations += result.nfev
        if result.cost < best.cost:
            best, delay = result, candidate
    if structure.order != 1 or structure.degree > 1:
        start = structure.from_first_order(best.x, guess)
        _, low, high = structure.initial(guess)
        best = _solve(structure, delay, data, start, (low, high), _MAX_NFEV)
        evaluations += best.nfev
    return WienerFit(model=structure.to_model(best.x, delay), delay_samples=delay,
                     cost=float(best.cost), n_evaluations=int(evaluations))


def structure_names(names: Sequence[str]) -> list[str]:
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
