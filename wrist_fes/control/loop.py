# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The control loop: timing, guard, oscillation guard and output check around the controller.

Pure and time-injected (the caller's steady clock, s): the ``wiener_pid`` node
feeds it the messages and a 50 Hz timer, and publishes the :class:`Command` it
returns; every rule below is a unit test with a fake clock.

Timing. The controller steps when a new angle arrives, decimated to the 50 Hz
control rate: the angle comes at 100 Hz, and a step runs on the first sample
that arrives no earlier than :data:`STEP_SLACK_S` (3 ms) before the step is
due, so each command follows its sample at once (the latency budget is IMU
sample -> command). The due time is phase-locked: it advances by one control
period (20 ms) from the previous due time, not from the previous step. It locks
to the earliest arrivals (transport only ever delays a sample): a sample that
steps early moves the grid to itself, a late one by :data:`PHASE_GAIN` (0.1) of
its lateness (a device clock's drift, not one sample's jitter). So one sample
that arrives a few ms late does not push the next step a whole period back (a
30 ms gap in the commands although nothing stalled); after a step later than a
whole period the grid restarts at that step. Two steps are
never closer than :data:`MIN_STEP_INTERVAL_S` (8 ms: samples that queued up in
a stall step once). The time step of the PID is the time since the previous step when
that is in (0, :data:`MAX_DT_S`] and the previous step was active, else the
nominal period :data:`CONTROL_PERIOD_S`. The timer is the guard of lost
feedback: when no step ran for :data:`GUARD_SILENCE_S` (30 ms) it asks the
guard, and once the angle is older than the feedback timeout it gives 0 us
with the reason, every period.

Guards (:class:`~wrist_fes.control.guard.Guard`): each cause gives 0 us, a
controller reset, one log line per kind of cause (numbers in the sentence do
not make a new kind) and the diagnostics reason; a fault also asks the bridge
to disarm, once per kind. The oscillation guard
(:class:`~wrist_fes.control.oscillation.OscillationGuard`) watches the error of
every active step: its first event scales every PID gain by
``oscillation.gain_factor`` (bumpless), a later one trips the guard (0 us,
disarm, a fault until a new reference). The last check before a command leaves:
a non-finite output or one outside [0, pw_max] is never sent (0 us instead, a
fault).
"""

from dataclasses import dataclass, replace
import enum
import math

from wrist_fes.control.guard import Cause, Guard, GuardStatus
from wrist_fes.control.oscillation import Action, OscillationGuard, OscillationSettings
from wrist_fes.control.pid import PidGains
from wrist_fes.control.session import Preview, SessionController
from wrist_fes.control.wiener_pid import ControlStep, WienerPid, WienerPidConfig
from wrist_fes.hardware import CONTROL_PERIOD_S

STEP_SLACK_S = 0.003  # step on the first angle at most this long before the step is due
PHASE_GAIN = 0.1  # fraction of a step's lateness that moves the due grid
MIN_STEP_INTERVAL_S = 0.008  # never two steps closer than this (a burst after a stall)
GUARD_SILENCE_S = 0.03  # the timer acts when no step ran for this long
MAX_DT_S = 0.1  # a longer gap since the last step restarts with the nominal period
REFERENCE_EXAMPLE = ('ros2 topic pub --once -w 1 --keep-alive 1.0 /wrist/reference '
                     'std_msgs/msg/Float64 "{data: 30.0}"')
SESSION_FIELDS = ('capacity', 'needed', 'time_left_s', 'fatigue_state', 'ilc_correction_us',
                  'preview_used', 'ceiling_us')
FATIGUE_CODES = {'ok': 0.0, 'warn': 1.0, 'unreachable': 2.0, 'ramp_down': 3.0, 'disarm': 4.0}
STATE_FIELDS = ('reference_deg', 'measurement_deg', 'x_ref', 'x_meas', 'error', 'p', 'i', 'd',
                'feedforward_us', 'output_us', 'angle_age_s')


class Level(enum.Enum):
    """Severity of a log line or of the diagnostics status."""

    INFO = 'info'
    WARN = 'warn'
    ERROR = 'error'


@dataclass(frozen=True, slots=True)
class Note:
    """One log line for the node to print."""

    level: Level
    text: str


@dataclass(frozen=True, slots=True)
class Command:
    """
    What to publish after one step or one timer period.

    ``pulse_width_us`` is always finite and within [0, pw_max] us; ``state`` are
    the values of :data:`STATE_FIELDS` in order; ``notes`` are log lines (a change
    of kind of reason, a gain reduction, a fatigue warning); ``disarm`` asks the
    bridge to disarm (a fault, once per kind); ``session`` are the values of
    :data:`SESSION_FIELDS` after an active step of a session controller (() otherwise).
    """

    pulse_width_us: float
    state: tuple[float, ...]
    reason: str
    cause: Cause | None
    notes: tuple[Note, ...] = ()
    disarm: bool = False
    session: tuple[float, ...] = ()


@dataclass(frozen=True, slots=True)
class Diagnostics:
    """The controller's status for ``diagnostics``: level, message and key values."""

    level: Level
    message: str
    values: dict


@dataclass(frozen=True, slots=True)
class ReferenceNotice:
    """The result of a reference message: the value kept (None: rejected) and a warning."""

    value: float | None
    warning: str = ''


def scaled_gains(gains: PidGains, factor: float) -> PidGains:
    """Return kp, ki, kd times ``factor`` (N unchanged)."""
    return PidGains(gains.kp * factor, gains.ki * factor, gains.kd * factor, gains.n)


class ControlLoop:
    """
    The controller with its timing and guards (see the module docstring).

    :param controller: the Wiener-inverse PID (or plain PID).
    :param guard: the input guard (feedback timeout, angle limit).
    :param oscillation: the oscillation guard's settings; None runs without it (only
        the benchmark's baseline does: the pipeline as it was before the guard).
    :param session: a session controller around ``controller`` (profile feedforward,
        capacity, fatigue policy, learning; :mod:`wrist_fes.control.session`), or None.
        Its fatigue policy's ramp-down ends in a guard trip (a fault: 0 us, disarm).
    """

    def __init__(self, controller: WienerPid, guard: Guard,
                 oscillation: OscillationSettings | None = OscillationSettings(),
                 session: SessionController | None = None) -> None:
        """Start at 0 us, waiting for an angle, arming and a reference."""
        if session is not None and session.pid is not controller:
            raise ValueError("the session controller must wrap this loop's controller")
        self.session = session
        self.preview: Preview | None = None
        self.last_session: tuple[float, ...] = ()
        self.controller = controller
        self.guard = guard
        self.oscillation = OscillationGuard(oscillation or OscillationSettings())
        self._watching = oscillation is not None
        self.reference: float | None = None
        self.angle: float | None = None
        self.angle_time_s: float | None = None
        self.armed = False
        self.steps = 0
        self._last_step_s: float | None = None
        self._due_s: float | None = None
        self._was_active = False
        self._kind: tuple | None = None
        self._reason = Cause.NO_ANGLE.value
        self._last_cause: Cause | None = Cause.NO_ANGLE
        self._last_output = math.nan
        self.last_event = ''
        self.last_fault = ''

    # ------------------------------------------------------------------ inputs

    def on_reference(self, value: float) -> ReferenceNotice:
        """
        Take a reference message (deg; non-finite: rejected with a warning).

        A value outside [0, angle_max] is clamped with a warning; every accepted
        message counts as a new reference for the guard.
        """
        limit = self.controller.config.angle_max_deg
        if not math.isfinite(value):
            return ReferenceNotice(None, f'reference {value!r} deg rejected: allowed finite 0 '
                                   f'to safety.angle_max_deg={limit:g}')
        clamped = self.controller.clamp_reference(value)
        warning = '' if clamped == value else (f'reference {value:g} deg clamped to '
                                               f'{clamped:g} deg (allowed 0 to {limit:g})')
        self.reference = clamped
        self.guard.reference_received()
        return ReferenceNotice(clamped, warning)

    def on_armed(self, armed: bool) -> None:
        """Take the bridge's armed state (arming again restarts the fatigue policy)."""
        if armed and not self.armed and self.session is not None:
            self.session.rearm()
        self.armed = bool(armed)

    def on_preview(self, preview: Preview | None) -> None:
        """Take the newest preview of the playing profile (None: not usable)."""
        if preview is not None:
            self.preview = preview

    def on_angle(self, now_s: float, angle_deg: float) -> Command | None:
        """Take a measured angle (deg); return the step's command, or None if decimated."""
        self.angle, self.angle_time_s = float(angle_deg), now_s
        if not self._step_due(now_s):
            return None
        self._advance_due(now_s)
        return self._step(now_s)

    def _step_due(self, now_s: float) -> bool:
        """Return whether an angle arriving at ``now_s`` (s) runs a step."""
        if self._last_step_s is None or self._due_s is None:
            return True
        if now_s - self._last_step_s < MIN_STEP_INTERVAL_S:
            return False
        return now_s >= self._due_s - STEP_SLACK_S

    def _advance_due(self, now_s: float) -> None:
        """Set the next due time: one period on, locked to the earliest arrivals (s)."""
        due = self._due_s
        late = math.inf if due is None else now_s - due
        if late < 0.0:  # an early sample: the grid moves to it
            self._due_s = now_s + CONTROL_PERIOD_S
        elif due is not None and late < CONTROL_PERIOD_S:  # a late one moves it by a tenth
            self._due_s = due + CONTROL_PERIOD_S + PHASE_GAIN * late  # (drift, not jitter)
        else:  # a gap: restart the grid here
            self._due_s = now_s + CONTROL_PERIOD_S

    def on_timer(self, now_s: float) -> Command | None:
        """Run the 50 Hz guard period: 0 us once the angle is stale and no step ran."""
        if self._last_step_s is not None and now_s - self._last_step_s <= GUARD_SILENCE_S:
            return None
        status = self._check(now_s)
        if status.active:
            return None  # the angle is late but within the timeout: the next sample steps
        self._was_active = False
        self.oscillation.reset()
        return self._command(now_s, self._hold(status.reason), status)

    def reconfigure(self, config: WienerPidConfig) -> None:
        """Apply new gains or limits live (bumpless, :meth:`WienerPid.reconfigure`)."""
        self.controller.reconfigure(config)

    # ------------------------------------------------------------------ steps

    def _check(self, now_s: float) -> GuardStatus:
        return self.guard.check(now_s, self.angle, self.angle_time_s, self.armed)

    def _nan(self, value: float | None) -> float:
        return math.nan if value is None else value

    def _hold(self, reason: str) -> ControlStep:
        if self.session is not None:
            return self.session.hold(self._nan(self.reference), self._nan(self.angle), reason)
        return self.controller.hold(self._nan(self.reference), self._nan(self.angle), reason)

    def _session_step(self, now_s: float) -> tuple[ControlStep, tuple[Note, ...], bool]:
        """Run the session controller; return (step, fatigue log lines, tripped)."""
        assert self.session is not None
        result = self.session.step(now_s, self._nan(self.reference), self._nan(self.angle),
                                   self._dt(now_s), self.preview)
        fatigue = result.fatigue
        self.last_session = (fatigue.capacity, fatigue.needed, fatigue.time_left_s,
                             FATIGUE_CODES[fatigue.state.value], result.ilc_correction_us,
                             1.0 if result.preview_used else 0.0, fatigue.ceiling_us)
        notes: tuple[Note, ...] = ()
        if fatigue.message:
            notes = (Note(Level.ERROR if fatigue.level == 'error' else Level.WARN,
                          fatigue.message),)
        if result.disarm:
            self.guard.trip(Cause.FATIGUE, fatigue.message or 'ramp-down done')
            return result.control, notes, True
        return result.control, notes, False

    def _dt(self, now_s: float) -> float:
        if self._was_active and self._last_step_s is not None:
            elapsed = now_s - self._last_step_s
            if 0.0 < elapsed <= MAX_DT_S:
                return elapsed
        return CONTROL_PERIOD_S

    def _step(self, now_s: float) -> Command:
        status = self._check(now_s)
        notes: tuple[Note, ...] = ()
        if status.active and self.session is not None:
            step, notes, tripped = self._session_step(now_s)
            if not tripped:
                more, tripped = self._watch(now_s, step)
                notes += more
            if tripped:
                status = self._check(now_s)
                step = self._hold(status.reason)
        elif status.active:
            step = self.controller.update(self._nan(self.reference), self._nan(self.angle),
                                          self._dt(now_s))
            notes, tripped = self._watch(now_s, step)
            if tripped:
                status = self._check(now_s)
                step = self._hold(status.reason)
        else:
            self.oscillation.reset()
            step = self._hold(status.reason)
        self._last_step_s = now_s
        self._was_active = status.active
        return self._command(now_s, step, status, notes)

    def _watch(self, now_s: float, step: ControlStep) -> tuple[tuple[Note, ...], bool]:
        """Feed the oscillation guard; act on its event. Return (log lines, tripped)."""
        if step.reason:  # the controller refused its own output
            self.guard.trip(Cause.CONTROLLER, step.reason)
            return (), True
        if not self._watching:
            return (), False
        event = self.oscillation.update(now_s, step.reference_deg,
                                        step.reference_deg - step.measurement_deg)
        if event.action is Action.NONE:
            return (), False
        if event.action is Action.REDUCE_GAINS:
            factor = self.oscillation.settings.gain_factor
            config = self.controller.config
            self.controller.reconfigure(replace(config,
                                                gains=scaled_gains(config.gains, factor)))
            g = self.controller.config.gains
            self.last_event = (f'{event.kind}: {event.detail}; gains reduced x{factor:g} to '
                               f'kp {g.kp:.6g}, ki {g.ki:.6g}, kd {g.kd:.6g}')
            return (Note(Level.WARN, self.last_event),), False
        self.last_event = (f'{event.kind} again after the gain reduction: {event.detail}; '
                           'stimulation stopped')
        self.guard.trip(Cause.OSCILLATION, self.last_event)
        return (), True

    def _command(self, now_s: float, step: ControlStep, status: GuardStatus,
                 notes: tuple[Note, ...] = ()) -> Command:
        output = step.output_us
        if not (math.isfinite(output) and 0.0 <= output <= self.controller.config.pw_max_us):
            output = 0.0  # unreachable by construction; never command it
        age = math.nan if self.angle_time_s is None else now_s - self.angle_time_s
        state = (step.reference_deg, step.measurement_deg, step.x_ref, step.x_meas,
                 step.error, step.p, step.i, step.d, step.feedforward_us, output, age)
        self.steps += 1
        self._last_output = output
        log, disarm = self._log_once(status)
        session = self.last_session if (status.active and self.session is not None) else ()
        return Command(output, state, status.reason, status.cause, notes + log, disarm, session)

    def _log_once(self, status: GuardStatus) -> tuple[tuple[Note, ...], bool]:
        """Return a log line (and whether to disarm) when the kind of reason changed."""
        self._reason, self._last_cause = status.reason, status.cause
        if status.kind == self._kind:
            return (), False
        self._kind = status.kind
        if status.active:
            return (Note(Level.INFO, f'control running: reference {self.reference:g} deg'),), \
                False
        if status.cause is not None and status.cause.fault:
            self.last_fault = status.reason
            return (Note(Level.ERROR, f'0 us: {status.reason}'),), self.armed
        if status.cause is Cause.NO_REFERENCE:  # the one thing missing: say what, and where
            return (Note(Level.INFO, f'0 us: {status.reason}: armed and the angle is fine; '
                         'waiting for a reference on wrist/reference (deg), e.g. '
                         f'{REFERENCE_EXAMPLE}'),), False
        return (Note(Level.INFO, f'0 us: {status.reason}'),), False

    # ------------------------------------------------------------------ diagnostics

    def diagnostics(self, now_s: float) -> Diagnostics:
        """Return the status for ``diagnostics`` (level, message, values) at ``now_s``."""
        cause = self.guard.cause(now_s, self.angle, self.angle_time_s, self.armed) \
            or self._last_cause
        if not self._reason:
            level, message = Level.INFO, 'control running'
        elif cause is not None and cause.fault:
            level, message = Level.ERROR, f'0 us: {self._reason}'
        else:
            level, message = Level.WARN, f'0 us: {self._reason}'
        config = self.controller.config
        g = config.gains
        values = {
            'reason': self._reason or 'none', 'armed': self.armed,
            'reference_deg': 'none' if self.reference is None else f'{self.reference:.2f}',
            'angle_deg': 'none' if self.angle is None else f'{self.angle:.2f}',
            'angle_age_s': ('none' if self.angle_time_s is None
                            else f'{now_s - self.angle_time_s:.3f}'),
            'output_us': 'none' if self.steps == 0 else f'{self._last_output:.1f}',
            'steps': self.steps, 'kp': g.kp, 'ki': g.ki, 'kd': g.kd, 'n': g.n,
            'feedforward': config.feedforward, 'offset_us': config.offset_us,
            'oscillation_events': self.oscillation.events,
            'last_oscillation_event': self.last_event or 'none',
            'last_fault': self.last_fault or 'none',
        }
        if self.session is not None:
            monitor = self.session.monitor
            values.update({
                'capacity': f'{self.session.capacity:.3f}',
                'fatigue_state': monitor.state.value,
                'time_left_s': (f'{self.last_session[2]:.0f}' if self.last_session
                                and math.isfinite(self.last_session[2]) else 'none'),
                'ilc': ('off' if self.session.ilc is None else
                        f'task {self.session.ilc.task_key or "none"}'),
            })
            if monitor.state.value in ('warn', 'unreachable') and level is Level.INFO:
                level, message = Level.WARN, f'control running; fatigue {monitor.state.value}'
        return Diagnostics(level, message, values)
