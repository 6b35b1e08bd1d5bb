# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The controller's guard: when the output must be 0 us, and when control may resume.

Causes are a :class:`Cause` enum; the sentence for the log and the diagnostics is
formatted separately (:func:`describe`) from the values the guard saw, so callers
compare kinds of cause, never sentences.
"""

from dataclasses import dataclass
import enum
import math

from wrist_fes.errors import ConfigError


class Cause(enum.Enum):
    """Why the output is 0 us. ``waiting`` causes are normal states, the rest faults."""

    NO_ANGLE = 'no angle received yet'
    STALE = 'feedback stale'
    NOT_FINITE = 'angle not finite'
    OVER_LIMIT = 'angle above the safety limit'
    NOT_ARMED = 'stimulator not armed'
    NO_REFERENCE = 'no reference yet'
    OSCILLATION = 'oscillation guard'
    CONTROLLER = 'controller output invalid'
    FATIGUE = 'target unreachable: ramped down (fatigue)'

    @property
    def waiting(self) -> bool:
        """Return True for the causes that are a normal wait (no angle yet, not armed, ...)."""
        return self in WAIT_CAUSES

    @property
    def fault(self) -> bool:
        """Return True for the causes that are faults (log an error, request a disarm)."""
        return not self.waiting


WAIT_CAUSES = frozenset({Cause.NO_ANGLE, Cause.NOT_ARMED, Cause.NO_REFERENCE})


@dataclass(frozen=True, slots=True)
class Observation:
    """What the guard saw when it judged: the angle's age (s) and value (deg), or NaN."""

    age_s: float = math.nan
    angle_deg: float = math.nan
    detail: str = ''


def describe(cause: Cause, seen: Observation, feedback_timeout_s: float,
             angle_max_deg: float) -> str:
    """Return the log and diagnostics sentence for ``cause`` (units in the text)."""
    if cause is Cause.STALE:
        return (f'feedback stale: newest angle is {seen.age_s:.3f} s old (timeout '
                f'{feedback_timeout_s:.3f} s)')
    if cause is Cause.NOT_FINITE:
        return f'angle {seen.angle_deg!r} deg is not finite'
    if cause is Cause.OVER_LIMIT:
        return (f'angle {seen.angle_deg:.1f} deg above the safety limit '
                f'safety.angle_max_deg={angle_max_deg:g} deg')
    if seen.detail:
        return f'{cause.value}: {seen.detail}'
    return cause.value


@dataclass(frozen=True, slots=True)
class GuardStatus:
    """
    The guard's verdict: may the controller run, and if not, why.

    ``cause`` is the condition present now (None if none); ``latched`` is the
    cause the guard still waits out (a new reference is needed) after it cleared;
    ``reason`` is the sentence for the log ('' while active).
    """

    active: bool
    reason: str
    cause: Cause | None
    latched: Cause | None = None

    @property
    def kind(self) -> tuple[bool, Cause | None, Cause | None]:
        """Return what a log line depends on: (active, cause, latched), no numbers."""
        return self.active, self.cause, self.latched


class Guard:
    """
    Decides when the output must be 0 us and when control may resume.

    Causes (first one present wins): no angle received yet, stale feedback (newest
    angle older than the timeout), a non-finite angle, angle above the safety
    limit, not armed, no reference yet; and the faults reported from outside
    (:meth:`trip`: oscillation, an invalid controller output). Once a cause appears
    the guard latches and resumes only on a reference message that arrives after
    the cause began (for the waiting causes: no angle yet, not armed, no reference)
    or after it cleared (for the faults). So after a disarm the controller resumes
    on the next arm plus a reference, in either order (the bridge's ``stim/armed``
    and the operator's reference travel on different topics); after a fault a
    reference sent while the fault lasted does not count. Every finite reference
    message counts as new (the node drops non-finite ones).

    :param feedback_timeout_s: largest allowed angle age (s), > 0.
    :param angle_max_deg: flexion above this stops stimulation (deg).
    """

    def __init__(self, feedback_timeout_s: float, angle_max_deg: float) -> None:
        """Start latched on "no reference yet"."""
        for name, value in (('feedback_timeout_s', feedback_timeout_s),
                            ('angle_max_deg', angle_max_deg)):
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
                raise ConfigError(f'{name}={value!r} is out of range: allowed a finite '
                                  'number > 0')
        self.feedback_timeout_s = float(feedback_timeout_s)
        self.angle_max_deg = float(angle_max_deg)
        self._references = 0
        self._references_at_cause = 0
        self._latched: Cause | None = Cause.NO_REFERENCE
        self._latched_text = Cause.NO_REFERENCE.value
        self._tripped: tuple[Cause, str] | None = None

    @property
    def references_received(self) -> int:
        """Return how many reference messages arrived."""
        return self._references

    def reference_received(self) -> None:
        """Record the arrival of a (finite) reference message."""
        self._references += 1

    def trip(self, cause: Cause, detail: str = '') -> None:
        """
        Latch an external fault (oscillation, bad controller output) now.

        It counts as present at the next :meth:`check` only, then as cleared: control
        resumes on a reference that arrives after the trip.

        :raises ConfigError: for a waiting cause (those come from the inputs only).
        """
        if cause.waiting:
            raise ConfigError(f'cause {cause.name} is a waiting cause: allowed a fault')
        self._tripped = (cause, detail)

    def present(self, now_s: float, angle_deg: float | None, angle_time_s: float | None,
                armed: bool) -> tuple[Cause | None, Observation]:
        """Return the first input cause present now (None if none) and what was seen."""
        if angle_deg is None or angle_time_s is None:
            return Cause.NO_ANGLE, Observation()
        seen = Observation(age_s=now_s - angle_time_s, angle_deg=angle_deg)
        if not seen.age_s <= self.feedback_timeout_s:
            return Cause.STALE, seen
        if not math.isfinite(angle_deg):
            return Cause.NOT_FINITE, seen
        if angle_deg > self.angle_max_deg:
            return Cause.OVER_LIMIT, seen
        if not armed:
            return Cause.NOT_ARMED, seen
        if self._references == 0:
            return Cause.NO_REFERENCE, seen
        return None, seen

    def cause(self, now_s: float, angle_deg: float | None, angle_time_s: float | None,
              armed: bool) -> Cause | None:
        """Return the first input cause present now, None if none."""
        return self.present(now_s, angle_deg, angle_time_s, armed)[0]

    def describe(self, cause: Cause, seen: Observation) -> str:
        """Return the sentence for ``cause`` with this guard's limits."""
        return describe(cause, seen, self.feedback_timeout_s, self.angle_max_deg)

    def check(self, now_s: float, angle_deg: float | None, angle_time_s: float | None,
              armed: bool) -> GuardStatus:
        """
        Return the verdict now; latch on a cause, release on a later reference.

        :param now_s: the node's steady clock (s).
        :param angle_deg: newest measured angle (deg) or None.
        :param angle_time_s: when it arrived, same clock (s), or None.
        :param armed: the bridge reports armed.
        """
        cause, seen = self.present(now_s, angle_deg, angle_time_s, armed)
        if self._tripped is not None and (cause is None or cause.waiting):
            cause, detail = self._tripped
            seen = Observation(seen.age_s, seen.angle_deg, detail)
        self._tripped = None
        if cause is not None:
            if cause.fault or not (self._latched is not None and self._latched.waiting):
                self._references_at_cause = self._references
            text = self.describe(cause, seen)
            self._latched, self._latched_text = cause, text
            return GuardStatus(False, text, cause)
        if self._latched is not None:
            if self._references > self._references_at_cause:
                self._latched = None
            else:
                return GuardStatus(False, f'waiting for a new reference after: '
                                   f'{self._latched_text}', None, self._latched)
        return GuardStatus(True, '', None)
