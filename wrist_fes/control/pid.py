# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
A small discrete PID: anti-windup, filtered derivative on the measurement, bumpless gains.

The control law at sample k (time step dt, error e = r - m)::

    P = kp (beta r - m)                       (beta: setpoint weight, 1: P on the error)
    I = I_prev + ki e dt                      (backward Euler)
    d = (d_prev + N (m - m_prev)) / (1 + N dt)  (filtered dm/dt, backward Euler of N s / (s + N))
    D = -kd d                                 (derivative on the measurement: no kick)
    v = feedforward + P + I + D               (unsaturated)
    u = clamp(v, low, high)

Anti-windup, so the integral does not grow while the actuator is saturated:

* ``back_calculation`` (default): after the step, ``I += min(1, dt / Tt) (u - v)``. The
  tracking time constant Tt defaults to ``sqrt(kd / ki)`` with a derivative term, else
  ``kp / ki`` (Astrom and Hagglund's rule; control_toolbox uses the same defaults).
* ``conditional``: the integral is not advanced while saturated with an error that
  pushes further into the limit.

With ki = 0 the integral term is frozen (it holds only what a bumpless gain change put
there). The units are the caller's: with the Wiener-inverse PID the setpoint and the
measurement are in linear-block units and the output is the pulse width in us.
"""

from dataclasses import dataclass
import math

from wrist_fes.errors import ConfigError, ControlError
from wrist_fes.validate import finite

ANTI_WINDUP = ('back_calculation', 'conditional')


@dataclass(frozen=True)
class PidGains:
    """
    PID gains: kp (out per in), ki (out per in per s), kd (out s per in), n (1/s).

    ``n`` is the derivative filter coefficient N of ``kd N s / (s + N)``
    (MATLAB's parallel PID form, as in the paper's Simulink design).
    """

    kp: float
    ki: float = 0.0
    kd: float = 0.0
    n: float = 20.0

    def __post_init__(self) -> None:
        """Check every gain is finite and >= 0, and n > 0."""
        for name in ('kp', 'ki', 'kd', 'n'):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not math.isfinite(value) or value < 0.0:
                raise ConfigError(f'gain {name}={value!r} is out of range: allowed a finite '
                                  'number >= 0')
            object.__setattr__(self, name, float(value))
        if self.n <= 0.0:
            raise ConfigError(f'derivative filter n={self.n!r} is out of range: allowed > 0 1/s')

    def tracking_time_s(self) -> float:
        """
        Return the default back-calculation time constant Tt (s).

        ``sqrt(kd / ki)`` if kd > 0, else ``kp / ki``; 0 (immediate tracking) if that is 0;
        ``inf`` (no integral to unwind) when ki = 0.
        """
        if self.ki == 0.0:
            return math.inf
        if self.kd > 0.0:
            return math.sqrt(self.kd / self.ki)
        return self.kp / self.ki


@dataclass(frozen=True, slots=True)
class PidTerms:
    """One PID step: the terms, their unsaturated sum and the saturated output (caller's units)."""

    error: float
    p: float
    i: float
    d: float
    feedforward: float
    unsaturated: float
    output: float
    saturated: bool


class Pid:
    """
    A discrete PID (see the module docstring for the law).

    :param gains: the initial gains.
    :param output_limits: (low, high), finite, low < high (caller's output units).
    :param anti_windup: 'back_calculation' or 'conditional'.
    :param tracking_time_s: back-calculation time constant Tt (s); None: the gains' default.
    :param setpoint_weight: beta in [0, 1] of P = kp (beta r - m); 0 puts P on the
        measurement only, so a setpoint step moves the output through I alone (no
        proportional kick), 1 is the textbook P on the error.
    :raises ConfigError: for bad limits, strategy, tracking time or setpoint weight.
    """

    def __init__(self, gains: PidGains, output_limits: tuple[float, float],
                 anti_windup: str = 'back_calculation',
                 tracking_time_s: float | None = None,
                 setpoint_weight: float = 1.0) -> None:
        """Create the controller at rest (integral 0, no previous measurement)."""
        low, high = output_limits
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ConfigError(f'output_limits={output_limits!r} are invalid: allowed finite '
                              'low < high')
        if anti_windup not in ANTI_WINDUP:
            raise ConfigError(f'anti_windup={anti_windup!r} is unknown: allowed '
                              + ', '.join(ANTI_WINDUP))
        if tracking_time_s is not None and not (math.isfinite(tracking_time_s)
                                                and tracking_time_s > 0.0):
            raise ConfigError(f'tracking_time_s={tracking_time_s!r} is out of range: allowed '
                              'a finite time > 0 s or None')
        self._low, self._high = float(low), float(high)
        self._anti_windup = anti_windup
        self._tracking_time_s = tracking_time_s
        if isinstance(setpoint_weight, bool) or not isinstance(setpoint_weight, (int, float)) \
                or not 0.0 <= setpoint_weight <= 1.0:
            raise ConfigError(f'setpoint_weight={setpoint_weight!r} is out of range: allowed '
                              '0 to 1')
        self._beta = float(setpoint_weight)
        self._gains = gains
        self.reset()

    @property
    def gains(self) -> PidGains:
        """Return the current gains."""
        return self._gains

    @property
    def output_limits(self) -> tuple[float, float]:
        """Return the configured (low, high) output limits."""
        return self._low, self._high

    @property
    def integral(self) -> float:
        """Return the integral term I (output units) carried into the next step."""
        return self._integral

    def reset(self, integral: float = 0.0) -> None:
        """Forget the past: integral set to ``integral``, no previous measurement."""
        self._integral = finite('integral', integral, error=ControlError)
        self._last_measurement: float | None = None
        self._last_setpoint = 0.0
        self._last_p_error = 0.0
        self._derivative = 0.0

    def shift_integral(self, delta: float) -> None:
        """Add ``delta`` (output units) to the integral: bumpless transfer of an output offset."""
        self._integral += finite('delta', delta, error=ControlError)

    def set_gains(self, gains: PidGains) -> None:
        """
        Change the gains bumplessly.

        The integral absorbs the change of the P and D terms at the last sample, so
        the unsaturated output for the same error and measurement is unchanged.
        """
        if self._last_measurement is not None:
            old, e, d = self._gains, self._last_p_error, self._derivative
            self._integral += (old.kp - gains.kp) * e - (old.kd - gains.kd) * d
        self._gains = gains

    @property
    def setpoint_weight(self) -> float:
        """Return beta of P = kp (beta r - m)."""
        return self._beta

    def set_setpoint_weight(self, beta: float) -> None:
        """
        Change the setpoint weight bumplessly (the integral absorbs the change of P).

        :raises ConfigError: unless 0 <= beta <= 1.
        """
        if isinstance(beta, bool) or not isinstance(beta, (int, float)) or not 0 <= beta <= 1:
            raise ConfigError(f'setpoint_weight={beta!r} is out of range: allowed 0 to 1')
        if self._last_measurement is not None:
            self._integral += self._gains.kp * (self._beta - beta) * self._last_setpoint
            self._last_p_error += (beta - self._beta) * self._last_setpoint
        self._beta = float(beta)

    def _tracking_factor(self, dt_s: float) -> float:
        tt = self._tracking_time_s if self._tracking_time_s is not None \
            else self._gains.tracking_time_s()
        if math.isinf(tt):
            return 0.0
        return 1.0 if tt <= dt_s else dt_s / tt

    def _limits(self, low: float | None, high: float | None) -> tuple[float, float]:
        lo = self._low if low is None else max(self._low, low)
        hi = self._high if high is None else min(self._high, high)
        if not lo <= hi or (low is not None and not math.isfinite(low)) \
                or (high is not None and not math.isfinite(high)):
            raise ControlError(f'output window low={low!r}, high={high!r} is invalid: allowed '
                               f'finite low <= high within {self._low:g} to {self._high:g}')
        return lo, hi

    def update(self, setpoint: float, measurement: float, dt_s: float,
               feedforward: float = 0.0, low: float | None = None,
               high: float | None = None, integrate: bool = True) -> PidTerms:
        """
        Advance one sample and return the terms and the saturated output.

        :param setpoint: r (caller's input units).
        :param measurement: m (same units).
        :param dt_s: time since the previous step (s), > 0.
        :param feedforward: added to the output before saturation (output units).
        :param low: optional tighter lower limit for this step (e.g. a slew window).
        :param high: optional tighter upper limit for this step.
        :param integrate: False holds the integral this step (integral separation:
            the caller integrates only near the setpoint).
        :raises ControlError: if dt_s <= 0 or any input is not finite.
        """
        if not (math.isfinite(dt_s) and dt_s > 0.0):
            raise ControlError(f'dt_s={dt_s!r} is out of range: allowed a finite time step '
                               '> 0 s')
        if not math.isfinite(setpoint + measurement + feedforward):  # one test on the hot path
            for name, value in (('setpoint', setpoint), ('measurement', measurement),
                                ('feedforward', feedforward)):
                finite(name, value, error=ControlError)
        r, m, ff = float(setpoint), float(measurement), float(feedforward)
        lo, hi = self._limits(low, high)
        g = self._gains
        e = r - m
        if self._last_measurement is not None:
            self._derivative = (self._derivative + g.n * (m - self._last_measurement)) \
                / (1.0 + g.n * dt_s)
        p_error = self._beta * r - m
        p = g.kp * p_error
        d = -g.kd * self._derivative
        i = self._integral + (g.ki * e * dt_s if integrate else 0.0)
        v = ff + p + i + d
        if self._anti_windup == 'conditional' and g.ki > 0.0 and \
                ((v > hi and e > 0.0) or (v < lo and e < 0.0)):
            i = self._integral
            v = ff + p + i + d
        u = min(max(v, lo), hi)
        carried = i
        if self._anti_windup == 'back_calculation' and g.ki > 0.0 and u != v:
            carried += self._tracking_factor(dt_s) * (u - v)
        self._integral = carried
        self._last_measurement = m
        self._last_p_error = p_error
        self._last_setpoint = r
        return PidTerms(error=e, p=p, i=i, d=d, feedforward=ff, unsaturated=v, output=u,
                        saturated=u != v)
