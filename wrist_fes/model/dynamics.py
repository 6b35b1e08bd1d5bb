# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The step dynamics of the stimulated wrist: delay, activation, second-order limb.

A continuous-time model of how the angle follows a change of pulse width, for the
excitation block's fit (:mod:`wrist_fes.identification.dynamics`) and for tuning.
From the pulse width u (us) to the angle above rest y (deg)::

    r(t) = gain * S(u(t - L))                      recruitment, at once (Hammerstein)
    da/dt = (r - a) / tau,  tau = tau_rise if r > a else tau_fall     activation
    y = H(s) a,  H(s) = 1 / (s^2 / wn^2 + 2 zeta s / wn + 1)           limb

with ``S`` the static curve of the ramp model (deg above rest), ``L`` the delay from
the command to the measured angle (s), ``tau_rise``/``tau_fall`` the activation time
constants (s; muscle activation rises more slowly than it falls), ``wn`` (rad/s) and
``zeta`` the limb's natural frequency and damping ratio, and ``gain`` the steps' static
gain relative to the ramps'. With ``tau_rise = tau_fall`` this is the linear
``gain * exp(-L s) / ((tau s + 1) H(s)^-1)`` behind ``S``.

The input is held for each sample (one pulse width per 20 ms period). Between two
changes of the input the activation relaxes exponentially towards its target, one
way, so it is computed exactly per segment; the limb is integrated exactly (zero-order
hold of the activation at the middle of each step) on a grid of ``sample_time /
substeps``; the delay shifts the segments, so the result is smooth in ``L``.
:meth:`LimbDynamics.plant` gives a :class:`~wrist_fes.model.wiener.WienerModel` at the
model's sample time for a tuner (linear: ``tau_rise``, the slower of the two). Never
imports the subject file: :meth:`from_values` reads flat dotted keys.
"""

from collections.abc import Mapping
from dataclasses import dataclass
import math
from typing import Any

import numpy as np
from scipy import signal

from wrist_fes.errors import ModelError
from wrist_fes.model.wiener import LinearBlock, WienerModel

# subject-file key -> (attribute, low, high, unit); the storage schema holds the same
KEYS: dict[str, tuple[str, float, float, str]] = {
    'dynamics.delay_s': ('delay_s', 0.0, 0.5, 's'),
    'dynamics.activation_tau_s': ('activation_tau_s', 0.005, 5.0, 's'),
    'dynamics.deactivation_tau_s': ('deactivation_tau_s', 0.005, 5.0, 's'),
    'dynamics.natural_frequency_rad_s': ('natural_frequency_rad_s', 0.5, 100.0, 'rad/s'),
    'dynamics.damping_ratio': ('damping_ratio', 0.05, 5.0, '-'),
    'dynamics.gain': ('gain', 0.2, 5.0, '-'),
}
SUBSTEPS = 10  # integration grid: sample time / 10 (2 ms at 50 Hz)


def _expm(m: np.ndarray) -> np.ndarray:
    """Return exp(m) by scaling and squaring with a 16-term Taylor series (small matrices)."""
    norm = float(np.max(np.sum(np.abs(m), axis=1)))
    squarings = max(0, int(math.ceil(math.log2(norm / 0.25)))) if norm > 0.25 else 0
    scaled = m / (2.0 ** squarings)
    term = np.eye(m.shape[0])
    out = term.copy()
    for k in range(1, 17):
        term = term @ scaled / k
        out = out + term
    for _ in range(squarings):
        out = out @ out
    return out


def _characteristic(a: np.ndarray) -> np.ndarray:
    """Return the characteristic polynomial [1, c1, .., cn] of a matrix (Faddeev-LeVerrier)."""
    n = a.shape[0]
    coefs = [1.0]
    mk = np.eye(n)
    for k in range(1, n + 1):
        am = a @ mk
        c = -float(np.trace(am)) / k
        coefs.append(c)
        mk = am + c * np.eye(n)
    return np.asarray(coefs)


def zoh(den: np.ndarray, step_s: float) -> tuple[np.ndarray, np.ndarray]:
    """
    Return (b, a) in powers of z^-1 of 1/den(s) scaled to unit DC gain, zero-order hold.

    Exact for any poles, repeated ones too: the controllable companion form is
    discretised with the matrix exponential of the augmented matrix; ``a`` is the
    characteristic polynomial of the discrete state matrix and ``b`` matches the
    discrete step response. ``b[0]`` is 0 (strictly proper).
    """
    den = np.asarray(den, dtype=float)
    den = den / den[0]
    n = den.size - 1
    m = np.zeros((n + 1, n + 1))
    m[0, :n] = -den[1:]
    m[1:n, :n - 1] = np.eye(n - 1)
    m[0, n] = 1.0
    e = _expm(m * step_s)
    ad, bd = e[:n, :n], e[:n, n]
    c = np.zeros(n)
    c[-1] = den[-1]  # y = den[-1] x_n has unit DC gain
    a = _characteristic(ad)
    x, step = np.zeros(n), [0.0]
    for _ in range(n):
        x = ad @ x + bd
        step.append(float(c @ x))
    increments = np.diff(np.concatenate([[0.0], step]))
    b = np.array([np.dot(a[:k + 1], increments[k::-1]) for k in range(n + 1)])
    return b, a


@dataclass(frozen=True)
class LimbDynamics:
    """The step dynamics of one person (units in the names; see the module docstring)."""

    delay_s: float
    activation_tau_s: float
    deactivation_tau_s: float
    natural_frequency_rad_s: float
    damping_ratio: float
    gain: float = 1.0

    def __post_init__(self) -> None:
        """Check every value against its range (the subject file's)."""
        for attribute, low, high, unit in KEYS.values():
            value = getattr(self, attribute)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or not low <= value <= high:
                raise ModelError(f'{attribute}={value!r} is out of range: allowed {low:g} to '
                                 f'{high:g} {unit}'.rstrip(' -'))
            object.__setattr__(self, attribute, float(value))

    # ------------------------------------------------------------------ the model

    def limb_denominator(self) -> np.ndarray:
        """Return s^2/wn^2 + 2 zeta s/wn + 1 as polynomial coefficients (s-domain)."""
        wn = self.natural_frequency_rad_s
        return np.array([1.0 / wn ** 2, 2.0 * self.damping_ratio / wn, 1.0])

    def basis(self, v: np.ndarray, sample_time_s: float = 0.02,
              substeps: int = SUBSTEPS) -> tuple[np.ndarray, np.ndarray]:
        """
        Return the response to each input level held alone, and the levels.

        The response to ``v`` is ``basis @ (gain * levels)``: column j is the angle
        (deg per unit level) when level j is 1 and every other level 0, with the
        activation's rise or fall per segment set by the full input ``v`` (so the
        response is linear in the level values for a given order of levels).

        :param v: input per sample, 1-D (deg above rest: the static curve of the pulse
            width); ``v[k]`` is held over [k T, (k + 1) T), from rest (0).
        :returns: (basis of shape (n, levels), the distinct non-zero levels of ``v``).
        """
        v = np.asarray(v, dtype=float)
        n = v.size
        starts = np.concatenate([[0], np.flatnonzero(np.diff(v) != 0.0) + 1])
        seg_v = v[starts]
        levels = np.unique(seg_v[seg_v != 0.0])
        seg_t = starts * sample_time_s + self.delay_s
        rise, fall = self.activation_tau_s, self.deactivation_tau_s
        durations = np.diff(np.concatenate([seg_t, [math.inf]]))
        taus = np.empty(starts.size)
        level = 0.0
        for k, target in enumerate(seg_v):  # the way the activation goes in each segment
            taus[k] = rise if target > level else fall
            level = target + (level - target) * math.exp(-durations[k] / taus[k])
        unit = (seg_v[:, None] == levels[None, :]).astype(float)  # (segments, levels)
        start_values = np.zeros_like(unit)
        for k in range(starts.size - 1):
            decay = math.exp(-durations[k] / taus[k])
            start_values[k + 1] = unit[k] + (start_values[k] - unit[k]) * decay
        h = sample_time_s / substeps
        t = (np.arange(n * substeps) + 0.5) * h  # the middle of each integration step
        seg = np.searchsorted(seg_t, t, side='right') - 1
        active = seg >= 0
        index = seg[active]
        activation = np.zeros((t.size, levels.size))
        relax = np.exp(-(t[active] - seg_t[index]) / taus[index])[:, None]
        activation[active] = unit[index] + (start_values[index] - unit[index]) * relax
        b, a = zoh(self.limb_denominator(), h)
        return signal.lfilter(b, a, activation, axis=0)[::substeps], levels

    def simulate(self, v: np.ndarray, sample_time_s: float = 0.02,
                 substeps: int = SUBSTEPS) -> np.ndarray:
        """
        Return the angle above rest (deg) at the sample times for ``v`` held per sample.

        :param v: input per sample (deg above rest), shape (n,) or (trials, n), each
            trial from rest; ``v[k]`` is held over [k T, (k + 1) T).
        """
        v = np.asarray(v, dtype=float)
        if v.ndim == 2:
            return np.stack([self.simulate(row, sample_time_s, substeps) for row in v])
        basis, levels = self.basis(v, sample_time_s, substeps)
        return basis @ (self.gain * levels)

    def step_response(self, duration_s: float, sample_time_s: float = 0.002) -> tuple[
            np.ndarray, np.ndarray]:
        """Return (t_s, y) of the unit step response from rest (y -> gain)."""
        n = int(round(duration_s / sample_time_s)) + 1
        t = np.arange(n) * sample_time_s
        return t, self.simulate(np.ones(n), sample_time_s, substeps=1)

    def linear_block(self, sample_time_s: float = 0.02) -> LinearBlock:
        """
        Return the linear block (unit DC gain) at ``sample_time_s``, nk = 1 + delay.

        Linear, with the rise time constant: ``1 / ((tau_rise s + 1) H(s)^-1)``,
        zero-order hold (which holds the first sample of delay, the nk = 1 of Eq. 1);
        the delay L is rounded to whole samples (at most 20).
        """
        den = np.polymul([self.activation_tau_s, 1.0], self.limb_denominator())
        b, a = zoh(den, sample_time_s)
        delay = int(round(self.delay_s / sample_time_s))
        return LinearBlock(b=tuple(float(x) for x in b[1:]),
                           f=tuple(float(-x) for x in a[1:]), delay_samples=min(delay, 20))

    def plant(self, model: WienerModel) -> WienerModel:
        """
        Return ``model`` with its linear block replaced by these dynamics (linear).

        The static curve stays the ramp model's (the block keeps the model's DC gain,
        so the sigmoid's x-units do not change); ``gain`` is not applied (a tuner can
        treat it as a gain variation). The sigmoid comes after the block, as in every
        Wiener model; the small-signal dynamics at any operating point are those of
        :meth:`linear_block`.
        """
        block = self.linear_block(model.sample_time_s)
        scale = model.linear.dc_gain
        scaled = LinearBlock(b=tuple(scale * x for x in block.b), f=block.f,
                             delay_samples=block.delay_samples)
        return WienerModel(linear=scaled, sigmoid=model.sigmoid, input_gain=model.input_gain,
                           sample_time_s=model.sample_time_s, structure=model.structure)

    # ------------------------------------------------------------------ the subject file

    def to_values(self) -> dict[str, float]:
        """Return the ``dynamics.*`` keys of the subject file (all but fit_percent)."""
        return {key: float(getattr(self, spec[0])) for key, spec in KEYS.items()}

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> 'LimbDynamics | None':
        """
        Return the dynamics in flat dotted subject values, or None if they hold none.

        :raises ModelError: if only some keys are present or a value is out of range.
        """
        present = [key for key in KEYS if values.get(key) is not None]
        if not present:
            return None
        missing = [key for key in KEYS if key not in present]
        if missing:
            raise ModelError(f'subject values hold {", ".join(present)} but lack '
                             f'{", ".join(missing)}: the dynamics.* keys come together')
        return cls(**{spec[0]: values[key] for key, spec in KEYS.items()})
