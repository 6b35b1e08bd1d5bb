# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Offline session simulation for the session benchmark: a virtual person, a controller, a profile.

Faster than real time and free of ROS: the virtual rig (physiology + MPU6050) with the
complementary filter, stepped one 20 ms stimulation period at a time; the
controller sees the filtered angle, the metrics use the true angle (minus the
person's resting angle, as the filter's tare does). Used by ``bench_session.py``.
"""

from collections.abc import Callable
from dataclasses import dataclass, field
import math

import numpy as np

from wrist_fes.control.pid import PidGains
from wrist_fes.control.profiles import CheckedProfile
from wrist_fes.control.session import Preview, SessionController, SessionSettings
from wrist_fes.control.wiener_pid import WienerPid, WienerPidConfig
from wrist_fes.estimation.complementary import FilterConfig, FilterState, update
from wrist_fes.estimation.offsets import ArcAccumulator
from wrist_fes.estimation.rest import apply_calibration, BiasCalibrator, calibrate_at_rest
from wrist_fes.hardware import CONTROL_PERIOD_S
from wrist_fes.identification.export import subject_values
from wrist_fes.identification.fit import identify
from wrist_fes.identification.ramp import ramp_profile
from wrist_fes.identification.trials import find_trials
from wrist_fes.model.wiener import WienerModel
from wrist_fes.sim.physiology import SubjectProfile, with_fatigue
from wrist_fes.sim.rig import SAMPLE_PERIOD_US, subject_profile, VirtualRig

DT = CONTROL_PERIOD_S
PREVIEW_SAMPLES = 25  # 0.5 s ahead, as the profile node publishes


class Person:
    """A virtual person with the IMU and the calibrated complementary filter."""

    def __init__(self, subject: str, profile: SubjectProfile, seed: int) -> None:
        """Create the rig and calibrate the filter at rest (as the node does at start)."""
        self.rig = VirtualRig(subject, seed, profile=profile)
        self.config = FilterConfig(rest_accel_threshold_g=0.15)
        self.state = FilterState()
        calibrator = BiasCalibrator(self.config, 2.0)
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
        self.calibrator = calibrator
        self.arc = ArcAccumulator(self.config)
        self.angle = self.state.angle_deg
        self.rest_deg = self.rig.true_angle_deg
        self.log: dict[str, list[float]] = {'t': [], 'pw': [], 'angle': []}

    @property
    def true_angle_deg(self) -> float:
        """Return the true angle minus the resting angle at calibration (deg)."""
        return self.rig.true_angle_deg - self.rest_deg

    @property
    def fitness(self) -> float:
        """Return the Riener fitness of the simulated muscle (-)."""
        return self.rig.wrist.fitness

    @property
    def torque_capacity(self) -> float:
        """Return the torque multiplier now: fitness times the burst's gain (-)."""
        return self.rig.wrist.fitness * self.rig.wrist.burst_gain

    def period(self, pw_us: float) -> float:
        """Deliver one 20 ms pulse period; return the newest filtered angle (deg)."""
        self.log['t'].append(self.rig.t_s)
        self.log['pw'].append(pw_us)
        for reading in self.rig.pulse(pw_us):
            self._feed(reading)
            self.state, out = update(self.config, self.state, reading)
            if out.valid:
                self.angle = out.angle_deg
                self.log['angle'].append(out.angle_deg)
        return self.angle

    def _feed(self, reading) -> None:
        self.calibrator.add(reading)
        self.arc.add(reading, self.state.bias_rad_s)

    def calibrate(self) -> str:
        """
        Recalibrate at rest as ``angle_filter/calibrate`` does before tracking.

        Bias, tare and the accelerometer offsets fitted to the arc of the ramps
        (:func:`wrist_fes.estimation.rest.calibrate_at_rest`); rests 3 s first.
        """
        self.rest(3.0)
        done = calibrate_at_rest(self.config, self.calibrator, self.arc)
        if not done.calibration.ok:
            raise RuntimeError(f'calibration at rest refused: {done.calibration.reason}')
        self.config = done.config
        self.state = apply_calibration(self.state, done.calibration)
        self.rest_deg = self.rig.true_angle_deg
        self.angle = self.state.angle_deg
        return done.arc_note

    def rest(self, seconds: float) -> None:
        """Rest at 0 us for ``seconds``."""
        for _ in range(int(round(seconds / DT))):
            self.period(0.0)


def make_person(code: str, seed: int, fatigue: str) -> Person:
    """Return a fresh virtual person of subject ``code`` with a fatigue preset."""
    return Person(code, with_fatigue(subject_profile(code), fatigue), seed)


@dataclass(frozen=True)
class Identified:
    """
    An identification of one person.

    The subject values, the calibration's note, and ``mean_capacity``: the mean
    torque multiplier (fitness x burst gain) during the ramps.
    """

    values: dict
    mean_capacity: float
    calibration: str


def identify_person(person: Person, trials: int, rest_s: float, seed: int,
                    subject_id: str) -> Identified:
    """Run the ramp session on ``person`` (it tires), fit and export the subject values."""
    pw_t: list[float] = []
    pw_v: list[float] = []
    ang_t: list[float] = []
    ang_v: list[float] = []
    fitness: list[float] = []

    def period(pw: float) -> None:
        pw_t.append(person.rig.t_s)
        pw_v.append(pw)
        for _ in range(2):
            person.rig.advance_us(SAMPLE_PERIOD_US, pw)
            reading = person.rig.sample()
            person._feed(reading)
            person.state, out = update(person.config, person.state, reading)
            if out.valid:
                ang_t.append(out.t_s)
                ang_v.append(out.angle_deg)
                person.angle = out.angle_deg

    for _ in range(trials):
        for _ in range(int(round(rest_s / DT))):
            period(0.0)
        for pw in ramp_profile():
            period(float(pw))
            fitness.append(person.torque_capacity)
    for _ in range(int(round(rest_s / DT))):
        period(0.0)
    report = identify(find_trials(pw_t, pw_v, ang_t, ang_v), seed=seed)
    note = person.calibrate()
    return Identified(subject_values(report, subject_id), float(np.mean(fitness)), note)


@dataclass(frozen=True)
class Law:
    """One tuned control law (what ``wrist-fes tune`` writes)."""

    label: str
    mode: str
    feedforward: bool
    gains: PidGains
    offset_us: float
    cost: float = math.nan

    def config(self, values: dict) -> WienerPidConfig:
        """Return the PID configuration of this law for a subject."""
        return WienerPidConfig.from_subject(values, mode=self.mode, feedforward=self.feedforward,
                                            gains=self.gains, offset_us=self.offset_us)


@dataclass
class Run:
    """The per-period record of one profile run (true angle in deg, tared)."""

    t: list[float] = field(default_factory=list)
    reference: list[float] = field(default_factory=list)
    angle: list[float] = field(default_factory=list)
    measured: list[float] = field(default_factory=list)
    pw: list[float] = field(default_factory=list)
    capacity: list[float] = field(default_factory=list)
    fitness: list[float] = field(default_factory=list)
    torque: list[float] = field(default_factory=list)
    state: list[str] = field(default_factory=list)
    reachable: list[float] = field(default_factory=list)
    messages: list[tuple[float, str, str]] = field(default_factory=list)
    disarmed_at: float | None = None

    def arrays(self) -> dict[str, np.ndarray]:
        """Return every record as a numpy array."""
        return {k: np.asarray(getattr(self, k)) for k in (
            't', 'reference', 'angle', 'measured', 'pw', 'capacity', 'fitness', 'torque')}


Controller = Callable[[float, float, float, Preview | None], tuple[float, object]]


def session_controller(values: dict, law: Law, settings: SessionSettings) -> SessionController:
    """Return the session controller for ``law`` on the subject ``values``."""
    model = WienerModel.from_subject(values)
    return SessionController(WienerPid(law.config(values), model), model, settings)


def run_profile(person: Person, checked: CheckedProfile, controller: object,
                run: Run | None = None, t0: float = 0.0,
                stop_on_disarm: bool = True, reach_us: float | None = None) -> Run:
    """
    Play a checked profile on a person; return the record (times from ``t0``).

    ``controller`` is a :class:`SessionController` (it gets the preview) or a
    :class:`WienerPid` (the reference only).

    With ``reach_us`` the record holds, per period, the angle the person's muscle could
    hold at that pulse width (the simulator's truth, minus the resting angle).
    """
    run = run if run is not None else Run()
    n = int(round(checked.duration_s / DT))
    for k in range(n):
        t = k * DT
        ahead = checked.lookahead(t, PREVIEW_SAMPLES)
        reference = ahead.values_deg[0]
        y = person.angle
        if isinstance(controller, SessionController):
            preview = Preview(ahead.values_deg, t, DT, ahead.task_key, ahead.repetition,
                              ahead.index, ahead.samples)
            result = controller.step(t0 + t, reference, y, DT, _shift(preview, t0))
            pw = result.control.output_us
            run.capacity.append(result.capacity.capacity)
            run.state.append(result.fatigue.state.value)
            if result.fatigue.message:
                run.messages.append((t0 + t, result.fatigue.level, result.fatigue.message))
            if result.disarm and run.disarmed_at is None:
                run.disarmed_at = t0 + t
        else:
            pw = controller.update(reference, y, DT).output_us
            run.capacity.append(math.nan)
            run.state.append('')
        run.t.append(t0 + t)
        run.reference.append(reference)
        run.measured.append(y)
        run.pw.append(pw)
        run.fitness.append(person.fitness)
        run.torque.append(person.torque_capacity)
        run.angle.append(person.true_angle_deg)
        if reach_us is not None and k % 10 == 0:
            run.reachable.append(person.rig.wrist.static_angle_deg(reach_us) - person.rest_deg)
        person.period(pw)
        if stop_on_disarm and run.disarmed_at is not None:
            break
    return run


def _shift(preview: Preview, t0: float) -> Preview:
    return Preview(preview.values_deg, preview.received_s + t0, preview.period_s,
                   preview.task_key, preview.repetition, preview.index, preview.samples)
