# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The identification session as a pure, time-injected state machine.

:class:`RampSession` runs the paper's ramp trials and then the excitation block
(:mod:`wrist_fes.identification.excitation`) against a stimulator bridge. It never
touches ROS, files or a clock: the caller (the ``identification`` node, a test with a
fake clock, the offline benchmark) passes the time (s, monotonic) and what it observed
into its methods, and each method returns the :class:`Action` list to carry out, in
order:

* inputs: :meth:`tick` (one per stimulation period, with the bridge's service
  readiness), :meth:`on_angle`, :meth:`on_armed`, :meth:`request_start`,
  :meth:`request_abort`;
* results of earlier actions: :meth:`on_arm_answer`, :meth:`bag_opened`,
  :meth:`part_opened`, :meth:`part_closed`, :meth:`fit_done`;
* :meth:`shutdown` for the last-resort stop on the way out.

Per trial: ``baseline_s`` of rest at 0 us, arm, the profile (a ramp 0 -> peak -> 0
us, or an excitation trial), 0 us, disarm, ``baseline_s`` of rest, close the trial's
bag part, rest ``rest_s``. A trial whose angle never rises 2 deg above its baseline
is flagged (electrode off). Abort policy: on SIGINT/SIGTERM, ``identification/stop``,
a lost ``wrist/angle`` (``feedback_timeout_s``), an unrequested ``stim/armed`` false
during a trial, a refused or unanswered arm, or a bag error, the first actions are
``Send(0)`` and a disarm request (``Stop`` if the arm service is gone), then the
files are closed, then the reason is logged.
"""

from dataclasses import dataclass, field
from enum import Enum, IntEnum
import math
from typing import Union

import numpy as np

from wrist_fes.errors import ConfigError, IdentificationError
from wrist_fes.identification import excitation
from wrist_fes.identification.ramp import ramp_profile

RISE_THRESHOLD_DEG = 2.0  # the angle must rise this much above baseline (electrode on)
ARMED_GRACE_S = 0.5  # a stim/armed false this soon after arming may predate it
PROGRESS_PERIOD_S = 2.0
WAIT_LOG_PERIOD_S = 5.0


class Outcome(IntEnum):
    """How a session ends (the node's exit code)."""

    DONE = 0  # done, or stopped before any trial
    ABORTED = 1
    CONFIG = 2  # bad parameter or output folder
    FIT = 3  # the fit failed


class Phase(Enum):
    """Where the session is."""

    WAITING = 'waiting for the bridge'
    IDLE = 'waiting for identification/start'
    BASELINE = 'baseline'
    ARMING = 'arming'
    RAMP = 'ramp'
    DISARMING = 'disarming'
    TAIL = 'rest after the ramp'
    FILES = 'opening or closing a bag file'
    REST = 'rest'
    ABORTING = 'aborting'
    DONE = 'done'


STIMULATING = (Phase.ARMING, Phase.RAMP, Phase.DISARMING)
NEEDS_FEEDBACK = (Phase.BASELINE, Phase.ARMING, Phase.RAMP)


# ---------------------------------------------------------------------- actions

@dataclass(frozen=True)
class Send:
    """Publish this pulse width (us) on stim/pulse_width and record it."""

    pw_us: float


@dataclass(frozen=True)
class Arm:
    """Call stim/arm with ``on``; report the answer with :meth:`RampSession.on_arm_answer`."""

    on: bool
    request: int


@dataclass(frozen=True)
class DisarmNow:
    """On the way out: call stim/arm false and wait (bounded); call stim/stop if that fails."""


@dataclass(frozen=True)
class Stop:
    """Call stim/stop (latches the bridge's ESTOP) if the service is there."""


@dataclass(frozen=True)
class OpenBag:
    """Create the session bag; report with :meth:`RampSession.bag_opened`."""


@dataclass(frozen=True)
class OpenPart:
    """Check the free space, open the next bag part; report with ``part_opened``."""


@dataclass(frozen=True)
class ClosePart:
    """Close the open bag part under ``label``; report with ``part_closed``."""

    label: str
    excluded: bool = False
    reason: str = ''


@dataclass(frozen=True)
class CloseBag:
    """Close the session bag (its metadata lists every closed part)."""


@dataclass(frozen=True)
class Release:
    """Send a last 0 us and give up stim/pulse_width (one writer only)."""


@dataclass(frozen=True)
class Fit:
    """Fit the session bag; report with :meth:`RampSession.fit_done`."""


@dataclass(frozen=True)
class Finish:
    """The session is over with ``code``; the process exits if ``leave``."""

    code: Outcome
    leave: bool


@dataclass(frozen=True)
class Log:
    """Log ``text`` at ``level`` ('info', 'warning' or 'error')."""

    level: str
    text: str


Action = Union[Send, Arm, DisarmNow, Stop, OpenBag, OpenPart, ClosePart, CloseBag, Release,
               Fit, Finish, Log]


# ---------------------------------------------------------------------- configuration

@dataclass(frozen=True)
class SessionConfig:
    """
    What one session does (units in the names).

    ``excitation_low``/``excitation_high`` are fractions of the ramps' span
    pw_thresh -> pw_sat (0 to 1); ``excitation_trials`` = 0 leaves the block out.
    ``where`` names the session folder and ``bag`` the bag in log lines.
    """

    trials: int = 10
    rest_s: float = 30.0
    baseline_s: float = 1.0
    peak_us: float = 350.0
    step_us: float = 1.0
    rate_hz: float = 50.0
    autostart: bool = True
    feedback_timeout_s: float = 0.5
    arm_timeout_s: float = 2.0
    wait_timeout_s: float = 60.0
    exit_when_done: bool = True
    fit: bool = True
    excitation_trials: int = 2
    excitation_s: float = 6.0
    excitation_low: float = 0.2
    excitation_high: float = 0.6
    seed: int = 0
    where: str = ''
    bag: str = ''

    def __post_init__(self) -> None:
        """Check what one parameter's range cannot: step <= peak, fraction order."""
        ramp_profile(self.peak_us, self.step_us)
        if not 0.0 <= self.excitation_low < self.excitation_high <= 1.0:
            raise ConfigError(f'excitation_low={self.excitation_low!r} and excitation_high='
                              f'{self.excitation_high!r} are out of range: allowed 0 <= low '
                              '< high <= 1')
        for name in ('rate_hz', 'feedback_timeout_s', 'arm_timeout_s'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ConfigError(f'{name}={value!r} is out of range: allowed > 0')


@dataclass(frozen=True)
class Bridge:
    """What the caller sees of the bridge: whether its services are there."""

    arm_ready: bool
    stop_ready: bool


@dataclass(frozen=True, eq=False)
class _Trial:
    """One planned trial: 'ramp' or 'excitation', its number in its kind, its profile."""

    kind: str
    number: int
    count: int
    profile: np.ndarray = field(repr=False)

    @property
    def label(self) -> str:
        """Return the bag part label: 'trial 3' or 'excitation 1'."""
        return f'trial {self.number}' if self.kind == 'ramp' else \
            f'{excitation.LABEL} {self.number}'

    @property
    def title(self) -> str:
        """Return 'trial 3/10' or 'excitation 1/2' for log lines."""
        return f'{self.label}/{self.count}'


def angle_rose(baseline_deg: list[float], angles_deg: list[float],
               threshold_deg: float = RISE_THRESHOLD_DEG) -> bool:
    """
    Return True if the wrist flexed: max angle > baseline + ``threshold_deg`` (deg).

    The baseline is the median of ``baseline_deg`` (the rest before the ramp),
    or the first angle of the trial if there is no baseline.
    """
    if not angles_deg:
        return False
    rest_samples = sorted(baseline_deg) if baseline_deg else [angles_deg[0]]
    rest = rest_samples[len(rest_samples) // 2]
    return max(angles_deg) > rest + threshold_deg


def minutes(seconds: float) -> str:
    """Format a duration (s) as m:ss."""
    seconds = max(0, int(round(seconds)))
    return f'{seconds // 60}:{seconds % 60:02d}'


@dataclass(frozen=True)
class Progress:
    """Where a session is, for a display: phase, trial k of n, time left (s)."""

    phase: str
    trial: int  # 1-based position in the plan (ramps, then excitation trials); 0 before
    trials: int  # ramp and excitation trials planned
    trial_label: str  # 'trial 3/10', 'excitation 1/2', '' before the first
    phase_left_s: float
    session_left_s: float
    kept: int
    flagged: int


class RampSession:
    """
    The identification session; see the module docstring for the protocol.

    :param config: what the session does.
    :param now_s: the time of construction (s, the caller's monotonic clock).
    """

    def __init__(self, config: SessionConfig, now_s: float) -> None:
        self.config = config
        self.tick_s = 1.0 / config.rate_hz
        self._ramp = ramp_profile(config.peak_us, config.step_us)
        self._plan: list[_Trial] = [_Trial('ramp', k + 1, config.trials, self._ramp)
                                    for k in range(config.trials)]
        self._plan += [_Trial('excitation', k + 1, config.excitation_trials, np.zeros(0))
                       for k in range(config.excitation_trials)]
        self.phase = Phase.WAITING
        self._phase_t = now_s
        self._start_t = now_s
        self._last_progress_t = -math.inf
        self._position = -1  # index of the current trial in the plan
        self._index = 0
        self._arm_ok_t = 0.0
        self._last_angle_t: float | None = None
        self._last_sent_us = 0.0
        self._seen_armed = False
        self.may_be_armed = False
        self._request = 0
        self._pending: int | None = None
        self.abort_reason: str | None = None
        self._start_requested = False
        self.started = False
        self._bag_open = False
        self._part_open = False
        self._released = False
        self._exited = False
        self._baseline: list[float] = []
        self._angles: list[float] = []
        self._samples: list[tuple[float, float, float]] = []
        self._ramps: list[tuple[list[float], list[float], list[float]]] = []
        self.kept: list[str] = []
        self.flagged: list[str] = []
        self.levels: excitation.ExcitationLevels | None = None
        self._closing: tuple[str, bool] | None = None  # (why, rose) of a part being closed
        self._bridge = Bridge(False, False)

    # ------------------------------------------------------------------ what it shows

    @property
    def trial(self) -> _Trial | None:
        """Return the trial under way (None before the first)."""
        return self._plan[self._position] if 0 <= self._position < len(self._plan) else None

    @property
    def ramp_s(self) -> float:
        """Return the duration of one ramp (s)."""
        return self._ramp.size * self.tick_s

    @property
    def finished(self) -> bool:
        """Return True once a Finish that leaves was returned."""
        return self._exited

    def _profile_s(self, trial: _Trial) -> float:
        if trial.kind == 'excitation' and trial.profile.size == 0:
            return self.config.excitation_s  # not planned yet: the levels need the ramps
        return trial.profile.size * self.tick_s

    def _phase_left(self, now_s: float) -> float:
        """Return the time left in the current phase (s)."""
        elapsed = now_s - self._phase_t
        if self.phase in (Phase.BASELINE, Phase.TAIL):
            return max(0.0, self.config.baseline_s - elapsed)
        if self.phase == Phase.RAMP and self.trial is not None:
            return max(0, self.trial.profile.size - self._index) * self.tick_s
        if self.phase == Phase.REST:
            return max(0.0, self.config.rest_s - elapsed)
        return 0.0

    def session_left(self, now_s: float) -> float:
        """Return the time left in the session (s), arm/disarm latency not counted."""
        c = self.config
        left = self._phase_left(now_s)
        current = self.trial
        later = self._plan[self._position + 1:] if current is not None else self._plan
        if current is not None and self.phase != Phase.REST:
            rest_of_trial = {Phase.BASELINE: self._profile_s(current) + c.baseline_s,
                             Phase.ARMING: self._profile_s(current) + c.baseline_s,
                             Phase.RAMP: c.baseline_s, Phase.DISARMING: c.baseline_s}
            left += rest_of_trial.get(self.phase, 0.0)
        for k, trial in enumerate(later):
            first_after_rest = self.phase == Phase.REST and k == 0
            left += (0.0 if first_after_rest else c.rest_s) + 2 * c.baseline_s \
                + self._profile_s(trial)
        return left

    def progress(self, now_s: float) -> Progress:
        """Return where the session is at ``now_s`` (s), for a display."""
        now_s = max(now_s, self._phase_t)
        running = self.phase not in (Phase.WAITING, Phase.IDLE, Phase.DONE, Phase.ABORTING)
        current = self.trial
        return Progress(self.phase.value, self._position + 1 if current is not None else 0,
                        len(self._plan), current.title if current is not None else '',
                        self._phase_left(now_s) if running else 0.0,
                        self.session_left(now_s) if running else 0.0,
                        len(self.kept), len(self.flagged))

    # ------------------------------------------------------------------ inputs

    def on_angle(self, now_s: float, angle_deg: float) -> None:
        """Take a wrist/angle value (deg); NaN and inf are not feedback."""
        if not math.isfinite(angle_deg):
            return
        self._last_angle_t = now_s
        if self.phase == Phase.BASELINE:
            self._baseline.append(angle_deg)
        elif self.phase in STIMULATING:
            self._angles.append(angle_deg)
        if self.phase in (Phase.BASELINE,) + STIMULATING:
            self._samples.append((now_s, self._last_sent_us, angle_deg))

    def on_armed(self, now_s: float, armed: bool) -> None:
        """Take a stim/armed value; false during a trial without a disarm request aborts."""
        if self.phase != Phase.RAMP:
            return
        if armed:
            self._seen_armed = True
        elif self._seen_armed or now_s - self._arm_ok_t > ARMED_GRACE_S:
            self.request_abort('stim/armed went false during the ramp without a disarm '
                               'request (bridge timeout, stim/stop or a device fault)')

    def request_start(self) -> tuple[bool, str]:
        """Answer identification/start: (accepted, message); the next tick starts."""
        if self.phase == Phase.IDLE and not self._start_requested:
            self._start_requested = True
            return True, f'session started: {self.config.where}'
        if self.phase == Phase.WAITING:
            return False, self._missing_text() or 'starting'
        return False, f'no new session: this one is {self.phase.value}'

    def request_abort(self, reason: str) -> None:
        """Ask the next tick to abort (safe to call from a signal handler)."""
        if self.abort_reason is None:
            self.abort_reason = reason

    def tick(self, now_s: float, bridge: Bridge) -> list[Action]:
        """Advance one stimulation period; return what to do now."""
        self._bridge = bridge
        if self.abort_reason is not None and self.phase not in (Phase.ABORTING, Phase.DONE):
            return self._abort(now_s, self.abort_reason)
        if self.abort_reason is not None and self.phase == Phase.DONE and not self._exited:
            return self._finish(Outcome.DONE, exit_now=True)
        if self.phase in NEEDS_FEEDBACK:
            last = self._last_angle_t
            if last is None or now_s - last > self.config.feedback_timeout_s:
                age = 'never' if last is None else f'{now_s - last:.2f} s'
                return self._abort(now_s, f'lost feedback: no wrist/angle for {age} (limit '
                                   f'{self.config.feedback_timeout_s:g} s)')
        handler = {
            Phase.WAITING: self._tick_waiting, Phase.IDLE: self._tick_idle,
            Phase.BASELINE: self._tick_baseline, Phase.ARMING: self._tick_arming,
            Phase.RAMP: self._tick_ramp, Phase.DISARMING: self._tick_disarming,
            Phase.TAIL: self._tick_tail, Phase.REST: self._tick_rest,
            Phase.ABORTING: self._tick_aborting,
        }.get(self.phase)
        actions = handler(now_s) if handler is not None else []
        return actions + self._progress(now_s)

    # ------------------------------------------------------------------ results

    def on_arm_answer(self, now_s: float, request: int, ok: bool | None,
                      message: str = '') -> list[Action]:
        """
        Take the answer to :class:`Arm` ``request``: ok True/False, None for no answer.

        An answer to a request the session no longer waits for is ignored.
        """
        if request != self._pending:
            return []
        self._pending = None
        why = message if ok is not None else 'no answer'
        trial = self.trial.label if self.trial is not None else '-'
        if self.phase == Phase.ARMING:
            if not ok:
                return self._abort(now_s, f'stim/arm refused to arm for {trial}: {why}')
            self._arm_ok_t = now_s
            self._index = 0
            self._set_phase(Phase.RAMP, now_s)
            return self._tick_ramp(now_s)
        if self.phase == Phase.DISARMING:
            if not ok:
                return self._abort(now_s, f'stim/arm did not disarm after {trial}: {why}')
            self.may_be_armed = False
            self._set_phase(Phase.TAIL, now_s)
            return []
        if self.phase == Phase.ABORTING:
            if not ok:
                out: list[Action] = [Log('error', 'disarm refused; calling stim/stop'), Stop()]
            else:
                self.may_be_armed = False
                out = [Log('info', 'bridge disarmed')]
            return out + self._finish(self._abort_code())
        return []

    def bag_opened(self, now_s: float, error: str | None = None) -> list[Action]:
        """Take the result of :class:`OpenBag` (``error`` None if it worked)."""
        if error is not None:
            text = f'cannot create the session bag: {error}; no stimulation was sent'
            return [Log('error', text)] + self._finish(Outcome.CONFIG)
        self._bag_open = True
        self.started = True
        return [Log('info', f'session bag {self.config.bag}')] + self._next_trial(now_s)

    def part_opened(self, now_s: float, error: str | None = None) -> list[Action]:
        """Take the result of :class:`OpenPart` (``error`` None if it worked)."""
        if self.phase in (Phase.ABORTING, Phase.DONE):
            return []
        if error is not None:
            trial = self.trial
            return self._abort(now_s, f'before {trial.label if trial else "the trial"}: {error}')
        self._part_open = True
        self._baseline, self._angles, self._samples = [], [], []
        self._set_phase(Phase.BASELINE, now_s)
        return []

    def part_closed(self, now_s: float, file: str = '', messages: int = 0,
                    error: str | None = None) -> list[Action]:
        """Take the result of :class:`ClosePart`: the file and its message count, or an error."""
        closing, self._closing = self._closing, None
        trial = self.trial
        title = trial.title if trial is not None else '-'
        if closing is None or trial is None:
            return []
        why, rose = closing
        if why == 'aborted':
            if error is not None:
                return [Log('error', f'closing {trial.label} failed: {error}')]
            return [Log('warning', f'the aborted {trial.label} is in {file}, flagged')]
        if error is not None:
            if why == 'complete-on-abort':
                return [Log('error', f'closing {trial.label} failed: {error}')]
            return self._abort(now_s, f'cannot close {trial.label} in the bag: {error}')
        (self.kept if rose else self.flagged).append(trial.label)
        if why == 'complete-on-abort':
            return []
        peak = max(self._angles) if self._angles else float('nan')
        text = f'{title} closed: {file}, {messages} messages, peak angle {peak:.1f} deg'
        if rose and trial.kind == 'ramp' and self._samples:
            t_s, pw_us, angle_deg = zip(*self._samples)
            self._ramps.append((list(t_s), list(pw_us), list(angle_deg)))
        out: list[Action] = [Log('info', text) if rose else Log(
            'warning', f'{text}; FLAGGED and left out of the fit: {self._flag_reason()}')]
        upcoming = self._position + 1
        if upcoming < len(self._plan) and self._plan[upcoming].kind == 'excitation' \
                and self._plan[upcoming].profile.size == 0:
            out += self._plan_excitation()
        if upcoming >= len(self._plan):
            return out + self._end_session(now_s)
        self._set_phase(Phase.REST, now_s)
        return out

    def fit_done(self, now_s: float, ok: bool) -> list[Action]:
        """Take the result of :class:`Fit`."""
        return self._finish(Outcome.DONE if ok else Outcome.FIT)

    def shutdown(self, reason: str) -> list[Action]:
        """
        Return the last-resort stop on the way out: 0 us, disarm (bounded), close files.

        The session is put in ABORTING first, so no later tick sends a profile value.
        """
        if self.phase != Phase.DONE:
            self.phase = Phase.ABORTING
        out: list[Action] = [Send(0.0)]
        if self.may_be_armed:
            out.append(DisarmNow())
            self.may_be_armed = False
        return out + self._close_files(reason) + [Release()]

    # ------------------------------------------------------------------ phases

    def _set_phase(self, phase: Phase, now_s: float) -> None:
        self.phase = phase
        self._phase_t = now_s
        self._last_progress_t = -math.inf

    def _send(self, pw_us: float) -> Send:
        self._last_sent_us = float(pw_us)
        return Send(float(pw_us))

    def _arm(self, on: bool) -> Arm:
        self._request += 1
        self._pending = self._request
        return Arm(on, self._request)

    def _missing_text(self) -> str:
        missing = [name for name, ok in (('service stim/arm', self._bridge.arm_ready),
                                         ('topic wrist/angle', self._last_angle_t is not None))
                   if not ok]
        return ('still waiting for ' + ', '.join(missing)) if missing else ''

    def _tick_waiting(self, now_s: float) -> list[Action]:
        missing = self._missing_text()
        if not missing:
            out: list[Action] = []
            if not self._bridge.stop_ready:
                out.append(Log('warning', 'service stim/stop is not available: an abort can '
                               'only disarm'))
            if self.config.autostart:
                return out + self._start_session(now_s)
            self._set_phase(Phase.IDLE, now_s)
            return out + [Log('info', 'bridge up: call identification/start to begin')]
        waited = now_s - self._start_t
        if waited > self.config.wait_timeout_s:
            text = (f'{missing} after {waited:.0f} s (wait_timeout_s): is stim_bridge (and '
                    'angle_filter) running? No stimulation was sent.')
            return [Log('error', text)] + self._finish(Outcome.ABORTED)
        if now_s - self._last_progress_t >= WAIT_LOG_PERIOD_S:
            self._last_progress_t = now_s
            return [Log('info', f'{missing} ({waited:.0f} s)')]
        return []

    def _tick_idle(self, now_s: float) -> list[Action]:
        if self._start_requested:
            return self._start_session(now_s)
        return []

    def _start_session(self, now_s: float) -> list[Action]:
        self._set_phase(Phase.FILES, now_s)  # the bag comes first: nothing is sent yet
        return [OpenBag()]

    def _next_trial(self, now_s: float) -> list[Action]:
        """Go to the next planned trial: open its bag part (part_opened starts it)."""
        self._position += 1
        self._set_phase(Phase.FILES, now_s)
        return [OpenPart()]

    def _plan_excitation(self) -> list[Action]:
        """Fix the excitation levels from the kept ramps; drop the block if none fits."""
        c = self.config
        try:
            self.levels = excitation.levels_from_ramps(self._ramps, c.excitation_low,
                                                       c.excitation_high, c.peak_us)
        except IdentificationError as err:
            self._plan = [t for t in self._plan if t.kind != 'excitation']
            return [Log('warning', f'excitation block left out: {err}')]
        lv = self.levels
        for k, trial in enumerate(self._plan):
            if trial.kind == 'excitation':
                profile = excitation.excitation_profile(lv, c.excitation_s, c.rate_hz,
                                                        c.seed + trial.number)
                self._plan[k] = _Trial('excitation', trial.number, trial.count, profile)
        return [Log('info', f'excitation block: {c.excitation_trials} trial(s) of '
                    f'{c.excitation_s:g} s, steps among {lv.low_us:.0f}, '
                    f'{lv.levels_us[1]:.0f}, {lv.high_us:.0f} us (pw_thresh '
                    f'{lv.threshold_us:.0f} us, pw_sat {lv.saturation_us:.0f} us from the '
                    f'ramps; {c.excitation_low:g} to {c.excitation_high:g} of the span)')]

    def _tick_baseline(self, now_s: float) -> list[Action]:
        out: list[Action] = [self._send(0.0)]
        if now_s - self._phase_t >= self.config.baseline_s:
            self._set_phase(Phase.ARMING, now_s)
            self._seen_armed = False
            self.may_be_armed = True
            out.append(self._arm(True))
        return out

    def _tick_arming(self, now_s: float) -> list[Action]:
        if now_s - self._phase_t > self.config.arm_timeout_s:
            return self._abort(now_s, f'stim/arm did not answer within '
                               f'{self.config.arm_timeout_s:g} s')
        return [self._send(0.0)]

    def _tick_ramp(self, now_s: float) -> list[Action]:
        trial = self.trial
        assert trial is not None
        if self._index < trial.profile.size:
            value = float(trial.profile[self._index])
            self._index += 1
            return [self._send(value)]
        self._set_phase(Phase.DISARMING, now_s)
        return [self._send(0.0), self._arm(False)]

    def _tick_disarming(self, now_s: float) -> list[Action]:
        if now_s - self._phase_t > self.config.arm_timeout_s:
            trial = self.trial
            return self._abort(now_s, f'disarm after {trial.label if trial else "the trial"} '
                               f'not answered within {self.config.arm_timeout_s:g} s')
        return [self._send(0.0)]

    def _flag_reason(self) -> str:
        return f'angle never rose {RISE_THRESHOLD_DEG:g} deg above its baseline (electrode off?)'

    def _close_complete(self, why: str) -> ClosePart:
        """Return the ClosePart of a trial whose profile ran to its end (flagged if flat)."""
        rose = angle_rose(self._baseline, self._angles)
        self._closing = (why, rose)
        self._part_open = False
        trial = self.trial
        assert trial is not None
        return ClosePart(trial.label, excluded=not rose,
                         reason='' if rose else self._flag_reason())

    def _tick_tail(self, now_s: float) -> list[Action]:
        out: list[Action] = [self._send(0.0)]  # disarmed: 0 us, recorded: ends on a seen rest
        if now_s - self._phase_t >= self.config.baseline_s:
            self._set_phase(Phase.FILES, now_s)  # part_closed decides what comes next
            out.append(self._close_complete('complete'))
        return out

    def _tick_rest(self, now_s: float) -> list[Action]:
        if now_s - self._phase_t >= self.config.rest_s:
            return self._next_trial(now_s)
        return []

    # ------------------------------------------------------------------ progress

    def _progress(self, now_s: float) -> list[Action]:
        if self.phase not in (Phase.BASELINE, Phase.RAMP, Phase.TAIL, Phase.REST) \
                or self.trial is None:
            return []
        if now_s - self._last_progress_t < PROGRESS_PERIOD_S:
            return []
        self._last_progress_t = now_s
        now_s = max(now_s, self._phase_t)
        trial = self.trial
        phase = 'steps' if trial.kind == 'excitation' and self.phase == Phase.RAMP \
            else self.phase.value
        return [Log('info', f'{trial.title} {phase}: {self._phase_left(now_s):.1f} s left in '
                    f'phase, session {minutes(self.session_left(now_s))} left')]

    # ------------------------------------------------------------------ ending

    def _abort_code(self) -> Outcome:
        return Outcome.ABORTED if self.started else Outcome.DONE

    def _abort(self, now_s: float, reason: str) -> list[Action]:
        """Send 0 and disarm FIRST, then close the files, then log why."""
        was = self.phase
        trial = self.trial
        self._set_phase(Phase.ABORTING, now_s)
        out: list[Action] = [self._send(0.0)]
        if self._bridge.arm_ready:
            out.append(self._arm(False))
        else:
            self._pending = None
            out.append(Stop())
        if was == Phase.TAIL and self._part_open:
            out.append(self._close_complete('complete-on-abort'))  # ramp done, disarmed
        out += self._close_files(reason)
        if not self.started:
            out.append(Log('info', f'stopped before any trial ({reason}); nothing was '
                           'stimulated'))
        else:
            where = f'{was.value} of {trial.title}' if trial is not None else was.value
            out.append(Log('error', f'ABORTED during {where}: {reason}. Sent 0 us and asked '
                           f'stim/arm to disarm; {len(self.kept)} complete trial(s) kept in '
                           f'{self.config.bag}.'))
        if self._pending is None:
            out += self._finish(self._abort_code())
        return out

    def _close_files(self, reason: str) -> list[Action]:
        """Close an open trial (flagged as aborted) and the bag."""
        out: list[Action] = []
        trial = self.trial
        if self._part_open and trial is not None:
            self._part_open = False
            self._closing = ('aborted', False)
            out.append(ClosePart(trial.label, excluded=True, reason=f'aborted: {reason}'))
        if self._bag_open:
            self._bag_open = False
            out.append(CloseBag())
        return out

    def _tick_aborting(self, now_s: float) -> list[Action]:
        out: list[Action] = [self._send(0.0)]
        if self._pending is None:
            return out + self._finish(self._abort_code())
        if now_s - self._phase_t > self.config.arm_timeout_s:
            self._pending = None
            return out + [Log('error', 'disarm not answered; calling stim/stop'), Stop()] \
                + self._finish(self._abort_code())
        return out

    def _end_session(self, now_s: float) -> list[Action]:
        c = self.config
        self._bag_open = False
        out: list[Action] = [Release(), CloseBag()]
        self._released = True
        flagged = f', flagged (electrode off): {", ".join(self.flagged)}' if self.flagged else ''
        ramps = sum(1 for t in self.kept if not excitation.is_excitation(t))
        steps = len(self.kept) - ramps
        out.append(Log('info', f'session done: {ramps} of {c.trials} ramp trials usable'
                       + (f', {steps} excitation trial(s)' if steps else '')
                       + f'{flagged}; bag {c.bag}'))
        self._set_phase(Phase.DONE, now_s)
        if not c.fit:
            return out + [Log('info', f'fit=false: run `wrist-fes fit {c.bag}`')] \
                + self._finish(Outcome.DONE)
        if ramps == 0:
            return out + [Log('error', 'no usable trial to fit (all flagged): check the '
                              'electrodes and run the session again')] + self._finish(Outcome.FIT)
        return out + [Fit()]

    def _finish(self, code: Outcome, exit_now: bool = False) -> list[Action]:
        self.phase = Phase.DONE
        leave = exit_now or self.config.exit_when_done or self.abort_reason is not None \
            or code != Outcome.DONE
        out: list[Action] = []
        if not self._released:
            self._released = True
            out.append(Release())
        if leave and not self._exited:
            self._exited = True
            out.append(Finish(code, True))
        elif not leave:
            out.append(Finish(code, False))
        return out
