# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The Wiener model of the stimulated wrist (paper Eq. 1-2): linear block, then sigmoid.

Input ``u`` is the pulse width (us), one value per stimulation pulse (50 Hz,
``sample_time_s`` = 0.02 s). An optional static input polynomial (Hammerstein
part, identity by default) maps ``u`` to ``v`` (us-like units). The linear
block B(z)/F(z) (Eq. 1), with the paper's MATLAB ``idnlhw`` convention
(nk = 1 plus ``delay_samples`` extra samples of pure delay), is::

    x[k] = f1 x[k-1] + f2 x[k-2] + ... + b0 v[k-1-nk] + b1 v[k-2-nk] + ...

and the output nonlinearity (Eq. 2) gives the flexion angle in deg::

    y = a / (1 + exp(-(x - x0) / b))

``x`` is in "linear-block units" (the units of ``b`` and ``x0``). The paper's
S1 model (Table 2) has B = 1, f1 = 0.9837, so the DC gain is 1/(1 - f1) ~ 61.
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from functools import cached_property
import math
from numbers import Real
from typing import Any, Union

import numpy as np
from scipy import signal
from scipy.special import expit

from wrist_fes.errors import ModelError
from wrist_fes.hardware import PW_HARD_MAX_US
from wrist_fes.storage.subject import paper_subject, STRUCTURES, Subject

INPUT_SCALE_US = PW_HARD_MAX_US  # the Hammerstein polynomial acts on u / 350
_INVERSE_GRID = 3501  # points of the numeric inverse of the input polynomial (0.1 us)

ArrayLike = Union[float, Sequence[float], np.ndarray]


def _finite_tuple(name: str, values: Sequence[float]) -> tuple[float, ...]:
    try:
        out = tuple(float(v) for v in values)
    except (TypeError, ValueError) as err:
        raise ModelError(f'{name}={values!r} must be a sequence of numbers') from err
    if not out:
        raise ModelError(f'{name}={values!r} must hold at least one coefficient')
    if not all(math.isfinite(v) for v in out):
        raise ModelError(f'{name}={out!r} must be finite')
    return out


def _as_input(u: ArrayLike, name: str = 'u_us') -> np.ndarray:
    arr = np.asarray(u, dtype=float)
    if arr.ndim != 1:
        raise ModelError(f'{name} must be a 1-D sequence, got shape {arr.shape}')
    if not np.all(np.isfinite(arr)):
        bad = arr[~np.isfinite(arr)][0]
        raise ModelError(f'{name} holds a non-finite value {bad!r}: allowed finite us')
    return arr


@dataclass(frozen=True)
class Sigmoid:
    """
    The output nonlinearity of Eq. 2: ``y = a / (1 + exp(-(x - x0) / b))``.

    ``a_deg`` is the ceiling (deg, > 0); ``b`` the scale and ``x0`` the centre,
    both in linear-block units (``b`` > 0).
    """

    a_deg: float
    b: float
    x0: float

    def __post_init__(self) -> None:
        """Check a > 0, b > 0 and finiteness."""
        for name in ('a_deg', 'b', 'x0'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, Real) \
                    or not math.isfinite(value):
                raise ModelError(f'sigmoid {name}={value!r} must be a finite number')
            object.__setattr__(self, name, float(value))
        if self.a_deg <= 0.0:
            raise ModelError(f'sigmoid a_deg={self.a_deg!r} must be > 0 deg')
        if self.b <= 0.0:
            raise ModelError(f'sigmoid b={self.b!r} must be > 0 (linear-block units)')

    def __call__(self, x: ArrayLike) -> float | np.ndarray:
        """Return the angle y (deg) for linear-block output ``x`` (Eq. 2)."""
        y = self.a_deg * expit((np.asarray(x, dtype=float) - self.x0) / self.b)
        return float(y) if np.ndim(y) == 0 else y

    def derivative(self, x: ArrayLike) -> float | np.ndarray:
        """Return dy/dx (deg per linear-block unit) at ``x``: (a / b) s (1 - s)."""
        s = expit((np.asarray(x, dtype=float) - self.x0) / self.b)
        d = self.a_deg / self.b * s * (1.0 - s)
        return float(d) if np.ndim(d) == 0 else d

    def inverse(self, y_deg: ArrayLike, margin_deg: float = 0.05) -> float | np.ndarray:
        """
        Return x such that sigmoid(x) = y, always finite.

        The measured angle can be <= 0 deg (rest, noise, extension) or at or above
        the ceiling ``a``; the inverse of Eq. 2 is infinite there. ``y`` is therefore
        clamped into [margin, a - margin] first:
        ``x = x0 + b ln(y / (a - y))``.

        :param y_deg: angle (deg), float or array.
        :param margin_deg: clamp margin (deg), in (0, a / 2).
        :returns: x in linear-block units (float for a float input).
        :raises ModelError: if ``margin_deg`` is outside (0, a / 2) or y is NaN.
        """
        if not 0.0 < margin_deg < self.a_deg / 2.0:
            raise ModelError(f'margin_deg={margin_deg!r} is out of range: allowed '
                             f'0 < margin < a/2 = {self.a_deg / 2.0:g} deg')
        y = np.asarray(y_deg, dtype=float)
        if np.any(np.isnan(y)):
            raise ModelError('sigmoid inverse of NaN angle: allowed finite deg')
        y = np.clip(y, margin_deg, self.a_deg - margin_deg)
        x = self.x0 + self.b * np.log(y / (self.a_deg - y))
        return float(x) if np.ndim(x) == 0 else x


@dataclass(frozen=True)
class LinearState:
    """
    State of a :class:`LinearBlock` at sample k for step-by-step simulation.

    ``x_hist`` = (x[k], x[k-1], ...) (len(f) values); ``u_hist`` =
    (u[k-1], u[k-2], ...) (1 + delay + len(b) - 1 values, us-like units).
    """

    x_hist: tuple[float, ...]
    u_hist: tuple[float, ...]

    @property
    def x(self) -> float:
        """Return the current linear-block output x[k]."""
        return self.x_hist[0]


@dataclass(frozen=True)
class LinearBlock:
    """
    The linear block B(z)/F(z) of Eq. 1 with nk = 1 + ``delay_samples``.

    ``x[k] = sum_i f_i x[k-i] + sum_j b_j u[k-1-delay-j]``: ``f`` = (f1, f2, ...)
    of F(z) = 1 - f1 z^-1 - f2 z^-2 ..., ``b`` = (b0, b1, ...).
    """

    b: tuple[float, ...]
    f: tuple[float, ...]
    delay_samples: int = 0

    def __post_init__(self) -> None:
        """Normalise to tuples; check delay range and pole stability."""
        object.__setattr__(self, 'b', _finite_tuple('linear_b', self.b))
        object.__setattr__(self, 'f', _finite_tuple('linear_f', self.f))
        if isinstance(self.delay_samples, bool) or not isinstance(
                self.delay_samples, (int, np.integer)) or not 0 <= self.delay_samples <= 20:
            raise ModelError(f'delay_samples={self.delay_samples!r} is out of range: '
                             'allowed integer 0 to 20 samples')
        object.__setattr__(self, 'delay_samples', int(self.delay_samples))
        radius = self.pole_radius
        if radius >= 1.0:
            raise ModelError(f'linear_f={self.f!r} is unstable: largest pole |z|={radius:.6g}, '
                             'allowed |z| < 1')

    @property
    def pole_radius(self) -> float:
        """Return the largest pole magnitude of 1/F(z) (< 1 for a stable block)."""
        return float(np.max(np.abs(np.roots(self.denominator))))

    @property
    def numerator(self) -> np.ndarray:
        """B(z) z^-(1+delay) as lfilter coefficients in powers of z^-1."""
        return np.concatenate([np.zeros(1 + self.delay_samples), np.asarray(self.b)])

    @property
    def denominator(self) -> np.ndarray:
        """F(z) = [1, -f1, -f2, ...] as lfilter coefficients in powers of z^-1."""
        return np.concatenate([[1.0], -np.asarray(self.f)])

    @property
    def dc_gain(self) -> float:
        """Steady-state gain B(1)/F(1) = sum(b) / (1 - sum(f)) (x per input unit)."""
        return sum(self.b) / (1.0 - sum(self.f))

    @property
    def time_constant_samples(self) -> float:
        """Time constant of the slowest pole, -1/ln|z| (samples; 0 for a pole at 0)."""
        radius = self.pole_radius
        return 0.0 if radius <= 0.0 else -1.0 / math.log(radius)

    def _rest_input(self, x_init: float) -> float:
        gain = self.dc_gain
        if x_init == 0.0:
            return 0.0
        if gain == 0.0:
            raise ModelError(f'x_init={x_init!r} cannot be a rest state of a block with DC '
                             'gain 0: allowed x_init = 0')
        return x_init / gain

    def initial_state(self, x_init: float = 0.0) -> LinearState:
        """
        Return the rest state at x = ``x_init`` (past inputs held at x_init / dc_gain).

        :param x_init: rest value of x (linear-block units); 0 for rest at u = 0.
        """
        u_rest = self._rest_input(x_init)
        n_u = 1 + self.delay_samples + len(self.b) - 1
        return LinearState(x_hist=(float(x_init),) * len(self.f),
                           u_hist=(u_rest,) * n_u)

    def simulate(self, u: ArrayLike, x_init: float = 0.0) -> np.ndarray:
        """
        Return x (same length as ``u``) from rest at ``x_init`` (scipy lfilter).

        x[0] = x_init; x[k] depends on u[0 .. k-1-delay]. Before k = 0 the block
        rests at x_init with the input held at x_init / dc_gain.

        :param u: input per sample (us, or the input polynomial's output).
        :param x_init: rest value of x (linear-block units).
        :raises ModelError: if ``u`` is not a finite 1-D sequence.
        """
        arr = _as_input(u, 'u')
        num, den = self.numerator, self.denominator
        if x_init == 0.0:
            return signal.lfilter(num, den, arr)
        u_rest = self._rest_input(x_init)
        zi = signal.lfiltic(num, den, [x_init] * len(self.f), [u_rest] * (len(num) - 1))
        x, _ = signal.lfilter(num, den, arr, zi=zi)
        return x

    def step(self, state: LinearState, u: float) -> tuple[LinearState, float]:
        """
        Apply input ``u`` at sample k; return the state at k+1 and x[k+1].

        Closed loop: read y[k] = sigmoid(state.x), choose u[k], then step.

        :param state: the state at sample k (from :meth:`initial_state` or a step).
        :param u: input at sample k (us-like units), finite.
        :raises ModelError: if ``u`` is not finite.
        """
        if not math.isfinite(u):
            raise ModelError(f'u={u!r} must be finite (us)')
        u_hist = (float(u),) + state.u_hist[:-1]
        lag = 1 + self.delay_samples
        past_u = u_hist[lag - 1:lag - 1 + len(self.b)]
        x_next = sum(fi * xi for fi, xi in zip(self.f, state.x_hist)) + \
            sum(bj * uj for bj, uj in zip(self.b, past_u))
        x_hist = (x_next,) + state.x_hist[:-1]
        return LinearState(x_hist=x_hist, u_hist=u_hist), x_next


@dataclass(frozen=True)
class WienerModel:
    """
    Input polynomial (identity by default), linear block and sigmoid: u (us) -> y (deg).

    ``input_gain`` = (c1, c2, ...) gives v = 350 sum_i c_i (u/350)^i (Hammerstein
    part; (1.0,) is the identity v = u). It must be non-decreasing on
    [0, 350] us, and the DC gain must be positive, so the static curve is monotone
    and :meth:`static_inverse` exists.
    """

    linear: LinearBlock
    sigmoid: Sigmoid
    input_gain: tuple[float, ...] = (1.0,)
    sample_time_s: float = 0.02
    structure: str = 'wiener1'

    def __post_init__(self) -> None:
        """Check structure, sample time, DC gain sign and input-polynomial monotonicity."""
        object.__setattr__(self, 'input_gain', _finite_tuple('input_gain', self.input_gain))
        if self.structure not in STRUCTURES:
            raise ModelError(f'structure={self.structure!r} is unknown: allowed '
                             + ', '.join(STRUCTURES))
        if isinstance(self.sample_time_s, bool) or not isinstance(self.sample_time_s, Real) \
                or not 0.0 < self.sample_time_s <= 1.0:
            raise ModelError(f'sample_time_s={self.sample_time_s!r} is out of range: '
                             'allowed 0 < T <= 1 s')
        if not self.linear.dc_gain > 0.0:
            raise ModelError(f'linear DC gain={self.linear.dc_gain!r} must be > 0 '
                             '(more pulse width, more flexion)')
        grid = self._grid_v
        if np.any(np.diff(grid) < -1e-9 * PW_HARD_MAX_US):
            raise ModelError(f'input_gain={self.input_gain!r} is not non-decreasing on '
                             '0 to 350 us: allowed monotone input polynomials')

    @cached_property
    def _grid_u(self) -> np.ndarray:
        return np.linspace(0.0, PW_HARD_MAX_US, _INVERSE_GRID)

    @cached_property
    def _grid_v(self) -> np.ndarray:
        return np.asarray(self.input_map(self._grid_u), dtype=float)

    @property
    def is_identity_input(self) -> bool:
        """Return True if the input polynomial is the identity (a plain Wiener model)."""
        return self.input_gain == (1.0,)

    def input_map(self, u_us: ArrayLike) -> float | np.ndarray:
        """Return v = 350 sum_i c_i (u/350)^i (us-like units); identity for (1.0,)."""
        u = np.asarray(u_us, dtype=float)
        if self.is_identity_input:
            v = u
        else:
            s = u / INPUT_SCALE_US
            v = INPUT_SCALE_US * s * np.polyval(list(reversed(self.input_gain)), s)
        return float(v) if np.ndim(v) == 0 else v

    def simulate_linear(self, u_us: ArrayLike) -> np.ndarray:
        """Return the linear-block output x (linear-block units) from rest."""
        return self.linear.simulate(self.input_map(_as_input(u_us)))

    def simulate(self, u_us: ArrayLike) -> np.ndarray:
        """
        Return the angle y (deg) from rest for pulse widths ``u_us`` (one per sample).

        :raises ModelError: if ``u_us`` is not a finite 1-D sequence.
        """
        return np.asarray(self.sigmoid(self.simulate_linear(u_us)), dtype=float)

    @property
    def rest_angle_deg(self) -> float:
        """Return the model's angle at rest (u = 0): a / (1 + exp(x0 / b)) (deg)."""
        return float(self.sigmoid(0.0))

    def initial_state(self) -> LinearState:
        """Return the rest state (u = 0) for :meth:`step`."""
        return self.linear.initial_state(0.0)

    def step(self, state: LinearState, u_us: float) -> tuple[LinearState, float]:
        """Apply pulse width ``u_us`` at sample k; return the state and y[k+1] (deg)."""
        state, x = self.linear.step(state, float(self.input_map(float(u_us))))
        return state, float(self.sigmoid(x))

    def static_curve(self, u_us: ArrayLike) -> float | np.ndarray:
        """Return the steady-state angle (deg) for constant pulse width ``u_us``."""
        v = np.asarray(self.input_map(u_us), dtype=float)
        return self.sigmoid(self.linear.dc_gain * v)

    def static_inverse(self, y_deg: ArrayLike, margin_deg: float = 0.05) -> float | np.ndarray:
        """
        Return the constant pulse width (us) whose steady-state angle is ``y_deg``.

        The inverse of :meth:`static_curve` for feedforward: the sigmoid inverse
        (clamped, see :meth:`Sigmoid.inverse`), divided by the DC gain, through the
        inverse input polynomial, then clamped to [0, 350] us.
        """
        x = np.asarray(self.sigmoid.inverse(y_deg, margin_deg), dtype=float)
        v = x / self.linear.dc_gain
        if self.is_identity_input:
            u = v
        else:
            grid_v = np.maximum.accumulate(self._grid_v)
            u = np.interp(v, grid_v, self._grid_u)
        u = np.clip(u, 0.0, PW_HARD_MAX_US)
        return float(u) if np.ndim(u) == 0 else u

    def threshold_us(self, fraction: float = 0.05) -> float:
        """
        Return the model's recruitment threshold pulse width (us).

        That is the constant pulse width whose steady-state angle is the rest angle
        plus ``fraction`` of the span to the ceiling. With the default 5 % this is
        the model's analog of Table 1's pw_thresh (the pulse width where the ramp's
        angle first exceeds 5 %).

        :raises ModelError: unless 0 < fraction < 1.
        """
        if not (isinstance(fraction, float) and 0.0 < fraction < 1.0):
            raise ModelError(f'fraction={fraction!r} is out of range: allowed 0 < f < 1')
        rest = self.rest_angle_deg
        return float(self.static_inverse(rest + fraction * (self.sigmoid.a_deg - rest)))

    @classmethod
    def from_subject(cls, subject_or_values: Subject | Mapping[str, Any]) -> 'WienerModel':
        """
        Build the model from a :class:`Subject` or flat dotted ``model.*`` values.

        :raises ModelError: if a model key is missing or the model is invalid.
        """
        values = (subject_or_values.values if isinstance(subject_or_values, Subject)
                  else subject_or_values)
        try:
            linear = LinearBlock(b=tuple(values['model.linear_b']),
                                 f=tuple(values['model.linear_f']),
                                 delay_samples=values.get('model.delay_samples', 0))
            sigmoid = Sigmoid(values['model.sigmoid_a_deg'], values['model.sigmoid_b'],
                              values['model.sigmoid_x0'])
            return cls(linear=linear, sigmoid=sigmoid,
                       input_gain=tuple(values.get('model.input_gain') or (1.0,)),
                       sample_time_s=values.get('model.sample_time_s', 0.02),
                       structure=values.get('model.structure', 'wiener1'))
        except KeyError as err:
            raise ModelError(f'subject values lack model key {err.args[0]}') from err

    def to_subject_values(self) -> dict:
        """Return the ``model.*`` keys of the subject file."""
        return {
            'model.structure': self.structure,
            'model.sample_time_s': float(self.sample_time_s),
            'model.delay_samples': int(self.linear.delay_samples),
            'model.linear_b': [float(v) for v in self.linear.b],
            'model.linear_f': [float(v) for v in self.linear.f],
            'model.input_gain': [float(v) for v in self.input_gain],
            'model.sigmoid_a_deg': float(self.sigmoid.a_deg),
            'model.sigmoid_b': float(self.sigmoid.b),
            'model.sigmoid_x0': float(self.sigmoid.x0),
        }

    @classmethod
    def paper(cls, code: str) -> 'WienerModel':
        """Return the paper's identified model of subject ``code`` ('S1' or 'S2', Table 2)."""
        return cls.from_subject(paper_subject(code))
