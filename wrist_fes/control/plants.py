# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The plants the tuner designs for: the identified model and surrogates of it.

Ramp identification pins down the static curve (to within the ramps'
hysteresis, fatigue and trial-to-trial variation) and the time scale, not the
step dynamics. So the gains are designed over a set of plants
(:class:`PlantVariant`), each stepped with plain floats by :class:`FastPlant`
(the closed loop runs hundreds of thousands of samples while tuning):

* ``structure='model'``: the identified model as it is (the same equations as
  :meth:`WienerModel.step`; the test suite checks it against
  :meth:`WienerModel.simulate`).
* ``'static_first'``: the model's static curve first, then its linear block
  normalised to DC gain 1 (a Hammerstein surrogate: a muscle answers a step at
  once, a Wiener model with a steep sigmoid only after its linear block charged).
* ``'dynamics'``: the static curve first, then only the variant's own dynamics
  (activation lag, limb second order, delay): the identified step dynamics
  (``dynamics.*`` subject keys) or a person from the prior range.

Every structure can add pure command delay (``extra_delay_samples``), an angle
gain (``gain_scale``), a first-order lag (``extra_lag_s``) and a unit-DC-gain
second-order limb stage (``natural_frequency_rad_s``, ``damping_ratio``).
"""

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace
import math
from typing import Any

import numpy as np
from scipy.linalg import expm

from wrist_fes.control.tracking import TrackingMetrics, trial_metrics
from wrist_fes.control.wiener_pid import WienerPid
from wrist_fes.errors import ConfigError
from wrist_fes.model.wiener import INPUT_SCALE_US, WienerModel

STRUCTURES = ('model', 'static_first', 'dynamics')
EMD_SAMPLES = 3  # electromechanical delay of stimulated muscle, ~60 ms at 50 Hz
THRESHOLD_SHIFT_US = 10.0  # ~2.5 sd of the per-burst threshold variation of a muscle
# The prior range of people (the virtual family spans it): delay 40-100 ms, limb natural
# frequency 5-10 rad/s, damping ratio 0.5-1.0. Without identified dynamics the gains must
# hold on its slow, under-damped, late corner too.
PRIOR_DELAY_S = (0.04, 0.10)
PRIOR_NATURAL_FREQUENCY_RAD_S = (5.0, 10.0)
PRIOR_DAMPING = (0.5, 1.0)
GRAPH_DELAY_S = 0.02  # transport and filter delay of the real-time graph beyond the muscle's


@dataclass(frozen=True)
class PlantVariant:
    """
    One plant the gains must handle (see the module docstring).

    :param structure: 'model', 'static_first' or 'dynamics'.
    :param extra_delay_samples: pure command delay (samples of the model's sample time).
    :param gain_scale: multiplies the angle the plant gives (a weaker or stronger muscle).
    :param extra_lag_s: a first-order lag on the angle (s; 0: none).
    :param time_scale: scales the linear block's time constants (0.5: twice as fast).
    :param natural_frequency_rad_s: limb second-order stage (rad/s; 0: none).
    :param damping_ratio: its damping ratio (-), > 0.
    :param pw_shift_us: the person's recruitment curve sits this much lower (us): a
        command u > 0 acts as u + shift (a lower threshold than identified: warm-up,
        per-burst variation); 0 us stays no stimulation.
    :param label: a short name for reports.
    """

    structure: str = 'model'
    extra_delay_samples: int = 0
    gain_scale: float = 1.0
    extra_lag_s: float = 0.0
    time_scale: float = 1.0
    natural_frequency_rad_s: float = 0.0
    damping_ratio: float = 1.0
    pw_shift_us: float = 0.0
    label: str = ''

    def __post_init__(self) -> None:
        """Check the structure name and every range."""
        if self.structure not in STRUCTURES:
            raise ConfigError(f'structure={self.structure!r} is unknown: allowed '
                              + ', '.join(STRUCTURES))
        if isinstance(self.extra_delay_samples, bool) or not isinstance(
                self.extra_delay_samples, int) or self.extra_delay_samples < 0:
            raise ConfigError(f'extra_delay_samples={self.extra_delay_samples!r} is out of '
                              'range: allowed an integer >= 0 samples')
        for name, low_ok in (('gain_scale', False), ('time_scale', False),
                             ('extra_lag_s', True), ('natural_frequency_rad_s', True),
                             ('damping_ratio', False)):
            value = getattr(self, name)
            if not (math.isfinite(value) and (value >= 0.0 if low_ok else value > 0.0)):
                raise ConfigError(f'{name}={value!r} is out of range: allowed '
                                  f'{">=" if low_ok else ">"} 0')
        if not (math.isfinite(self.pw_shift_us) and -100.0 <= self.pw_shift_us <= 100.0):
            raise ConfigError(f'pw_shift_us={self.pw_shift_us!r} is out of range: allowed '
                              '-100 to 100 us')

    def describe(self) -> str:
        """Return a one-line description (label, delay, lags, limb, gain)."""
        parts = [self.label or self.structure, f'+{self.extra_delay_samples} samples']
        if self.extra_lag_s > 0.0:
            parts.append(f'lag {self.extra_lag_s:.3f} s')
        if self.natural_frequency_rad_s > 0.0:
            parts.append(f'limb {self.natural_frequency_rad_s:g} rad/s, '
                         f'damping {self.damping_ratio:g}')
        if self.gain_scale != 1.0:
            parts.append(f'gain x{self.gain_scale:g}')
        if self.pw_shift_us:
            parts.append(f'threshold {-self.pw_shift_us:+g} us')
        return ', '.join(parts)


NOMINAL = (PlantVariant(label='model'),)


def _samples(seconds: float, sample_time_s: float) -> int:
    return max(0, int(round(seconds / sample_time_s)))


def robust_variants(model: WienerModel) -> tuple[PlantVariant, ...]:
    """
    Return the muscle-like surrogates of a ramp-identified model.

    The model's static curve first, then its time constant split into two equal
    lags (activation, then limb mechanics), after an electromechanical delay of 3
    samples (60 ms); the same with twice the delay (fatigue lengthens it; a
    real-time graph adds transport) and 15 % less gain (fatigue), and with twice
    the delay, 15 % more gain and the recruitment curve 10 us lower (a static curve
    identified too low, a threshold that dropped: a dead-zone offset close to the
    identified threshold then drives the wrist by itself).
    """
    tau_s = model.linear.time_constant_samples * model.sample_time_s
    muscle = PlantVariant('static_first', EMD_SAMPLES, 1.0, 0.5 * tau_s, 0.5, label='muscle')
    slow = replace(muscle, extra_delay_samples=2 * EMD_SAMPLES)
    return (muscle, replace(slow, gain_scale=0.85, label='late, weak'),
            replace(slow, gain_scale=1.15, pw_shift_us=THRESHOLD_SHIFT_US,
                    label='late, strong'))


def prior_variants(model: WienerModel) -> tuple[PlantVariant, ...]:
    """
    Return two corners of the prior range of people, for a model without identified dynamics.

    The static curve first, half the model's time constant as the activation lag,
    then an under-damped slow limb (5 rad/s, damping 0.5) after the longest delay
    (100 ms + 20 ms of graph), and a fast, damped limb (10 rad/s, damping 1.0)
    after the shortest (40 + 20 ms).
    """
    dt = model.sample_time_s
    tau_s = 0.5 * model.linear.time_constant_samples * dt
    late = _samples(PRIOR_DELAY_S[1] + GRAPH_DELAY_S, dt)
    early = _samples(PRIOR_DELAY_S[0] + GRAPH_DELAY_S, dt)
    return (PlantVariant('dynamics', late, 1.0, tau_s, 1.0, PRIOR_NATURAL_FREQUENCY_RAD_S[0],
                         PRIOR_DAMPING[0], label='prior slow'),
            PlantVariant('dynamics', early, 1.0, tau_s, 1.0, PRIOR_NATURAL_FREQUENCY_RAD_S[1],
                         PRIOR_DAMPING[1], label='prior fast'))


DYNAMICS_KEYS = ('dynamics.delay_s', 'dynamics.activation_tau_s',
                 'dynamics.natural_frequency_rad_s', 'dynamics.damping_ratio', 'dynamics.gain')


def identified_dynamics(values: Mapping[str, Any]) -> PlantVariant | None:
    """
    Return the plant of the identified step dynamics (``dynamics.*`` keys), or None.

    y = gain G(s) [S(u)], G(s) = exp(-delay s) / ((tau s + 1)(s^2 / wn^2 + 2 zeta s / wn + 1))
    with S the model's static curve; the delay is rounded to whole samples (0.02 s).
    """
    if any(values.get(key) is None for key in DYNAMICS_KEYS):
        return None
    dt = values.get('model.sample_time_s', 0.02)
    return PlantVariant('dynamics', _samples(values['dynamics.delay_s'], dt),
                        float(values['dynamics.gain']),
                        float(values['dynamics.activation_tau_s']), 1.0,
                        float(values['dynamics.natural_frequency_rad_s']),
                        float(values['dynamics.damping_ratio']), label='identified dynamics')


def dynamics_variants(nominal: PlantVariant, sample_time_s: float = 0.02
                      ) -> tuple[PlantVariant, ...]:
    """
    Return the uncertainty set around identified dynamics.

    Each of: delay +40 ms (the graph's transport and jitter, fatigue), natural
    frequency -15 % with damping -20 % (a slower, less damped limb), gain -15 % and
    +15 % with delay +20 ms; the estimate itself is the nominal.
    """
    plus = max(1, _samples(0.04, sample_time_s))
    half = max(1, _samples(0.02, sample_time_s))
    wn, zeta = nominal.natural_frequency_rad_s, nominal.damping_ratio
    return (replace(nominal, extra_delay_samples=nominal.extra_delay_samples + plus,
                    label='identified, late'),
            replace(nominal, natural_frequency_rad_s=0.85 * wn,
                    damping_ratio=max(0.05, 0.8 * zeta), label='identified, softer limb'),
            replace(nominal, extra_delay_samples=nominal.extra_delay_samples + half,
                    gain_scale=0.85 * nominal.gain_scale, label='identified, weak'),
            replace(nominal, extra_delay_samples=nominal.extra_delay_samples + half,
                    gain_scale=1.15 * nominal.gain_scale, label='identified, strong'))


def _scaled_poles(f: Sequence[float], time_scale: float) -> tuple[float, ...]:
    """Return F(z) coefficients (f1, f2, ...) with every pole p moved to p^(1 / time_scale)."""
    if time_scale == 1.0:
        return tuple(float(v) for v in f)
    poles = np.roots(np.concatenate([[1.0], -np.asarray(f, dtype=float)]))
    moved = [p ** (1.0 / time_scale) if p.imag == 0.0 and p.real >= 0.0 else
             abs(p) ** (1.0 / time_scale) * np.exp(1j * np.angle(p) / time_scale)
             for p in poles.astype(complex)]
    return tuple(float(v) for v in -np.real(np.poly(moved))[1:])


def _limb_matrices(wn: float, zeta: float, dt: float) -> tuple[tuple[float, ...], ...]:
    """
    Return the zero-order-hold discretisation of wn^2 / (s^2 + 2 zeta wn s + wn^2).

    State (position, velocity); ((a11, a12, a21, a22), (b1, b2)).
    """
    a = np.array([[0.0, 1.0], [-wn * wn, -2.0 * zeta * wn]])
    ad = expm(a * dt)
    bd = np.linalg.solve(a, (ad - np.eye(2)) @ np.array([0.0, wn * wn]))
    return (tuple(float(v) for v in ad.ravel()), tuple(float(v) for v in bd))


class FastPlant:
    """
    A :class:`PlantVariant` of the model, stepped with plain floats.

    :param model: the Wiener model (its static curve and linear block).
    :param variant: which plant (see :class:`PlantVariant`).
    """

    def __init__(self, model: WienerModel, variant: PlantVariant = PlantVariant()) -> None:
        """Start at rest (u = 0)."""
        lin = model.linear
        self._structure = variant.structure
        self._hammerstein = variant.structure != 'model'
        self._f = _scaled_poles(lin.f, variant.time_scale)
        # keep the DC gain of B/F when the poles move (time_scale); normalise it to 1 when
        # the static curve comes first
        dc_ratio = (1.0 - sum(self._f)) / (1.0 - sum(lin.f))
        self._b = tuple(b * dc_ratio / (lin.dc_gain if self._hammerstein else 1.0)
                        for b in lin.b)
        self._scale = variant.gain_scale
        self._dc = lin.dc_gain
        self._lag = 1 + lin.delay_samples
        self._identity = model.is_identity_input
        self._c = tuple(model.input_gain)
        sig = model.sigmoid
        self._a, self._sb, self._x0 = sig.a_deg, sig.b, sig.x0
        rest = self._angle(0.0) if self._hammerstein else 0.0  # x and input at u = 0
        self._rest = rest
        self._x = [rest] * len(self._f)
        self._v = [rest] * (self._lag + len(self._b) - 1)
        self._pending = [0.0] * variant.extra_delay_samples
        self._shift = variant.pw_shift_us
        self._lag_pole = (math.exp(-model.sample_time_s / variant.extra_lag_s)
                          if variant.extra_lag_s > 0.0 else 0.0)
        self._limb = None
        if variant.natural_frequency_rad_s > 0.0:
            self._limb = _limb_matrices(variant.natural_frequency_rad_s, variant.damping_ratio,
                                        model.sample_time_s)
        self._lagged = self._stage_input()
        self._pos, self._vel = self._lagged, 0.0
        self._y = self._output()

    def _input(self, u: float) -> float:
        if self._identity:
            return u
        s = u / INPUT_SCALE_US
        acc = 0.0
        for c in reversed(self._c):
            acc = acc * s + c
        return INPUT_SCALE_US * s * acc

    def _angle(self, x: float) -> float:
        z = (x - self._x0) / self._sb
        if z >= 0.0:
            return self._a / (1.0 + math.exp(-z))
        e = math.exp(z)
        return self._a * e / (1.0 + e)

    def _stage_input(self) -> float:
        """Return the angle the linear block gives (deg), before lag, limb and gain."""
        return self._x[0] if self._hammerstein else self._angle(self._x[0])

    def _output(self) -> float:
        return self._scale * (self._pos if self._limb is not None else self._lagged)

    def angle(self) -> float:
        """Return the current angle y[k] (deg)."""
        return self._y

    def step(self, u_us: float) -> float:
        """Apply u[k] (us, after any extra delay); return y[k + 1] (deg)."""
        if self._pending:
            self._pending.append(u_us)
            u_us = self._pending.pop(0)
        if self._shift and u_us > 0.0:
            u_us = max(0.0, u_us + self._shift)
        v = self._input(u_us)
        if self._hammerstein:
            v = self._angle(self._dc * v)
        if self._structure == 'dynamics':
            self._x[0] = v
        else:
            hist = self._v
            hist.insert(0, v)
            hist.pop()
            past = hist[self._lag - 1:]
            x_next = sum(f * x for f, x in zip(self._f, self._x)) + \
                sum(b * w for b, w in zip(self._b, past))
            self._x.insert(0, x_next)
            self._x.pop()
        pole = self._lag_pole
        self._lagged = pole * self._lagged + (1.0 - pole) * self._stage_input()
        if self._limb is not None:
            (a11, a12, a21, a22), (b1, b2) = self._limb
            w = self._lagged - self._rest
            p, q = self._pos - self._rest, self._vel
            self._pos = self._rest + a11 * p + a12 * q + b1 * w
            self._vel = a21 * p + a22 * q + b2 * w
        self._y = self._output()
        return self._y


@dataclass(frozen=True, eq=False)
class ClosedLoopRun:
    """A simulated step: times (s), true angle (deg) and pulse width (us) per sample."""

    t_s: np.ndarray = field(repr=False)
    reference_deg: float
    angle_deg: np.ndarray = field(repr=False)
    pw_us: np.ndarray = field(repr=False)

    def metrics(self) -> TrackingMetrics:
        """Return the tracking metrics of this step (measured on the true angle)."""
        return trial_metrics(self.t_s, self.reference_deg, self.angle_deg, step_time_s=0.0,
                             start_deg=float(self.angle_deg[0]))


def simulate_step(model: WienerModel, controller: WienerPid, reference_deg: float,
                  duration_s: float = 10.0, variant: PlantVariant = PlantVariant(),
                  noise_deg: np.ndarray | None = None) -> ClosedLoopRun:
    """
    Run a closed-loop step from rest at the model's sample time.

    At sample k the controller sees y[k] (+ noise[k]) and chooses u[k]; the plant
    (a :class:`PlantVariant` of the model) gives y[k + 1].

    :param model: the model the plant is built from.
    :param controller: a controller at rest (it is not reset here).
    :param reference_deg: the step's reference (deg).
    :param duration_s: trial length (s).
    :param variant: the plant variant (default: the model itself).
    :param noise_deg: measurement noise per sample (deg), length >= the sample count.
    """
    dt = model.sample_time_s
    n = int(round(duration_s / dt))
    if noise_deg is not None and len(noise_deg) < n:
        raise ConfigError(f'noise_deg holds {len(noise_deg)} samples: allowed >= {n}')
    plant = FastPlant(model, variant)
    y = plant.angle()
    angles = [y]
    pws = []
    for k in range(n):
        seen = y if noise_deg is None else y + float(noise_deg[k])
        u = controller.update(reference_deg, seen, dt).output_us
        pws.append(u)
        y = plant.step(u)
        angles.append(y)
    pws.append(pws[-1] if pws else 0.0)
    t = np.arange(n + 1) * dt
    return ClosedLoopRun(t, float(reference_deg), np.asarray(angles), np.asarray(pws))
