# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Feedforward of a known reference through the inverse of the identified model (us).

The identified model (Eq. 1-2, with the optional input polynomial v = P(u)) maps
the pulse width to the angle through a linear block with a delay of
nk = 1 + ``delay_samples`` samples, then the sigmoid; a capacity c (the fatigue
estimate, :mod:`wrist_fes.control.fatigue`) scales the sigmoid's ceiling. Its
inverse along a reference known ``n`` samples ahead (the preview r[k + j]) is:

    x_d[j] = F_c^-1(r[k + j])                     sigmoid inverse with ceiling c a
    v[k]   = (x_d[n] - sum_i f_i x_d[n - i]) / sum_j b_j,   n = nk + lead
    u[k]   = clamp(P^-1(v[k]), 0, pw_max)                                   (us)

written as a static part ``x_d[n] (1 - sum f)`` and a dynamic part
``sum f_i (x_d[n] - x_d[n - i])``; the dynamic part uses the references clamped to at
least ``floor_deg`` (3 deg): near rest the sigmoid inverse is a logarithm whose slope
grows without bound, and a muscle leaving its dead zone answers far faster than
the identified curve's thin lower tail suggests (without the floor the command
kicks to 250 us at the start of a move from rest and the wrist overshoots by
20 deg). So the command at k is what makes the model reach r[k + n] at k + n: the static
inverse plus the lead the model's dynamics need, and ``lead`` extra samples for
the delays the model does not have (electromechanical delay, the angle filter,
transport). For b of one coefficient (the paper's B = 1) this is the exact
inverse; with more coefficients B(z) is replaced by its DC value (no unstable
inverse of a non-minimum-phase B). Without a preview (a bare reference from
``ros2 topic pub``) the static inverse of the current reference is used.
"""

from collections.abc import Sequence
import math

from wrist_fes.control.wiener_pid import InputMap
from wrist_fes.errors import ConfigError
from wrist_fes.hardware import PW_HARD_MAX_US
from wrist_fes.model.wiener import WienerModel


class ModelFeedforward:
    """
    The model-inverse feedforward (see the module docstring).

    :param model: the identified Wiener (or Hammerstein-Wiener) model.
    :param pw_max_us: the output ceiling (us).
    :param lead_s: extra preview beyond the model's own delay (s), 0 to 1.
    :param margin_deg: clamp margin of the sigmoid inverse (deg).
    :param floor_deg: below this angle the dynamic part is not inverted (deg).
    """

    def __init__(self, model: WienerModel, pw_max_us: float, lead_s: float = 0.0,
                 margin_deg: float = 0.05, floor_deg: float = 3.0) -> None:
        """Tabulate the inverse input polynomial; check the settings."""
        if not (isinstance(pw_max_us, (int, float)) and math.isfinite(pw_max_us)
                and 0.0 < pw_max_us <= PW_HARD_MAX_US):
            raise ConfigError(f'pw_max_us={pw_max_us!r} is out of range: allowed (0, 350] us')
        if not (isinstance(lead_s, (int, float)) and math.isfinite(lead_s)
                and 0.0 <= lead_s <= 1.0):
            raise ConfigError(f'control.ff_lead_s={lead_s!r} is out of range: allowed 0 to 1 s')
        self.model = model
        self.pw_max_us = float(pw_max_us)
        self.lead_samples = int(round(lead_s / model.sample_time_s))
        self.margin_deg = float(margin_deg)
        if not (isinstance(floor_deg, (int, float)) and 0.0 <= floor_deg <= 20.0):
            raise ConfigError(f'floor_deg={floor_deg!r} is out of range: allowed 0 to 20 deg')
        self.floor_deg = float(floor_deg)
        sig = model.sigmoid
        sig.inverse(sig.a_deg / 2.0, margin_deg)  # validates the margin
        self._a, self._b, self._x0 = sig.a_deg, sig.b, sig.x0
        self._f = tuple(model.linear.f)
        self._bsum = sum(model.linear.b)
        self._dc = model.linear.dc_gain
        self._map = InputMap(model)
        self.horizon = 1 + model.linear.delay_samples + self.lead_samples

    def _x(self, y_deg: float, capacity: float) -> float:
        """Return the sigmoid inverse with the ceiling scaled by ``capacity``."""
        a = self._a * capacity
        y = min(max(y_deg, self.margin_deg), a - self.margin_deg)
        return self._x0 + self._b * math.log(y / (a - y))

    def _command(self, v: float) -> float:
        return min(max(self._map.inverse(v), 0.0), self.pw_max_us)

    def static_us(self, reference_deg: float, capacity: float = 1.0) -> float:
        """Return the constant pulse width (us) whose steady state is ``reference_deg``."""
        if not reference_deg > 0.0:
            return 0.0
        return self._command(self._x(reference_deg, _capacity(capacity)) / self._dc)

    def dynamic_us(self, preview_deg: Sequence[float], capacity: float = 1.0) -> float:
        """
        Return the command (us) for the preview r[k], r[k + 1], ... (deg, one per sample).

        A preview shorter than :attr:`horizon` + 1 samples is held at its last value;
        an empty one, or a reference of 0 deg now and at the horizon, gives 0 us.

        :raises ConfigError: for a non-finite preview value.
        """
        if len(preview_deg) == 0:
            return 0.0
        n = self.horizon
        values = [preview_deg[min(j, len(preview_deg) - 1)] for j in range(n + 1)]
        if not all(math.isfinite(v) for v in values):
            raise ConfigError(f'preview {values!r} deg holds a non-finite value')
        if values[0] <= 0.0 and values[n] <= 0.0:
            return 0.0
        c = _capacity(capacity)
        x = [self._x(max(v, self.floor_deg), c) for v in values]
        # v = x[n] (1 - sum f) / B + sum_i f_i (x[n] - x[n - i]) / B: static part at the
        # reference itself, dynamic part above the floor (the log of the inverse near rest)
        static = self._x(values[n], c) * (1.0 - sum(self._f))
        dynamic = sum(f * (x[n] - x[max(n - 1 - i, 0)]) for i, f in enumerate(self._f))
        return self._command((static + dynamic) / self._bsum)


def _capacity(capacity: float) -> float:
    if not (math.isfinite(capacity) and capacity > 0.0):
        raise ConfigError(f'capacity={capacity!r} is out of range: allowed a finite number > 0')
    return float(capacity)
