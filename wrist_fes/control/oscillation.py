# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The run-time oscillation guard: sustained oscillation or a growing error while control runs.

Fed the tracking error e = reference - angle (deg) at every active control step:

* **oscillation**: the error crosses a hysteresis band: it counts one sign change
  each time it goes from above +A to below -A or back (A =
  ``oscillation.amplitude_deg``). ``oscillation.sign_changes`` sign changes
  within ``oscillation.window_s`` are an oscillation of at least A deg
  amplitude. Tremor (hundredths of a degree), sensor noise and a well-damped
  step (one crossing at most) never cross a band of a degree or more
  repeatedly.
* **growing error**: with the reference unchanged for the whole window, |e|
  rose by ``oscillation.growth_deg`` above its smallest value within the window
  (the wrist runs away from the reference: a wrong-sign loop, a limb pushed off
  by the controller).

The first event asks for a gain reduction (every PID gain times
``oscillation.gain_factor``); any later event asks to stop stimulation. The
escalation is never undone within a run: the reduced gains stay, and after a
stop the next event stops again. Pure and time-injected (the caller's steady
clock, s).
"""

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass
import enum
import math
from typing import Any

from wrist_fes.errors import ConfigError


class Action(enum.Enum):
    """What the guard asks of the controller after an event."""

    NONE = 'none'
    REDUCE_GAINS = 'reduce gains'
    STOP = 'stop stimulation'


@dataclass(frozen=True)
class OscillationSettings:
    """
    The guard's parameters (the subject file's ``oscillation.*`` keys).

    :param window_s: detection window (s), 0.5 to 20.
    :param amplitude_deg: hysteresis half-band A (deg), 0.2 to 20.
    :param sign_changes: sign changes within the window that make an oscillation, 2 to 20.
    :param growth_deg: rise of |e| within the window that makes a growing error (deg),
        1 to 60.
    :param gain_factor: the gain reduction of the first event, 0.1 to 0.9 (-).
    """

    window_s: float = 3.0
    amplitude_deg: float = 1.5
    sign_changes: int = 4
    growth_deg: float = 8.0
    gain_factor: float = 0.5

    def __post_init__(self) -> None:
        """Check every field's range; the message names the field and the range."""
        checks = (('window_s', 0.5, 20.0, 's'), ('amplitude_deg', 0.2, 20.0, 'deg'),
                  ('growth_deg', 1.0, 60.0, 'deg'), ('gain_factor', 0.1, 0.9, '-'))
        for name, low, high, unit in checks:
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, (int, float)) \
                    or not (math.isfinite(value) and low <= value <= high):
                raise ConfigError(f'oscillation.{name}={value!r} is out of range: allowed '
                                  f'{low:g} to {high:g} {unit}')
            object.__setattr__(self, name, float(value))
        count = self.sign_changes
        if isinstance(count, bool) or not isinstance(count, int) or not 2 <= count <= 20:
            raise ConfigError(f'oscillation.sign_changes={count!r} is out of range: allowed '
                              'an integer 2 to 20')

    @classmethod
    def from_values(cls, values: Mapping[str, Any]) -> 'OscillationSettings':
        """Build the settings from a subject's flat dotted values (``oscillation.*``)."""
        return cls(window_s=values['oscillation.window_s'],
                   amplitude_deg=values['oscillation.amplitude_deg'],
                   sign_changes=values['oscillation.sign_changes'],
                   growth_deg=values['oscillation.growth_deg'],
                   gain_factor=values['oscillation.gain_factor'])


@dataclass(frozen=True, slots=True)
class Event:
    """One detection: what was seen (for the log) and what to do."""

    action: Action
    kind: str  # 'oscillation' | 'growing error'
    detail: str


NO_EVENT = Event(Action.NONE, '', '')


class OscillationGuard:
    """
    Watches the tracking error for sustained oscillation or growth (module docstring).

    :param settings: thresholds and the gain factor.
    """

    def __init__(self, settings: OscillationSettings = OscillationSettings()) -> None:
        """Start with no history and no event so far."""
        self.settings = settings
        self.events = 0
        self.reset()

    def reset(self) -> None:
        """Forget the error history (control stopped, or a new reference)."""
        self._side = 0
        self._flips: deque = deque()
        self._errors: deque = deque()
        self._reference: float | None = None
        self._reference_since = math.nan

    def update(self, now_s: float, reference_deg: float, error_deg: float) -> Event:
        """
        Take one active control step's error; return the event it completes, if any.

        :param now_s: steady clock (s), non-decreasing.
        :param reference_deg: the reference in force (deg).
        :param error_deg: reference - measured angle (deg), finite.
        """
        s = self.settings
        if self._reference != reference_deg:
            self._reference, self._reference_since = reference_deg, now_s
            self._errors.clear()
        self._count_sign_change(now_s, error_deg)
        self._errors.append((now_s, abs(error_deg)))
        while self._errors and self._errors[0][0] < now_s - s.window_s:
            self._errors.popleft()
        if len(self._flips) >= s.sign_changes:
            return self._event('oscillation', f'{len(self._flips)} error sign changes beyond '
                               f'+-{s.amplitude_deg:g} deg within {s.window_s:g} s')
        if now_s - self._reference_since >= s.window_s:
            smallest = min(value for _, value in self._errors)
            if abs(error_deg) - smallest >= s.growth_deg:
                return self._event('growing error', f'|error| grew from {smallest:.1f} to '
                                   f'{abs(error_deg):.1f} deg within {s.window_s:g} s at a '
                                   f'constant reference of {reference_deg:g} deg')
        return NO_EVENT

    def _count_sign_change(self, now_s: float, error_deg: float) -> None:
        band = self.settings.amplitude_deg
        side = 1 if error_deg > band else (-1 if error_deg < -band else 0)
        if side and side != self._side:
            if self._side:
                self._flips.append(now_s)
            self._side = side
        while self._flips and self._flips[0] < now_s - self.settings.window_s:
            self._flips.popleft()

    def _event(self, kind: str, detail: str) -> Event:
        self.events += 1
        self._flips.clear()
        self._errors.clear()
        self._reference = None
        action = Action.REDUCE_GAINS if self.events == 1 else Action.STOP
        return Event(action, kind, detail)
