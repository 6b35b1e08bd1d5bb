# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The Wiener-inverse nonlinear PID of the paper's Fig. 3.

The paper's structure: the inverse F^-1 of the subject's sigmoid (Eq. 2) is applied to
the reference y_d and to the measured angle y, so the PID acts on the error in the
linear block's domain (Eq. 1), where the plant B(z)/F(z) is linear::

    x_ref  = F^-1(clamp(y_d, 0, angle_max))        (linear-block units)
    x_meas = F^-1(y)                                (clamped inverse, always finite)
    u      = clamp(u_ff(y_d) + PID(x_ref, x_meas), window)   (us)

An identified Hammerstein-Wiener model (``model.input_gain``, a static input
polynomial v = P(u) before the linear block) is inverted on both sides of the
linear block: the PID computes v and the command is u = P^-1(v)
(:class:`InputMap`), so the loop the PID sees is B(z)/F(z) alone for that
structure too; for the paper's Wiener model P is the identity and this is Fig. 3.

What a real controller needs beyond the paper, all here:

* the inverse is clamped to [margin, a - margin] deg, so an angle <= 0 or at or
  above the ceiling a gives a finite x (:meth:`Sigmoid.inverse`);
* the output is saturated to [0, pw_max] us, and the PID's anti-windup sees that
  saturation (and the slew window), so the integral does not wind up through it;
* derivative on the measurement (no kick on a reference step), bumpless gain and
  feedforward changes (:meth:`WienerPid.reconfigure`);
* optional feedforward u_ff = the static inverse of the reference
  (:meth:`WienerModel.static_inverse`, us), or instead a dead-zone offset: a
  constant pulse width (``offset_us``, below the recruitment threshold) under the
  PID while the reference is above 0 deg, so the PID does not spend the first
  few hundred ms integrating through the threshold where the muscle does not
  answer (dead-zone compensation, a common FES practice);
* an optional slew limit on rises (us/s): each step the output may grow by at
  most slew * dt (a gentler onset); it may always fall at once (safety first);
* a NaN or infinite input gives 0 us and a reset, never an exception or a NaN.

``mode='plain'`` skips the inverse (PID on degrees; gains in us per deg): the
baseline of the benchmark. :mod:`wrist_fes.control.guard` decides when the output must
be 0 and :mod:`wrist_fes.control.loop` runs the controller at the control rate.
"""

from bisect import bisect_left
from collections.abc import Callable, Mapping
from dataclasses import dataclass, replace
import math
from typing import Any

import numpy as np

from wrist_fes.control.pid import ANTI_WINDUP, Pid, PidGains
from wrist_fes.errors import ConfigError, ControlError
from wrist_fes.model.wiener import INPUT_SCALE_US, PW_HARD_MAX_US, Sigmoid, WienerModel
from wrist_fes.storage.subject import Subject

MODES = ('wiener', 'plain')


@dataclass(frozen=True)
class WienerPidConfig:
    """
    Everything the controller needs besides the model.

    :param gains: PID gains (wiener mode: us, or v units of a Hammerstein-Wiener model,
        per linear-block unit; plain mode: us per deg).
    :param pw_max_us: output ceiling (us), 0 < pw_max <= 350.
    :param angle_max_deg: references are clamped to [0, angle_max] (deg).
    :param feedforward: add the static inverse of the reference (us).
    :param offset_us: dead-zone offset (us), added while the reference is above 0 deg;
        0 <= offset < pw_max, and only without feedforward (which covers the dead zone).
    :param slew_us_per_s: largest output rise per second (us/s; falls are never limited);
        0 disables it.
    :param margin_deg: clamp margin of the sigmoid inverse (deg).
    :param mode: 'wiener' (Fig. 3) or 'plain' (PID on degrees, no inverse).
    :param anti_windup: 'conditional' (default) or 'back_calculation'. Conditional
        integration is the default: with feedforward and a large P during a step,
        back-calculation drives the integral far negative while P alone saturates,
        and the recovery is slow (test_wiener_pid measures both).
    :param tracking_time_s: back-calculation time constant (s); None: the gains' default.
    :param setpoint_weight: beta of P = kp (beta x_ref - x_meas), 0 to 1; 1 (default) is
        the paper's P on the error; 0 puts P on the measurement only, so a reference
        step moves the output through the integral (and the feedforward or offset)
        alone, without the proportional kick that the sigmoid inverse makes large at
        rest.
    """

    gains: PidGains
    pw_max_us: float
    angle_max_deg: float
    feedforward: bool = True
    slew_us_per_s: float = 0.0
    margin_deg: float = 0.05
    mode: str = 'wiener'
    anti_windup: str = 'conditional'
    tracking_time_s: float | None = None
    offset_us: float = 0.0
    setpoint_weight: float = 1.0

    def __post_init__(self) -> None:
        """Check ranges; every message names the field and its allowed range."""
        if not isinstance(self.gains, PidGains):
            raise ConfigError(f'gains={self.gains!r} must be a PidGains')
        checks = (('pw_max_us', 0.0, PW_HARD_MAX_US, 'us', False),
                  ('angle_max_deg', 0.0, 90.0, 'deg', False),
                  ('slew_us_per_s', 0.0, 1e5, 'us/s', True),
                  ('margin_deg', 0.0, 5.0, 'deg', False))
        for name, low, high, unit, low_ok in checks:
            value = getattr(self, name)
            ok = isinstance(value, (int, float)) and not isinstance(value, bool) \
                and math.isfinite(value) and (value >= low if low_ok else value > low) \
                and value <= high
            if not ok:
                bracket = '[' if low_ok else '('
                raise ConfigError(f'{name}={value!r} is out of range: allowed '
                                  f'{bracket}{low:g}, {high:g}] {unit}')
            object.__setattr__(self, name, float(value))
        if not isinstance(self.feedforward, bool):
            raise ConfigError(f'feedforward={self.feedforward!r} must be true or false')
        offset = self.offset_us
        if isinstance(offset, bool) or not isinstance(offset, (int, float)) \
                or not (math.isfinite(offset) and 0.0 <= offset < self.pw_max_us):
            raise ConfigError(f'offset_us={offset!r} is out of range: allowed 0 up to below '
                              f'pw_max_us={self.pw_max_us:g} us')
        if offset > 0.0 and self.feedforward:
            raise ConfigError(f'offset_us={offset!r} needs feedforward=false: the static '
                              'inverse already covers the dead zone')
        object.__setattr__(self, 'offset_us', float(offset))
        if self.mode not in MODES:
            raise ConfigError(f'mode={self.mode!r} is unknown: allowed ' + ', '.join(MODES))
        if self.anti_windup not in ANTI_WINDUP:
            raise ConfigError(f'anti_windup={self.anti_windup!r} is unknown: allowed '
                              + ', '.join(ANTI_WINDUP))
        beta = self.setpoint_weight
        if isinstance(beta, bool) or not isinstance(beta, (int, float)) \
                or not (math.isfinite(beta) and 0.0 <= beta <= 1.0):
            raise ConfigError(f'setpoint_weight={beta!r} is out of range: allowed 0 to 1')
        object.__setattr__(self, 'setpoint_weight', float(beta))

    @classmethod
    def from_subject(cls, subject: Subject | Mapping[str, Any],
                     **overrides: Any) -> 'WienerPidConfig':
        """
        Build the config from a validated subject (``control.*`` incl. mode, pw_max, angle_max).

        :param subject: a :class:`Subject` or its flat dotted values.
        :param overrides: fields to replace (e.g. ``mode='plain'``).
        """
        values = subject.values if isinstance(subject, Subject) else subject
        gains = PidGains(kp=values['control.kp'], ki=values['control.ki'],
                         kd=values['control.kd'], n=values['control.n'])
        config = cls(gains=gains, pw_max_us=values['stimulation.pw_max_us'],
                     angle_max_deg=values['safety.angle_max_deg'],
                     feedforward=bool(values.get('control.feedforward', True)),
                     slew_us_per_s=values.get('control.slew_us_per_s', 0.0),
                     mode=values.get('control.mode', 'wiener'),
                     offset_us=values.get('control.offset_us', 0.0),
                     setpoint_weight=values.get('control.setpoint_weight', 1.0))
        return replace(config, **overrides) if overrides else config


@dataclass(frozen=True, slots=True)
class ControlStep:
    """
    One controller step, for the command and for plotting.

    Angles in deg, x in linear-block units (deg in plain mode), feedforward and
    output in us. P/I/D are in the PID's output units: us for a Wiener model (and in
    plain mode), the input polynomial's us-like units v for a Hammerstein-Wiener
    model. ``reason`` is non-empty when the step was held at 0 us.
    """

    reference_deg: float
    measurement_deg: float
    x_ref: float
    x_meas: float
    error: float
    p: float
    i: float
    d: float
    feedforward_us: float
    output_us: float
    saturated: bool
    reason: str = ''


def scalar_inverse(sigmoid: Sigmoid, margin_deg: float,
                   capacity: Callable[[], float] = lambda: 1.0,
                   floor: Callable[[], float] = lambda: 0.0) -> Callable[[float], float]:
    """
    Return a fast float-only version of :meth:`Sigmoid.inverse` (same clamp, same formula).

    The control loop and the tuner call the inverse every sample; numpy's scalar
    overhead would dominate. The test suite checks both agree. ``capacity()`` scales
    the ceiling a (the fatigue estimate, 1: the identified muscle) and ``floor()``
    raises the lower clamp (deg), both read at each call.

    :raises ModelError: if ``margin_deg`` is outside (0, a / 2) deg.
    """
    sigmoid.inverse(sigmoid.a_deg / 2.0, margin_deg)  # validates the margin
    a0, b, x0 = sigmoid.a_deg, sigmoid.b, sigmoid.x0

    def inverse(y_deg: float) -> float:
        a = a0 * capacity()
        y = min(max(y_deg, margin_deg, floor()), a - margin_deg)
        return x0 + b * math.log(y / (a - y))
    return inverse


class InputMap:
    """
    The model's input polynomial v = P(u) (Hammerstein part) and its inverse, float-only.

    Identity for a plain Wiener model. The inverse interpolates a 0.1 us grid of
    :meth:`WienerModel.input_map` on [0, 350] us (the polynomial is non-decreasing
    there; a flat stretch maps to its lowest pulse width).
    """

    def __init__(self, model: WienerModel | None) -> None:
        """Tabulate the polynomial of ``model`` (None or identity: nothing to do)."""
        self.identity = model is None or model.is_identity_input
        if model is not None and not self.identity:
            grid_u = np.linspace(0.0, PW_HARD_MAX_US, 3501)
            grid_v = np.maximum.accumulate(np.asarray(model.input_map(grid_u), dtype=float))
            self._u, self._v = grid_u.tolist(), grid_v.tolist()
            self._scale = INPUT_SCALE_US
            self._c = tuple(reversed(model.input_gain))

    def forward(self, u_us: float) -> float:
        """Return v = P(u) (us-like units) for u in us (the formula of the model)."""
        if self.identity:
            return u_us
        s = u_us / self._scale
        acc = 0.0
        for c in self._c:
            acc = acc * s + c
        return self._scale * s * acc

    def inverse(self, v: float) -> float:
        """Return the pulse width u (us, 0 to 350) with P(u) = v (clamped to the range)."""
        if self.identity:
            return v
        grid_u, grid_v = self._u, self._v
        if v <= grid_v[0]:
            return grid_u[0]
        if v >= grid_v[-1]:
            return grid_u[-1]
        k = bisect_left(grid_v, v)
        v0, v1 = grid_v[k - 1], grid_v[k]
        return grid_u[k - 1] + (v - v0) / (v1 - v0) * (grid_u[k] - grid_u[k - 1])


class WienerPid:
    """
    The Wiener-inverse PID (see the module docstring), stepped at the control rate.

    :param config: gains and limits.
    :param model: the subject's Wiener model; needed in wiener mode or with feedforward.
    :raises ConfigError: if the model is missing but needed.
    """

    _stepped: bool
    _last_reference: float
    _last_ff: float

    def __init__(self, config: WienerPidConfig, model: WienerModel | None = None) -> None:
        """Create the controller at rest (output 0 us)."""
        self._model = model
        self._check_model(config)
        self._config = config
        self._map = InputMap(model if config.mode == 'wiener' else None)
        self._pid = self._make_pid(config)
        self._inverse = self._make_inverse(config)
        self._ff_cache = (math.nan, 0.0)
        self._capacity = 1.0
        self._floor = 0.0
        self.reset()

    def _make_pid(self, config: WienerPidConfig) -> Pid:
        limits = (self._map.forward(0.0), self._map.forward(config.pw_max_us))
        return Pid(config.gains, limits, config.anti_windup, config.tracking_time_s,
                   config.setpoint_weight)

    def _check_model(self, config: WienerPidConfig) -> None:
        if self._model is None and (config.mode == 'wiener' or config.feedforward):
            raise ConfigError('a WienerModel is required for mode=wiener or feedforward=true')

    def _make_inverse(self, config: WienerPidConfig) -> Callable[[float], float]:
        if config.mode == 'plain':
            return float
        assert self._model is not None  # checked by the constructor for mode=wiener
        return scalar_inverse(self._model.sigmoid, config.margin_deg, lambda: self._capacity,
                              lambda: self._floor)

    @property
    def config(self) -> WienerPidConfig:
        """Return the current configuration."""
        return self._config

    @property
    def capacity(self) -> float:
        """Return the capacity the inverse uses (1: the identified muscle)."""
        return self._capacity

    def set_capacity(self, capacity: float) -> None:
        """
        Scale the model's muscle by ``capacity`` (the fatigue estimate, 0.2 to 1.5).

        In wiener mode the sigmoid inverse uses the ceiling ``capacity * a`` (a
        weaker muscle: the same angle is further up its curve); in plain mode the
        PID's error is divided by ``capacity`` (its gain grows as the muscle fades).

        :raises ConfigError: outside 0.2 to 1.5.
        """
        if isinstance(capacity, bool) or not isinstance(capacity, (int, float)) \
                or not (math.isfinite(capacity) and 0.2 <= capacity <= 1.5):
            raise ConfigError(f'capacity={capacity!r} is out of range: allowed 0.2 to 1.5')
        self._capacity = float(capacity)

    def set_inverse_floor(self, floor_deg: float) -> None:
        """
        Clamp angles below ``floor_deg`` (deg, 0 to 10) to it before the sigmoid inverse.

        Wiener mode only (plain mode has no inverse). Near rest the inverse is a
        logarithm: a fraction of a degree of noise or dead zone becomes a large error
        in the linear block's domain. Along a known profile (feedforward on) the
        feedback need not act there; 0 (the default) keeps the paper's law.

        :raises ConfigError: outside 0 to 10 deg.
        """
        if isinstance(floor_deg, bool) or not isinstance(floor_deg, (int, float)) \
                or not (math.isfinite(floor_deg) and 0.0 <= floor_deg <= 10.0):
            raise ConfigError(f'floor_deg={floor_deg!r} is out of range: allowed 0 to 10 deg')
        self._floor = float(floor_deg)

    @property
    def last_output_us(self) -> float:
        """Return the last commanded pulse width (us)."""
        return self._last_output

    def reconfigure(self, config: WienerPidConfig) -> None:
        """
        Apply a new configuration live, bumplessly.

        Gain changes keep the unsaturated output continuous (:meth:`Pid.set_gains`);
        switching feedforward on or off, or changing the offset, moves the difference
        into the integral.
        A change of mode, pw_max, anti-windup or tracking time resets the controller.
        """
        self._check_model(config)
        old = self._config
        structural = (config.mode, config.pw_max_us, config.anti_windup,
                      config.tracking_time_s) != (old.mode, old.pw_max_us, old.anti_windup,
                                                  old.tracking_time_s)
        self._config = config
        self._map = InputMap(self._model if config.mode == 'wiener' else None)
        self._inverse = self._make_inverse(config)
        self._ff_cache = (math.nan, 0.0)
        if structural:
            self._pid = self._make_pid(config)
            self.reset()
            return
        self._pid.set_gains(config.gains)
        if config.setpoint_weight != old.setpoint_weight:
            self._pid.set_setpoint_weight(config.setpoint_weight)
        if self._stepped and (old.feedforward, old.offset_us) != (config.feedforward,
                                                                  config.offset_us):
            new_ff = self._map.forward(self._feedforward(self._last_reference))
            self._pid.shift_integral(self._last_ff - new_ff)
            self._last_ff = new_ff

    def reset(self) -> None:
        """Bumpless restart: integral 0, derivative state cleared, output 0 us."""
        self._pid.reset()
        self._last_output = 0.0
        self._last_ff = 0.0
        self._last_reference = 0.0
        self._stepped = False

    def hold(self, reference_deg: float, measurement_deg: float, reason: str) -> ControlStep:
        """Reset and return a 0 us step carrying ``reason`` (guards, bad inputs)."""
        self.reset()
        return ControlStep(reference_deg, measurement_deg, math.nan, math.nan, math.nan,
                           0.0, 0.0, 0.0, 0.0, 0.0, False, reason)

    def clamp_reference(self, reference_deg: float) -> float:
        """Return the reference clamped to [0, angle_max] deg (NaN stays NaN)."""
        return min(max(reference_deg, 0.0), self._config.angle_max_deg)

    def _feedforward(self, reference_deg: float) -> float:
        """Return the static inverse of the reference, or the dead-zone offset (us)."""
        if not self._config.feedforward:
            return self._config.offset_us if reference_deg > 0.0 else 0.0
        cached_ref, cached_ff = self._ff_cache
        if cached_ref != reference_deg:
            assert self._model is not None  # checked by the constructor for feedforward
            cached_ff = float(self._model.static_inverse(reference_deg, self._config.margin_deg))
            self._ff_cache = (reference_deg, cached_ff)
        return cached_ff

    def update(self, reference_deg: float, measured_deg: float, dt_s: float, *,
               feedforward_us: float | None = None,
               ceiling_us: float | None = None) -> ControlStep:
        """
        Advance one control period and return the step (output in [0, pw_max] us).

        :param reference_deg: desired angle y_d (deg); clamped to [0, angle_max].
        :param measured_deg: measured angle y (deg).
        :param dt_s: time since the previous step (s), > 0 (0.02 at 50 Hz).
        :param feedforward_us: a feedforward from outside (us, e.g. the model inverse
            along a known profile plus a learned correction) in place of the
            configured one (static inverse or offset); None: the configured one.
        :param ceiling_us: a lower output ceiling for this step (us, e.g. a ramp-down).
        :returns: the step; a non-finite input gives a 0 us step with a reason.
        :raises ControlError: if dt_s is not a finite number > 0.
        """
        if not (isinstance(dt_s, (int, float)) and math.isfinite(dt_s) and dt_s > 0.0):
            raise ControlError(f'dt_s={dt_s!r} is out of range: allowed a finite time step '
                               '> 0 s')
        if not math.isfinite(reference_deg):
            return self.hold(reference_deg, measured_deg, f'reference {reference_deg!r} deg '
                             'is not finite')
        if not math.isfinite(measured_deg):
            return self.hold(reference_deg, measured_deg, f'measured angle {measured_deg!r} '
                             'deg is not finite')
        cfg = self._config
        reference = self.clamp_reference(reference_deg)
        if cfg.mode == 'plain' and self._capacity != 1.0:
            x_ref, x_meas = reference / self._capacity, measured_deg / self._capacity
        else:
            x_ref, x_meas = self._inverse(reference), self._inverse(measured_deg)
        ff = self._feedforward(reference)
        if feedforward_us is not None:
            if not math.isfinite(feedforward_us):
                return self.hold(reference_deg, measured_deg, f'feedforward {feedforward_us!r} '
                                 'us is not finite')
            ff = min(max(float(feedforward_us), 0.0), cfg.pw_max_us)
        low, high = 0.0, cfg.pw_max_us
        if ceiling_us is not None:
            high = min(high, max(0.0, ceiling_us)) if math.isfinite(ceiling_us) else 0.0
        if cfg.slew_us_per_s > 0.0:  # rises only: stimulation may always drop at once
            high = min(high, self._last_output + cfg.slew_us_per_s * dt_s)
        to_v = self._map.forward
        ff_v = to_v(ff)
        terms = self._pid.update(x_ref, x_meas, dt_s, ff_v, to_v(low), to_v(high))
        output = min(max(self._map.inverse(terms.output), low), high)
        if not 0.0 <= output <= cfg.pw_max_us:  # also catches NaN: never command it
            self.reset()
            return ControlStep(reference, measured_deg, x_ref, x_meas, terms.error, terms.p,
                               terms.i, terms.d, ff, 0.0, True, f'output {output!r} us is '
                               f'outside 0 to {cfg.pw_max_us:g} us: held at 0')
        self._last_output = output
        self._last_ff = ff_v
        self._last_reference = reference
        self._stepped = True
        return ControlStep(reference, measured_deg, x_ref, x_meas, terms.error, terms.p,
                           terms.i, terms.d, ff, output, terms.saturated)
