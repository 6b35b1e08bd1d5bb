# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Playing a reference profile in time: start, pause, stop, progress (time injected, s).

The ``reference_profile`` node calls :meth:`ProfilePlayer.tick` at the control
rate with its steady clock and publishes what it returns. Profile time advances
with the clock while running (a late tick does not stretch the profile), stands
still while paused (the reference holds its value), and the profile ends with
one 0 deg sample (rest) in state ``DONE``. ``STOPPED`` also sends 0 deg once.

States: ``IDLE`` (a profile loaded, not started) -> ``RUNNING`` <-> ``PAUSED`` ->
``DONE`` or ``STOPPED`` (start again: from the beginning). Loading a profile is
refused while one runs or is paused (stop it first); a disarm while running
pauses (:meth:`ProfilePlayer.disarmed`), so the profile never runs on without the
wrist.
"""

from dataclasses import dataclass
import enum

from wrist_fes.control.profiles import CheckedProfile, Lookahead
from wrist_fes.errors import ProfileError


class PlayerState(enum.Enum):
    """Where the player is; the value is the code on the progress topic."""

    IDLE = 0
    RUNNING = 1
    PAUSED = 2
    DONE = 3
    STOPPED = 4


@dataclass(frozen=True, slots=True)
class Tick:
    """
    What to publish now: the reference and what lies ahead, and the progress.

    ``publish`` is False when nothing is due (idle, or after the closing 0 deg);
    ``section`` is the index of the current section in the profile's sections
    (-1 outside); ``repetition`` its repetition number (0 outside one).
    """

    publish: bool
    state: PlayerState
    elapsed_s: float
    reference_deg: float
    lookahead: Lookahead
    section: int
    repetition: int


class ProfilePlayer:
    """
    Plays one :class:`~wrist_fes.control.profiles.CheckedProfile` (see the module docstring).

    :param preview_samples: how many references ahead each tick carries.
    """

    def __init__(self, preview_samples: int = 25) -> None:
        """Start without a profile."""
        if isinstance(preview_samples, bool) or not isinstance(preview_samples, int) \
                or not 1 <= preview_samples <= 500:
            raise ProfileError(f'preview_samples={preview_samples!r} is out of range: allowed '
                               '1 to 500')
        self.preview_samples = preview_samples
        self.checked: CheckedProfile | None = None
        self.state = PlayerState.IDLE
        self._elapsed = 0.0
        self._resumed_at = 0.0
        self._closing = False

    @property
    def repetitions(self) -> int:
        """Return the number of repetitions of the loaded profile (0 if none)."""
        if self.checked is None:
            return 0
        return sum(1 for s in self.checked.sections if s.repetition is not None)

    def load(self, checked: CheckedProfile) -> None:
        """
        Load a checked profile (state ``IDLE``).

        :raises ProfileError: while a profile is running or paused.
        """
        if self.state in (PlayerState.RUNNING, PlayerState.PAUSED):
            raise ProfileError(f'a profile is {self.state.name.lower()}: stop it before '
                               'loading another')
        self.checked = checked
        self.state = PlayerState.IDLE
        self._elapsed = 0.0
        self._closing = False

    def elapsed_s(self, now_s: float) -> float:
        """Return the profile time (s) at ``now_s``."""
        if self.state == PlayerState.RUNNING:
            return self._elapsed + max(0.0, now_s - self._resumed_at)
        return self._elapsed

    def start(self, now_s: float) -> str:
        """
        Start (from the beginning) or resume a paused profile; return what happened.

        :raises ProfileError: without a profile, or if it is already running.
        """
        if self.checked is None:
            raise ProfileError('no profile loaded: set the parameter profile first')
        if self.state == PlayerState.RUNNING:
            raise ProfileError('the profile is already running')
        resumed = self.state == PlayerState.PAUSED
        if not resumed:
            self._elapsed = 0.0
        self._resumed_at = now_s
        self.state = PlayerState.RUNNING
        self._closing = False
        where = f' at {self._elapsed:.2f} s' if resumed else ''
        return (f'{"resumed" if resumed else "started"} {self.checked.profile.kind} profile '
                f'of {self.checked.duration_s:.2f} s{where}')

    def pause(self, now_s: float) -> str:
        """
        Pause a running profile (the reference holds its value); return what happened.

        :raises ProfileError: unless running.
        """
        if self.state != PlayerState.RUNNING:
            raise ProfileError(f'nothing to pause: the profile is {self.state.name.lower()}')
        self._elapsed = self.elapsed_s(now_s)
        self.state = PlayerState.PAUSED
        return f'paused at {self._elapsed:.2f} s'

    def disarmed(self, now_s: float) -> str:
        """Pause a running profile because the stimulator disarmed; '' if it was not running."""
        if self.state != PlayerState.RUNNING:
            return ''
        return self.pause(now_s) + ': the stimulator disarmed (start resumes)'

    def stop(self, now_s: float) -> str:
        """Stop: the next tick sends 0 deg once; return what happened."""
        if self.state not in (PlayerState.RUNNING, PlayerState.PAUSED):
            return f'nothing to stop: the profile is {self.state.name.lower()}'
        self._elapsed = self.elapsed_s(now_s)
        self.state = PlayerState.STOPPED
        self._closing = True
        return f'stopped at {self._elapsed:.2f} s: reference 0 deg'

    def tick(self, now_s: float) -> Tick:
        """Return what to publish at ``now_s`` (see :class:`Tick`)."""
        checked = self.checked
        if checked is None or self.state == PlayerState.IDLE:
            return Tick(False, self.state, 0.0, 0.0, Lookahead((0.0,)), -1, 0)
        t = self.elapsed_s(now_s)
        if self.state == PlayerState.RUNNING and t >= checked.duration_s:
            self.state = PlayerState.DONE
            self._elapsed = checked.duration_s
            self._closing = True
            t = checked.duration_s
        if self.state in (PlayerState.DONE, PlayerState.STOPPED):
            due = self._closing
            self._closing = False
            return Tick(due, self.state, t, 0.0, Lookahead((0.0,)), -1, 0)
        ahead = checked.lookahead(t, self.preview_samples)
        if self.state == PlayerState.PAUSED:  # hold: no preview of a future that waits
            ahead = Lookahead((ahead.values_deg[0],))
        index = checked.section_index(t)
        repetition = (checked.sections[index].repetition or 0) if index >= 0 else 0
        return Tick(True, self.state, t, ahead.values_deg[0], ahead, index, repetition)
