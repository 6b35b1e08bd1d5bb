# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
A virtual person in closed loop, offline: the rig, the angle filter and the control loop.

Faster than real time and free of I/O, for tests and benchmarks of the controller
and its guards. :class:`VirtualPerson` is the rig (:class:`~wrist_fes.sim.rig.VirtualRig`)
with the complementary filter, calibrated at rest as ``angle_filter`` does at start
(so the measured angle is 0 deg at rest). :func:`run_step` drives a
:class:`~wrist_fes.control.loop.ControlLoop` with the loop's own timing: every
100 Hz IMU sample goes to :meth:`ControlLoop.on_angle` on the rig's clock (the
loop decimates to 50 Hz), and each command is delivered from the next pulse on,
as the stimulator does. The true angle (relative to the true rest angle, the
filter's zero) is recorded beside the measured one.
"""

from dataclasses import dataclass, field, replace

import numpy as np

from wrist_fes.control.check import CheckSettings, judge_step, TuningCheck
from wrist_fes.control.guard import Cause, Guard
from wrist_fes.control.loop import ControlLoop
from wrist_fes.control.oscillation import OscillationSettings
from wrist_fes.control.pid import PidGains
from wrist_fes.control.wiener_pid import WienerPid, WienerPidConfig
from wrist_fes.estimation.complementary import FilterConfig, FilterState, update
from wrist_fes.estimation.rest import apply_calibration, BiasCalibrator
from wrist_fes.model.wiener import WienerModel
from wrist_fes.sim.physiology import SubjectProfile
from wrist_fes.sim.rig import VirtualRig

REST_THRESHOLD_G = 0.15  # the rig's MPU6050 offsets need the looser rest threshold
CALIBRATION_S = 2.0
DISARMED_SAMPLES = 3  # angles (10 ms each) through the loop after a disarm: one held step


class VirtualPerson:
    """
    The rig with the calibrated angle filter.

    :param subject: virtual subject code (ignored when ``profile`` is given).
    :param seed: seed of the person and the sensor.
    :param profile: a custom physiology.
    :raises RuntimeError: if the wrist does not come to rest for the calibration in 30 s.
    """

    def __init__(self, subject: str = 'S1', seed: int = 0,
                 profile: SubjectProfile | None = None) -> None:
        """Rest until the filter's bias and tare calibration accepts, then start."""
        self.rig = VirtualRig(subject, seed, profile=profile)
        self.config = FilterConfig(rest_accel_threshold_g=REST_THRESHOLD_G)
        self.state = FilterState()
        calibrator = BiasCalibrator(self.config, CALIBRATION_S)
        for _ in range(30):
            for reading in self.rig.rest(1.0):
                calibrator.add(reading)
                self.state, _ = update(self.config, self.state, reading)
            result = calibrator.evaluate()
            if result.ok:
                break
        else:
            raise RuntimeError(f'rest calibration refused for 30 s: {result.reason}')
        self.state = apply_calibration(self.state, result)
        self.angle = self.state.angle_deg
        self.true_rest_deg = self.rig.true_angle_deg

    @property
    def true_angle_deg(self) -> float:
        """Return the true angle relative to the true rest angle (deg; the filter's zero)."""
        return self.rig.true_angle_deg - self.true_rest_deg

    def sample(self, pw_us: float) -> float:
        """Advance 10 ms delivering ``pw_us``; return the new filtered angle (deg)."""
        self.rig.advance_us(10_000, pw_us)
        self.state, out = update(self.config, self.state, self.rig.sample())
        if out.valid:
            self.angle = out.angle_deg
        return self.angle

    def rest(self, seconds: float) -> None:
        """Rest without stimulation for ``seconds`` (s)."""
        for _ in range(int(round(seconds / 0.01))):
            self.sample(0.0)


@dataclass(eq=False)
class StepTrace:
    """
    One closed-loop step, recorded per control step.

    The time from the step (s), the measured and true angles (deg), the command
    (us), the guard's cause and reason ('' while control runs), and the log lines
    of the loop.
    """

    reference_deg: float
    start_deg: float
    t_s: list[float] = field(default_factory=list)
    measured_deg: list[float] = field(default_factory=list)
    true_deg: list[float] = field(default_factory=list)
    pw_us: list[float] = field(default_factory=list)
    causes: list[Cause | None] = field(default_factory=list)
    reasons: list[str] = field(default_factory=list)
    notes: list[str] = field(default_factory=list)

    @property
    def first_stop_s(self) -> float | None:
        """Return when the oscillation guard first stopped stimulation (s), or None."""
        return next((t for t, c in zip(self.t_s, self.causes) if c is Cause.OSCILLATION),
                    None)


def make_loop(values: dict, model: WienerModel, gains: PidGains | None = None,
              oscillation_guard: bool = True) -> ControlLoop:
    """
    Return the control loop ``wiener_pid`` builds from a subject's values.

    :param gains: other gains than the file's.
    :param oscillation_guard: False leaves the oscillation guard out (a baseline only).
    """
    config = WienerPidConfig.from_subject(values)
    if gains is not None:
        config = replace(config, gains=gains)
    guard = Guard(values['safety.feedback_timeout_s'], values['safety.angle_max_deg'])
    settings = OscillationSettings.from_values(values) if oscillation_guard else None
    return ControlLoop(WienerPid(config, model), guard, settings)


def run_step(person: VirtualPerson, loop: ControlLoop, reference_deg: float,
             seconds: float) -> StepTrace:
    """
    Arm, command ``reference_deg`` for ``seconds``, then 0 deg for 0.5 s and disarm.

    :returns: the trace of the step (the 0.5 s back to 0 deg not included).
    """
    t0 = person.rig.t_s
    trace = StepTrace(float(reference_deg), person.angle)
    loop.on_armed(True)
    loop.on_reference(reference_deg)
    pw = 0.0
    for _ in range(int(round(seconds / 0.01))):
        angle = person.sample(pw)
        command = loop.on_angle(person.rig.t_s, angle)
        if command is not None:
            pw = command.pulse_width_us
            trace.causes.append(command.cause)
            trace.reasons.append(command.reason)
            trace.notes += [n.text for n in command.notes]
            trace.t_s.append(person.rig.t_s - t0)
            trace.measured_deg.append(angle)
            trace.true_deg.append(person.true_angle_deg)
            trace.pw_us.append(pw)
    loop.on_reference(0.0)
    for _ in range(50):
        command = loop.on_angle(person.rig.t_s, person.sample(pw))
        pw = command.pulse_width_us if command is not None else pw
    loop.on_armed(False)
    # The node keeps receiving angles while disarmed: its next step holds 0 us and
    # resets the controller (integral, derivative). Without this the next step
    # started from the integral left by this one.
    for _ in range(DISARMED_SAMPLES):
        loop.on_angle(person.rig.t_s, person.sample(0.0))
    return trace


def run_check(person: VirtualPerson, values: dict, model: WienerModel, reference_deg: float,
              settings: CheckSettings = CheckSettings()) -> TuningCheck:
    """
    Run the tuning check offline on a virtual person (what ``wrist-fes check`` does live).

    Each round builds a fresh control loop with the round's gains (``wiener_pid`` is
    restarted per round); each step is judged on the measured angle.
    """
    check = TuningCheck(PidGains(values['control.kp'], values['control.ki'],
                                 values['control.kd'], values['control.n']), settings,
                        tuned_offset_us=values['control.offset_us'])
    while not check.done:
        loop = make_loop({**values, 'control.offset_us': check.offset_us}, model, check.gains)
        steps = []
        for _ in range(settings.steps):
            events = loop.oscillation.events
            trace = run_step(person, loop, reference_deg, settings.step_s)
            acted = loop.oscillation.events > events
            steps.append(judge_step(np.array(trace.t_s), np.array(trace.measured_deg),
                                    reference_deg, trace.start_deg, settings, acted))
            person.rest(settings.rest_s)
        check.record(steps)
    return check
