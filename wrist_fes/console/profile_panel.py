# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The console's reference-profile panel: ready profiles, the player as seen, allowed actions.

Pure and time injected (host monotonic s). The ``reference_profile`` node plays a
profile on ``wrist/reference``; the console loads one of :data:`READY_PROFILES` into
it (its live ``profile`` parameter) and calls its start / pause / stop services.
What the console knows of the node comes from its topics: ``reference_profile/progress``
(state, elapsed and total time, repetition), ``reference_profile/profile`` (the loaded
profile and the node's clamp warning) and its ``diagnostics`` status.

* :func:`profile_actions`: which of load / start / pause / stop the operator may ask
  for in a state, or why not (the node checks again and may still refuse).
* :func:`reference_block`: why a typed reference must not be sent now (a profile
  runs or is paused: two writers of ``wrist/reference`` would fight), or ''.
* :class:`ProfilePanel`: the newest progress and profile description, presence.
"""

from dataclasses import dataclass
import json
import math

from wrist_fes.control.player import PlayerState
from wrist_fes.control.profiles import MinimumJerk, Move, Profile, Repeat, Sequence, Sine, Step

STALE_S = 3.0  # no message from the node for this long: it is not running, s
ACTIONS = ('load', 'start', 'pause', 'stop')
ACTIVE = (PlayerState.RUNNING, PlayerState.PAUSED)
NOT_RUNNING = ('the reference_profile node is not running (start it with `ros2 run wrist_fes '
               'reference_profile --ros-args --params-file SUBJECT.yaml`)')


@dataclass(frozen=True)
class ReadyProfile:
    """One profile the page offers: its name, what it is, its JSON description."""

    name: str
    title: str
    profile: Profile

    def text(self) -> str:
        """Return the JSON text for the node's ``profile`` parameter."""
        return json.dumps(self.profile.to_dict())

    def to_page(self) -> dict:
        """Return what the page lists: name, title, duration (s), highest value (deg)."""
        peak = float(self.profile.values(_sample_times(self.profile.duration_s)).max())
        return {'name': self.name, 'title': self.title,
                'duration_s': round(self.profile.duration_s, 2), 'peak_deg': round(peak, 2)}


def _sample_times(duration_s: float, period_s: float = 0.02) -> list[float]:
    n = int(math.floor(duration_s / period_s + 1e-9)) + 1
    return [k * period_s for k in range(n)]


def _ready() -> tuple[ReadyProfile, ...]:
    reach = MinimumJerk(0.0, (Move(40.0, 1.0, 0.5), Move(0.0, 1.0, 0.5)))
    sine = Sequence((MinimumJerk(0.0, (Move(30.0, 2.0, 1.0),)), Sine(30.0, 12.0, 0.25, 32.0),
                     MinimumJerk(30.0, (Move(0.0, 1.5, 0.5),))))
    return (
        ReadyProfile('step', 'step: 30 deg for 10 s', Step(30.0, 10.0)),
        ReadyProfile('sine', 'sine 30 +- 12 deg at 0.25 Hz for 32 s (minimum-jerk lead-in '
                     'from 0 deg and back)', sine),
        ReadyProfile('reach', 'minimum-jerk reach 0 -> 40 -> 0 deg (1 s moves, 0.5 s holds), '
                     '5 repetitions with 2 s rests', Repeat(reach, 5, 2.0)),
    )


READY_PROFILES = _ready()
READY_BY_NAME = {p.name: p for p in READY_PROFILES}


def ready_profile(name: object) -> tuple[ReadyProfile | None, str]:
    """Return the ready profile called ``name``, or None and the reason it is refused."""
    if not isinstance(name, str) or name not in READY_BY_NAME:
        return None, (f'profile {name!r} is not one of the ready profiles: allowed '
                      + ', '.join(READY_BY_NAME))
    return READY_BY_NAME[name], ''


def profile_actions(present: bool, state: PlayerState | None, loaded: bool,
                    armed: bool | None) -> dict[str, str]:
    """
    Return, for each of :data:`ACTIONS`, '' if the page may ask for it now, else why not.

    :param present: the node is running (a message from it within :data:`STALE_S`).
    :param state: the player's state (None: not known yet).
    :param loaded: the node holds a profile.
    :param armed: ``stim/armed`` (a profile starts only on an armed stimulator).
    """
    if not present:
        return {action: NOT_RUNNING for action in ACTIONS}
    name = state.name.lower() if state is not None else 'in an unknown state'
    active = state in ACTIVE
    why = {'load': f'a profile is {name}: stop it before loading another' if active else ''}
    if not loaded:
        why['start'] = 'no profile loaded: load one first'
    elif state == PlayerState.RUNNING:
        why['start'] = 'the profile is already running'
    elif armed is not True:
        why['start'] = ('the stimulator is not armed: arm first (a profile played disarmed '
                        'moves nothing)')
    else:
        why['start'] = ''
    running = state == PlayerState.RUNNING
    why['pause'] = '' if running else f'nothing to pause: the profile is {name}'
    why['stop'] = '' if active else f'nothing to stop: the profile is {name}'
    return why


def reference_block(present: bool, state: PlayerState | None, elapsed_s: float = math.nan
                    ) -> str:
    """Return why a typed reference must not be sent now ('' if it may be)."""
    if not present or state not in ACTIVE:
        return ''
    at = f' at {elapsed_s:.1f} s' if math.isfinite(elapsed_s) else ''
    return (f'a reference profile is {state.name.lower()}{at} on reference_profile: stop it '
            'first (two writers of wrist/reference would fight)')


@dataclass(frozen=True)
class LoadedProfile:
    """The profile the node holds, as it describes it (``reference_profile/profile``)."""

    kind: str
    key: str
    duration_s: float
    peak_deg: float
    warning: str
    name: str  # the ready profile it is, '' if another

    @classmethod
    def from_json(cls, text: str) -> 'LoadedProfile':
        """
        Parse the node's description.

        :raises ValueError: naming what is missing or not JSON.
        """
        try:
            info = json.loads(text)
            kind = str(info['profile']['kind'])
            key = str(info['key'])
            duration = float(info['duration_s'])
            peak = float(info['peak_deg'])
            warning = str(info.get('warning', ''))
        except (TypeError, KeyError, ValueError) as err:
            raise ValueError(f'reference_profile/profile {text!r:.80} is not a profile '
                             f'description: {err!r}') from None
        name = next((p.name for p in READY_PROFILES if p.profile.key() == key), '')
        return cls(kind, key, duration, peak, warning, name)


@dataclass(frozen=True)
class Progress:
    """One ``reference_profile/progress`` message (times in s, reference in deg)."""

    state: PlayerState
    elapsed_s: float
    duration_s: float
    repetition: int
    repetitions: int
    reference_deg: float
    received: float

    @classmethod
    def from_values(cls, values: dict[str, float], received: float) -> 'Progress':
        """
        Build from the labelled values of the message.

        :raises ValueError: for a missing field or an unknown state code.
        """
        try:
            state = PlayerState(int(values['state']))
            return cls(state, float(values['elapsed_s']), float(values['duration_s']),
                       int(values.get('repetition', 0)), int(values.get('repetitions', 0)),
                       float(values.get('reference_deg', math.nan)), received)
        except (KeyError, ValueError, TypeError) as err:
            raise ValueError(f'reference_profile/progress {values!r}: {err!r}') from None


STATE_BY_NAME = {s.name.lower(): s for s in PlayerState}


class ProfilePanel:
    """What the console knows of the ``reference_profile`` node (see the module docstring)."""

    def __init__(self, stale_s: float = STALE_S) -> None:
        self.stale_s = stale_s
        self.progress: Progress | None = None
        self.loaded: LoadedProfile | None = None
        self._profile_received = -math.inf
        self._status: tuple[PlayerState | None, float] = (None, -math.inf)

    def set_progress(self, values: dict[str, float], now: float) -> None:
        """Record a progress message (ValueError if it is malformed)."""
        self.progress = Progress.from_values(values, now)

    def set_profile(self, text: str, now: float) -> None:
        """Record the node's profile description (ValueError if it is malformed)."""
        self.loaded = LoadedProfile.from_json(text)
        self._profile_received = now

    def set_status(self, state_name: str, now: float) -> None:
        """Record the state named in the node's diagnostics status (idle, running, ...)."""
        self._status = (STATE_BY_NAME.get(state_name), now)

    def last_heard(self) -> float:
        """Return when the node was last heard from (s, -inf: never)."""
        progress = self.progress.received if self.progress is not None else -math.inf
        return max(progress, self._profile_received, self._status[1])

    def present(self, now: float) -> bool:
        """Return True if the node was heard from within ``stale_s``."""
        return now - self.last_heard() <= self.stale_s

    def state(self) -> PlayerState | None:
        """Return the newest state reported (progress or diagnostics), None if none."""
        status_state, status_t = self._status
        if self.progress is not None and self.progress.received >= status_t:
            return self.progress.state
        return status_state if status_state is not None else (
            self.progress.state if self.progress is not None else None)

    def loaded_now(self, now: float) -> LoadedProfile | None:
        """Return the loaded profile if the node described it within ``stale_s`` (1 Hz)."""
        return self.loaded if now - self._profile_received <= self.stale_s else None

    def actions(self, now: float, armed: bool | None) -> dict[str, str]:
        """Return :func:`profile_actions` for now."""
        return profile_actions(self.present(now), self.state(), self.loaded_now(now) is not None,
                               armed)

    def reference_block(self, now: float) -> str:
        """Return :func:`reference_block` for now."""
        elapsed = self.progress.elapsed_s if self.progress is not None else math.nan
        return reference_block(self.present(now), self.state(), elapsed)

    def view(self, now: float, armed: bool | None) -> dict:
        """Return the panel for the page."""
        present = self.present(now)
        state = self.state()
        view: dict = {'present': present, 'state': state.name.lower() if state else None,
                      'actions': self.actions(now, armed),
                      'reference_block': self.reference_block(now), 'loaded': None,
                      'message': '' if present else NOT_RUNNING}
        progress = self.progress
        if present and progress is not None:
            view.update(elapsed_s=round(progress.elapsed_s, 2),
                        duration_s=round(progress.duration_s, 2),
                        repetition=progress.repetition, repetitions=progress.repetitions,
                        reference_deg=(round(progress.reference_deg, 2)
                                       if math.isfinite(progress.reference_deg) else None))
        loaded = self.loaded_now(now)
        if present and loaded is not None:
            view['loaded'] = {'kind': loaded.kind, 'name': loaded.name,
                              'duration_s': round(loaded.duration_s, 2),
                              'peak_deg': round(loaded.peak_deg, 2), 'warning': loaded.warning}
        return view
