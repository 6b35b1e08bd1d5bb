# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The controller of a whole session: profile feedforward, learning and fatigue around the PID.

One :meth:`SessionController.step` per control period (time injected, s) runs::

    capacity c   <- CapacityEstimator(previous command, measured angle)
    inverse      <- the sigmoid with ceiling c a                      (fatigue.adapt)
    u_ff         <- ModelFeedforward(preview, c)                       (a profile is playing)
                    or the configured law (static inverse or dead-zone offset)
    u_ff        += ILC correction at this sample of the repetition      (ilc.enabled)
    u            = WienerPid(reference, angle, u_ff, ceiling)
    fatigue      <- FatigueMonitor(reference, angle, u, c): warn, unreachable,
                    ramp-down ceiling, disarm

``wrist/reference`` stays the controller's one input: the :class:`Preview` (the
next samples of the profile, its task and repetition, from the profile node) only
adds what is known ahead. A preview is used while it is fresh (at most
``preview_timeout_s`` old) and agrees with the reference in force (within 0.5 deg);
otherwise (``ros2 topic pub``, a paused profile) the configured law runs as before.

The learning (:class:`~wrist_fes.control.ilc.IterativeLearning`) starts a
repetition when the preview names a new one, learns when it ends, and resets on
a new task. It records, per sample, the error, the model's inverse slope at the
reference (us per deg, scaled by c) and the command without its correction.
"""

from collections.abc import Mapping
from dataclasses import dataclass, field, fields
import math
from typing import Any

from wrist_fes.control.fatigue import CapacityEstimate, CapacityEstimator, CapacitySettings
from wrist_fes.control.fatigue import FatigueMonitor, FatigueSettings, FatigueState, FatigueStatus
from wrist_fes.control.feedforward import ModelFeedforward
from wrist_fes.control.ilc import IlcConfig, IlcUpdate, IterativeLearning
from wrist_fes.control.wiener_pid import ControlStep, WienerPid
from wrist_fes.errors import ConfigError
from wrist_fes.hardware import CONTROL_PERIOD_S
from wrist_fes.model.wiener import WienerModel
from wrist_fes.param_spec import check_all, ParamSpec

FF_MODES = ('configured', 'model')
MAX_SLOPE_US_PER_DEG = 20.0  # us/deg; the inverse slope near the threshold is capped
PREVIEW_MATCH_DEG = 0.5  # deg; a preview must agree with the reference in force


@dataclass(frozen=True, slots=True)
class Preview:
    """
    What the profile knows ahead, as received.

    ``values_deg`` are the references from the time of publication on, one per
    ``period_s`` (the first equals the ``wrist/reference`` sample published with
    it); ``task_key`` and ``repetition`` name the repetition of a repeated task
    ('' and 0 outside one); ``index`` is the first value's sample within the
    repetition and ``samples`` the repetition's length; ``received_s`` is when it
    arrived (the controller's clock, s).
    """

    values_deg: tuple[float, ...]
    received_s: float
    period_s: float = CONTROL_PERIOD_S
    task_key: str = ''
    repetition: int = 0
    index: int = 0
    samples: int = 0

    def shifted(self, now_s: float) -> tuple[int, tuple[float, ...]]:
        """Return (whole periods since arrival, the preview from now on)."""
        shift = max(0, int(round((now_s - self.received_s) / self.period_s)))
        values = self.values_deg[shift:] if shift < len(self.values_deg) \
            else self.values_deg[-1:]
        return shift, values


@dataclass(frozen=True)
class SessionSettings:
    """
    What the session controller adds to the PID (units in the names).

    :param ff_mode: 'model' (the model inverse along a preview) or 'configured'.
    :param ff_lead_s: extra preview beyond the model's delay (s).
    :param adapt: use the capacity estimate in the inverse and the feedforward.
    :param ilc: learning settings, or None for no learning.
    :param capacity: the estimator's settings.
    :param fatigue: the policy's settings.
    :param preview_timeout_s: a preview older than this is not used (s).
    :param floor_deg: while a preview is used, the PID's sigmoid inverse clamps angles
        below this (deg; wiener mode): near rest the feedforward acts, not the log.
    """

    ff_mode: str = 'model'
    ff_lead_s: float = 0.1
    adapt: bool = True
    ilc: IlcConfig | None = None
    capacity: CapacitySettings = field(default_factory=CapacitySettings)
    fatigue: FatigueSettings = field(default_factory=FatigueSettings)
    preview_timeout_s: float = 0.1
    floor_deg: float = 2.0

    def __post_init__(self) -> None:
        """Check the mode and the timeout."""
        if self.ff_mode not in FF_MODES:
            raise ConfigError(f'control.ff_mode={self.ff_mode!r} is unknown: allowed '
                              + ', '.join(FF_MODES))
        if not isinstance(self.adapt, bool):
            raise ConfigError(f'fatigue.adapt={self.adapt!r} must be true or false')
        if not (math.isfinite(self.preview_timeout_s) and 0.0 < self.preview_timeout_s <= 1.0):
            raise ConfigError(f'preview_timeout_s={self.preview_timeout_s!r} is out of range: '
                              'allowed (0, 1] s')


@dataclass(frozen=True, slots=True)
class SessionStep:
    """One step: the PID's step, the fatigue verdict, the capacity, what the ILC did."""

    control: ControlStep
    fatigue: FatigueStatus
    capacity: CapacityEstimate
    preview_used: bool
    ilc_correction_us: float
    ilc_update: IlcUpdate | None
    disarm: bool


class SessionController:
    """
    The session controller (see the module docstring).

    :param pid: the configured Wiener-inverse (or plain) PID; it owns pw_max.
    :param model: the identified model.
    :param settings: what to add.
    """

    def __init__(self, pid: WienerPid, model: WienerModel,
                 settings: SessionSettings = SessionSettings()) -> None:
        """Wire the parts; start at capacity 1, no learning, fatigue OK."""
        self.pid = pid
        self.model = model
        self.settings = settings
        pw_max = pid.config.pw_max_us
        self.feedforward = ModelFeedforward(model, pw_max, settings.ff_lead_s,
                                            pid.config.margin_deg)
        self.estimator = CapacityEstimator(model, settings.capacity)
        self.monitor = FatigueMonitor(model, pw_max, settings.fatigue)
        self.ilc = IterativeLearning(settings.ilc) if settings.ilc is not None else None
        self._last_command = 0.0
        self._repetition: tuple[str, int] | None = None

    @property
    def capacity(self) -> float:
        """Return the current capacity estimate (-)."""
        return self.estimator.capacity

    def reset(self) -> None:
        """Reset for a new start (a re-arm): PID, learning's repetition, fatigue policy."""
        self.pid.reset()
        self.monitor.reset()
        self._end_repetition()
        self._last_command = 0.0

    def rearm(self) -> None:
        """Start the fatigue policy over: the stimulator armed again (after a ramp-down)."""
        self.monitor.reset()

    def hold(self, reference_deg: float, measured_deg: float, reason: str) -> ControlStep:
        """
        Return a 0 us step with ``reason`` (a guard holds the output at 0).

        The PID resets and the repetition being learned ends; the fatigue policy keeps
        its state (a ramp-down stays done until :meth:`rearm`), and the capacity
        estimator advances one period at the last command (the model sees 0 us next).
        """
        self.pid.reset()
        self._end_repetition()
        if math.isfinite(measured_deg):
            self.estimator.update(self._last_command, measured_deg)
        self._last_command = 0.0
        return self.pid.hold(reference_deg, measured_deg, reason)

    def _end_repetition(self) -> IlcUpdate | None:
        if self.ilc is None or self._repetition is None or not self.ilc.active:
            self._repetition = None
            return None
        self._repetition = None
        return self.ilc.end()

    def _learning(self, preview: Preview | None, now_s: float) -> tuple[int, IlcUpdate | None]:
        """Follow the repetitions; return (this sample's index or -1, a finished update)."""
        if self.ilc is None:
            return -1, None
        if preview is None or not preview.task_key or preview.samples < 2:
            return -1, self._end_repetition()
        shift, _ = preview.shifted(now_s)
        index = preview.index + shift
        current = (preview.task_key, preview.repetition)
        update = None
        if current != self._repetition:
            update = self._end_repetition()
            self.ilc.begin(preview.task_key, preview.repetition, preview.samples)
            self._repetition = current
        return (index if index < preview.samples else -1), update

    def _fresh(self, preview: Preview | None, now_s: float,
               reference_deg: float) -> Preview | None:
        if preview is None or self.settings.ff_mode != 'model':
            return None
        if not 0.0 <= now_s - preview.received_s <= self.settings.preview_timeout_s:
            return None
        first = min(max(preview.values_deg[0], 0.0), self.pid.config.angle_max_deg) \
            if preview.values_deg else math.nan
        if not abs(first - reference_deg) <= PREVIEW_MATCH_DEG:
            return None
        return preview

    def inverse_slope(self, reference_deg: float, capacity: float) -> float:
        """Return du/dy of the model's static curve at ``reference_deg`` (us/deg, capped)."""
        if reference_deg <= 1.0:
            return 0.0
        ff = self.feedforward
        du = ff.static_us(reference_deg + 0.5, capacity) \
            - ff.static_us(reference_deg - 0.5, capacity)
        return min(max(du, 0.0), MAX_SLOPE_US_PER_DEG)

    def step(self, now_s: float, reference_deg: float, measured_deg: float, dt_s: float,
             preview: Preview | None = None) -> SessionStep:
        """
        Run one control period (see the module docstring).

        :param now_s: the caller's steady clock (s).
        :param reference_deg: the reference in force (deg, clamped by the PID).
        :param measured_deg: the newest angle (deg).
        :param dt_s: time since the previous step (s).
        :param preview: the newest preview received, if any.
        """
        estimate = self.estimator.update(self._last_command, measured_deg)
        capacity = estimate.capacity if self.settings.adapt else 1.0
        self.pid.set_capacity(min(max(capacity, 0.2), 1.5))
        reference = self.pid.clamp_reference(reference_deg) \
            if math.isfinite(reference_deg) else reference_deg
        used = self._fresh(preview, now_s, reference)
        index, update = self._learning(used, now_s)
        correction = self.ilc.correction_us(index) if self.ilc is not None and index >= 0 \
            else 0.0
        feedforward = None
        self.pid.set_inverse_floor(self.settings.floor_deg if used is not None else 0.0)
        if used is not None:
            _, ahead = used.shifted(now_s)
            feedforward = self.feedforward.dynamic_us(ahead, capacity) + correction
        elif self.pid.config.feedforward and math.isfinite(reference):
            feedforward = self.feedforward.static_us(reference, capacity)
        status = self.monitor.update(now_s, reference, measured_deg, self._last_command,
                                     estimate.capacity)
        ceiling = status.ceiling_us if status.state in (FatigueState.RAMP_DOWN,
                                                        FatigueState.DISARM) else None
        control = self.pid.update(reference_deg, measured_deg, dt_s, feedforward_us=feedforward,
                                  ceiling_us=ceiling)
        if self.ilc is not None and index >= 0 and math.isfinite(measured_deg):
            pw_max = self.pid.config.pw_max_us
            self.ilc.record(index, reference - measured_deg,
                            self.inverse_slope(reference, capacity),
                            min(max(control.output_us - correction, 0.0), pw_max),
                            control.output_us >= pw_max - 0.5)
        self._last_command = control.output_us
        return SessionStep(control, status, estimate, used is not None, correction, update,
                           status.state == FatigueState.DISARM)


def _default(cls: type, name: str) -> Any:
    """Return the default of dataclass field ``name`` of ``cls`` (written once, there)."""
    return next(f.default for f in fields(cls) if f.name == name)


# The session controller's node parameters (wiener_pid; read-only): defaults are the
# dataclasses' own.
PARAMETERS: tuple[ParamSpec, ...] = (
    ParamSpec('session.enabled', 'bool', doc='the session controller around the PID: '
              'feedforward along a profile preview, capacity estimate, fatigue policy',
              default=True),
    ParamSpec('session.ff_lead_s', 'float', 0.0, 1.0, 's', 'extra preview of the model-inverse '
              'feedforward beyond the model delay', default=_default(SessionSettings,
                                                                     'ff_lead_s')),
    ParamSpec('session.adapt', 'bool', doc='use the capacity estimate in the inverse and the '
              'feedforward', default=_default(SessionSettings, 'adapt')),
    ParamSpec('ilc.enabled', 'bool', doc='iterative learning over the repetitions of a '
              'repeated task', default=False),
    ParamSpec('ilc.gain', 'float', 0.0, 1.5, '-', 'fraction of one model inversion learned '
              'per repetition', default=_default(IlcConfig, 'gain'), low_open=True),
    ParamSpec('ilc.lead_s', 'float', 0.0, 1.0, 's', 'the error this much later teaches a '
              'sample', default=_default(IlcConfig, 'lead_s')),
    ParamSpec('ilc.q_cutoff_hz', 'float', 0.1, 20.0, 'Hz', 'cutoff of the zero-phase '
              'robustness filter', default=_default(IlcConfig, 'q_cutoff_hz')),
    ParamSpec('ilc.max_step_us', 'float', 0.0, 350.0, 'us', 'learning-rate limit: largest '
              'change per repetition and sample', default=_default(IlcConfig, 'max_step_us'),
              low_open=True),
    ParamSpec('fatigue.window_s', 'float', 1.0, 600.0, 's', 'forgetting time of the capacity '
              'estimate', default=_default(CapacitySettings, 'window_s')),
    ParamSpec('fatigue.warn_s', 'float', 0.0, 3600.0, 's', 'warn when the predicted time '
              'left is below this', default=_default(FatigueSettings, 'warn_s')),
    ParamSpec('fatigue.tolerance_deg', 'float', 0.1, 30.0, 'deg', 'the angle this far short '
              'at pw_max counts as unreachable', default=_default(FatigueSettings,
                                                                  'tolerance_deg')),
    ParamSpec('fatigue.saturation_s', 'float', 0.1, 600.0, 's', 'that long at pw_max and '
              'short: unreachable', default=_default(FatigueSettings, 'saturation_s')),
    ParamSpec('fatigue.rampdown_after_s', 'float', 0.0, 3600.0, 's', 'unreachable this long: '
              'ramp down and disarm', default=_default(FatigueSettings, 'rampdown_after_s')),
    ParamSpec('fatigue.rampdown_s', 'float', 0.0, 60.0, 's', 'length of the ramp-down to 0 us',
              default=_default(FatigueSettings, 'rampdown_s')),
)


def settings_from_values(values: Mapping[str, Any], pw_max_us: float) -> SessionSettings | None:
    """
    Return the session settings of parameter ``values`` (None if ``session.enabled`` is off).

    :raises ConfigError: naming a value out of range.
    """
    v = check_all(PARAMETERS, values)
    if not v['session.enabled']:
        return None
    ilc = IlcConfig(pw_max_us=pw_max_us, gain=v['ilc.gain'], lead_s=v['ilc.lead_s'],
                    q_cutoff_hz=v['ilc.q_cutoff_hz'], max_step_us=v['ilc.max_step_us']) \
        if v['ilc.enabled'] else None
    return SessionSettings(
        ff_lead_s=v['session.ff_lead_s'], adapt=v['session.adapt'], ilc=ilc,
        capacity=CapacitySettings(window_s=v['fatigue.window_s']),
        fatigue=FatigueSettings(warn_s=v['fatigue.warn_s'],
                                tolerance_deg=v['fatigue.tolerance_deg'],
                                saturation_s=v['fatigue.saturation_s'],
                                rampdown_after_s=v['fatigue.rampdown_after_s'],
                                rampdown_s=v['fatigue.rampdown_s']))
