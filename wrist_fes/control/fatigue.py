# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Fatigue: the muscle's current capacity, the time left, and what to do when it runs out.

**Capacity** (:class:`CapacityEstimator`). A tiring muscle gives less torque at the
same pulse width, and the wrist's angle above rest scales with that torque
(nearly linear passive stiffness and gravity), so the identified Wiener model
(Eq. 1-2) with its sigmoid ceiling a scaled by a capacity c predicts the
fatigued wrist::

    y_hat[k] = c * a / (1 + exp(-(x[k] - x0) / b)),   x = B(z)/F(z) P(u)   (deg)

The estimator runs the model's linear block on the delivered pulse widths and
fits c by least squares with exponential forgetting (time constant
``window_s``) on the samples where the model predicts a clear flexion
(``y_model >= min_angle_deg``) and moves slowly (``|dy_model/dt| <=
max_rate_dps``, where the model's dynamics matter least)::

    c_k = (sum w y y_model + p c_k-1) / (sum w y_model^2 + p),   p = prior_weight y_model^2

(angles above the model's rest angle), so one sample moves c by about
1 / prior_weight of the way to its own ratio and the first samples after a rest
do not jump; without
informative samples (rest) c relaxes towards 1 with ``recovery_time_s`` (the
muscle recovers at rest; Riener's T_rec). c = 1 is the muscle the model was
identified on; 0.6 means 40 % less torque.

**Time left** (:class:`FatigueMonitor`). The target r (deg) is reachable at
pw_max while c >= c_needed = (r - y_rest) / (y_static(pw_max) - y_rest), the
model's static curve at pw_max. From the trend of c over ``trend_s`` (a
least-squares line through one point per second) the time left is
(c - c_needed) / (-dc/dt) when c falls.

**Policy**, one state per control step (time injected, s):

* ``OK``;
* ``WARN``: the time left is below ``warn_s`` or the command has been within
  ``near_max_fraction`` of pw_max for ``near_max_s``: a WARN with the time left,
  repeated every ``repeat_s``;
* ``UNREACHABLE``: the command sat at pw_max with the angle more than
  ``tolerance_deg`` short for ``saturation_s``: an ERROR, and a countdown of
  ``rampdown_after_s``; back to OK if the angle comes within the tolerance for
  ``saturation_s`` (or the reference drops);
* ``RAMP_DOWN``: the countdown ran out; the command's ceiling falls linearly from
  its last value to 0 over ``rampdown_s``; no way back;
* ``DISARM``: the ceiling reached 0: the caller commands 0 us and disarms.

:meth:`FatigueMonitor.reset` (a disarm, a new profile) returns to ``OK``.
"""

from collections import deque
from dataclasses import dataclass
import enum
import math

from wrist_fes.errors import ConfigError
from wrist_fes.hardware import CONTROL_PERIOD_S
from wrist_fes.model.wiener import WienerModel
from wrist_fes.validate import in_range


@dataclass(frozen=True)
class CapacitySettings:
    """Settings of the capacity estimator (see the module docstring; units in the names)."""

    window_s: float = 20.0
    min_angle_deg: float = 5.0
    max_rate_dps: float = 15.0
    prior_weight: float = 25.0
    recovery_time_s: float = 120.0
    capacity_range: tuple[float, float] = (0.2, 1.5)

    def __post_init__(self) -> None:
        """Check the ranges."""
        in_range('fatigue.window_s', self.window_s, 1.0, 600.0, unit='s')
        in_range('fatigue.min_angle_deg', self.min_angle_deg, 0.5, 60.0, unit='deg')
        in_range('fatigue.max_rate_dps', self.max_rate_dps, 0.5, 1000.0, unit='deg/s')
        in_range('fatigue prior_weight', self.prior_weight, 0.0, 1e6, unit='samples',
                 low_open=True)
        in_range('fatigue.recovery_time_s', self.recovery_time_s, 1.0, 3600.0, unit='s')
        low, high = self.capacity_range
        if not (0.0 < low < 1.0 < high <= 5.0):
            raise ConfigError(f'capacity_range={self.capacity_range!r} is invalid: allowed '
                              '0 < low < 1 < high <= 5')


@dataclass(frozen=True, slots=True)
class CapacityEstimate:
    """The estimate after one sample: capacity c (-), model angle (deg), informative sample."""

    capacity: float
    model_angle_deg: float
    informative: bool
    samples: float


class CapacityEstimator:
    """
    Online least-squares estimate of the capacity c (see the module docstring).

    :param model: the identified Wiener model (c = 1 is this model).
    :param settings: the estimator's settings.
    :param period_s: the sample period of :meth:`update` (s).
    """

    def __init__(self, model: WienerModel, settings: CapacitySettings = CapacitySettings(),
                 period_s: float = CONTROL_PERIOD_S) -> None:
        """Start at capacity 1 with the model at rest."""
        self.model = model
        self.settings = settings
        self.period_s = in_range('period_s', period_s, 0.0, 1.0, unit='s', low_open=True)
        self._forget = math.exp(-self.period_s / settings.window_s)
        self._relax = math.exp(-self.period_s / settings.recovery_time_s)
        self.reset()

    def reset(self, capacity: float = 1.0) -> None:
        """Restart from ``capacity`` with the model at rest (u = 0)."""
        low, high = self.settings.capacity_range
        self._c = min(max(float(capacity), low), high)
        self._sxy = 0.0
        self._sxx = 0.0
        self._state = self.model.initial_state()
        self._y_model = float(self.model.rest_angle_deg)
        self._rest = self._y_model

    @property
    def capacity(self) -> float:
        """Return the current estimate c (-)."""
        return self._c

    def update(self, pw_us: float, angle_deg: float) -> CapacityEstimate:
        """
        Take one sample: a pulse width and the angle it produced.

        ``pw_us`` is the pulse width delivered over the last period (us) and
        ``angle_deg`` the angle measured at its end (deg).

        A non-finite input is skipped (the model still advances with 0 us for a NaN
        pulse width).
        """
        pw = pw_us if math.isfinite(pw_us) and pw_us >= 0.0 else 0.0
        previous = self._y_model
        self._state, y_model = self.model.step(self._state, pw)
        self._y_model = y_model
        s = self.settings
        rate = abs(y_model - previous) / self.period_s
        above = y_model - self._rest
        informative = (math.isfinite(angle_deg) and above >= s.min_angle_deg
                       and rate <= s.max_rate_dps)
        self._sxy *= self._forget
        self._sxx *= self._forget
        low, high = s.capacity_range
        if informative:
            self._sxy += (angle_deg - self._rest) * above
            self._sxx += above * above
            weight = s.prior_weight * above * above
            estimate = (self._sxy + weight * self._prior()) / (self._sxx + weight)
            self._c = min(max(estimate, low), high)
        elif above < s.min_angle_deg:
            self._c = 1.0 + (self._c - 1.0) * self._relax  # recovery at rest
        return CapacityEstimate(self._c, y_model, informative, self._sxx)

    def _prior(self) -> float:
        return self._c


class FatigueState(enum.Enum):
    """The fatigue policy's state (see the module docstring)."""

    OK = 'ok'
    WARN = 'warn'
    UNREACHABLE = 'unreachable'
    RAMP_DOWN = 'ramp_down'
    DISARM = 'disarm'


@dataclass(frozen=True)
class FatigueSettings:
    """Settings of the predictor and the policy (see the module docstring)."""

    warn_s: float = 30.0
    trend_s: float = 30.0
    near_max_fraction: float = 0.95
    near_max_s: float = 3.0
    tolerance_deg: float = 1.5
    saturation_s: float = 2.0
    rampdown_after_s: float = 10.0
    rampdown_s: float = 3.0
    repeat_s: float = 10.0

    def __post_init__(self) -> None:
        """Check the ranges."""
        in_range('fatigue.warn_s', self.warn_s, 0.0, 3600.0, unit='s')
        in_range('fatigue.trend_s', self.trend_s, 5.0, 600.0, unit='s')
        in_range('fatigue.near_max_fraction', self.near_max_fraction, 0.5, 1.0)
        in_range('fatigue.near_max_s', self.near_max_s, 0.0, 600.0, unit='s')
        in_range('fatigue.tolerance_deg', self.tolerance_deg, 0.1, 30.0, unit='deg')
        in_range('fatigue.saturation_s', self.saturation_s, 0.1, 600.0, unit='s')
        in_range('fatigue.rampdown_after_s', self.rampdown_after_s, 0.0, 3600.0, unit='s')
        in_range('fatigue.rampdown_s', self.rampdown_s, 0.0, 60.0, unit='s')
        in_range('fatigue.repeat_s', self.repeat_s, 1.0, 3600.0, unit='s')


@dataclass(frozen=True, slots=True)
class FatigueStatus:
    """
    The policy's verdict for one step.

    ``ceiling_us`` is the largest command allowed now (pw_max unless ramping down;
    0 in DISARM); ``time_left_s`` the predicted time until the target becomes
    unreachable (inf if c does not fall, 0 once unreachable); ``message`` is a log
    line when one is due ('' otherwise) at ``level`` ('warn' or 'error').
    """

    state: FatigueState
    capacity: float
    needed: float
    time_left_s: float
    ceiling_us: float
    message: str = ''
    level: str = ''


class FatigueMonitor:
    """
    The unreachable-target predictor and the ramp-down-and-disarm policy.

    :param model: the identified Wiener model (its static curve at pw_max).
    :param pw_max_us: the stimulation ceiling (us).
    :param settings: the policy's settings.
    """

    def __init__(self, model: WienerModel, pw_max_us: float,
                 settings: FatigueSettings = FatigueSettings()) -> None:
        """Start in OK."""
        self.model = model
        self.pw_max_us = in_range('pw_max_us', pw_max_us, 0.0, 350.0, unit='us', low_open=True)
        self.settings = settings
        self._rest = float(model.rest_angle_deg)
        self._top = float(model.static_curve(self.pw_max_us))
        self.reset()

    def reset(self) -> None:
        """Back to OK with no history (a disarm, a new profile)."""
        self.state = FatigueState.OK
        self._trend: deque = deque()
        self._near_since: float | None = None
        self._short_since: float | None = None
        self._fine_since: float | None = None
        self._unreachable_at: float | None = None
        self._ramp_start: float | None = None
        self._ramp_from = self.pw_max_us
        self._last_message_t = -math.inf
        self._last_kind = ''

    def needed_capacity(self, reference_deg: float) -> float:
        """Return the capacity the model needs to hold ``reference_deg`` at pw_max (-)."""
        span = self._top - self._rest
        if span <= 0.0:
            return math.inf
        return max(0.0, (reference_deg - self._rest) / span)

    def time_left_s(self, now_s: float, capacity: float, needed: float) -> float:
        """Return the predicted time (s) until ``capacity`` falls to ``needed`` (inf: never)."""
        if capacity <= needed:
            return 0.0
        slope = self._slope(now_s)
        if not slope < 0.0:
            return math.inf
        return (capacity - needed) / -slope

    def _slope(self, now_s: float) -> float:
        points = [(t, c) for t, c in self._trend if t >= now_s - self.settings.trend_s]
        if len(points) < 5 or points[-1][0] - points[0][0] < 0.5 * self.settings.trend_s:
            return math.nan
        n = len(points)
        mt = sum(t for t, _ in points) / n
        mc = sum(c for _, c in points) / n
        stt = sum((t - mt) ** 2 for t, _ in points)
        return sum((t - mt) * (c - mc) for t, c in points) / stt if stt > 0.0 else math.nan

    def _remember(self, now_s: float, capacity: float) -> None:
        if not self._trend or now_s - self._trend[-1][0] >= 1.0:
            self._trend.append((now_s, capacity))
        while self._trend and self._trend[0][0] < now_s - 2.0 * self.settings.trend_s:
            self._trend.popleft()

    def update(self, now_s: float, reference_deg: float, angle_deg: float, command_us: float,
               capacity: float) -> FatigueStatus:
        """
        Advance the policy by one control step.

        :param now_s: the caller's steady clock (s).
        :param reference_deg: the target now (deg); 0 deg is rest (never unreachable).
        :param angle_deg: the measured angle (deg).
        :param command_us: the command of this step before the ceiling (us).
        :param capacity: the current capacity estimate (-).
        """
        s = self.settings
        self._remember(now_s, capacity)
        needed = self.needed_capacity(reference_deg) if reference_deg > 0.0 else 0.0
        left = self.time_left_s(now_s, capacity, needed) if reference_deg > 0.0 else math.inf
        if self.state in (FatigueState.RAMP_DOWN, FatigueState.DISARM):
            return self._ramping(now_s, capacity, needed)
        saturated = command_us >= self.pw_max_us - 0.5
        short = math.isfinite(angle_deg) and reference_deg - angle_deg > s.tolerance_deg
        self._short_since = _since(self._short_since, saturated and short, now_s)
        self._near_since = _since(self._near_since, reference_deg > 0.0 and command_us
                                  >= s.near_max_fraction * self.pw_max_us, now_s)
        if self.state == FatigueState.UNREACHABLE:
            close = math.isfinite(angle_deg) and reference_deg - angle_deg <= s.tolerance_deg
            fine = reference_deg <= 0.0 or close
            self._fine_since = _since(self._fine_since, fine, now_s)
            if self._fine_since is not None and now_s - self._fine_since >= s.saturation_s:
                self.state = FatigueState.OK
                self._unreachable_at = None
                return self._status(now_s, capacity, needed, left, 'warn',
                                    f'target {reference_deg:.1f} deg reachable again')
            assert self._unreachable_at is not None
            if now_s - self._unreachable_at >= s.rampdown_after_s:
                self.state = FatigueState.RAMP_DOWN
                self._ramp_start = now_s
                self._ramp_from = min(command_us, self.pw_max_us)
                return self._ramping(now_s, capacity, needed, announce=True)
            remaining = s.rampdown_after_s - (now_s - self._unreachable_at)
            return self._status(now_s, capacity, needed, 0.0, 'error', (
                f'target {reference_deg:.1f} deg unreachable: pulse width at pw_max '
                f'{self.pw_max_us:g} us, angle {angle_deg:.1f} deg; ramping down and '
                f'disarming in {remaining:.0f} s unless it is reached'), kind='unreachable')
        if self._short_since is not None and now_s - self._short_since >= s.saturation_s:
            self.state = FatigueState.UNREACHABLE
            self._unreachable_at = now_s
            self._fine_since = None
            return self._status(now_s, capacity, needed, 0.0, 'error', (
                f'target {reference_deg:.1f} deg unreachable: pulse width at pw_max '
                f'{self.pw_max_us:g} us for {s.saturation_s:g} s, angle {angle_deg:.1f} deg '
                f'(capacity {capacity:.2f}, needed {needed:.2f}); ramping down and disarming '
                f'in {s.rampdown_after_s:g} s unless it is reached'), force=True,
                kind='unreachable')
        near = self._near_since is not None and now_s - self._near_since >= s.near_max_s
        if left <= s.warn_s or near:
            self.state = FatigueState.WARN
            why = (f'about {left:.0f} s left' if math.isfinite(left) and left > 0.0
                   else 'the pulse width is near pw_max')
            return self._status(now_s, capacity, needed, left, 'warn', (
                f'fatigue: {why} before {reference_deg:.1f} deg becomes unreachable at pw_max '
                f'{self.pw_max_us:g} us (capacity {capacity:.2f}, needed {needed:.2f})'),
                kind='warn')
        self.state = FatigueState.OK
        return self._status(now_s, capacity, needed, left, '', '', kind='')

    def _ramping(self, now_s: float, capacity: float, needed: float,
                 announce: bool = False) -> FatigueStatus:
        s = self.settings
        assert self._ramp_start is not None
        elapsed = now_s - self._ramp_start
        fraction = 1.0 if s.rampdown_s <= 0.0 else min(1.0, elapsed / s.rampdown_s)
        ceiling = self._ramp_from * (1.0 - fraction)
        if fraction >= 1.0:
            if self.state != FatigueState.DISARM:
                self.state = FatigueState.DISARM
                return FatigueStatus(self.state, capacity, needed, 0.0, 0.0,
                                     'fatigue: ramp-down done: 0 us, disarming', 'error')
            return FatigueStatus(self.state, capacity, needed, 0.0, 0.0)
        message = (f'fatigue: target unreachable for {s.rampdown_after_s:g} s: ramping the '
                   f'pulse width down from {self._ramp_from:.0f} us to 0 over '
                   f'{s.rampdown_s:g} s, then disarming') if announce else ''
        return FatigueStatus(self.state, capacity, needed, 0.0, ceiling, message,
                             'error' if message else '')

    def _status(self, now_s: float, capacity: float, needed: float, left: float, level: str,
                message: str, force: bool = False, kind: str = 'note') -> FatigueStatus:
        """Return the status; a message is due once per kind, then every ``repeat_s``."""
        due = bool(message) and (force or kind == 'note' or kind != self._last_kind
                                 or now_s - self._last_message_t >= self.settings.repeat_s)
        if due:
            self._last_message_t = now_s
        self._last_kind = kind if message else ''
        return FatigueStatus(self.state, capacity, needed, left, self.pw_max_us,
                             message if due else '', level if due else '')


def _since(start: float | None, condition: bool, now_s: float) -> float | None:
    """Return when ``condition`` began to hold (None if it does not hold now)."""
    if not condition:
        return None
    return now_s if start is None else start
