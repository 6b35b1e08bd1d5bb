# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The control loop on a fake clock: decimation, dt, lost feedback, disarm, output check."""

import math

import pytest

from wrist_fes.control.guard import Cause, Guard
from wrist_fes.control.loop import ControlLoop, Level, STATE_FIELDS
from wrist_fes.control.oscillation import OscillationSettings
from wrist_fes.control.pid import PidGains
from wrist_fes.control.wiener_pid import ControlStep, WienerPid, WienerPidConfig
from wrist_fes.hardware import CONTROL_PERIOD_S
from wrist_fes.model.wiener import WienerModel

MODEL = WienerModel.paper('S1')
GAINS = PidGains(kp=0.05, ki=0.04, kd=0.0, n=20.0)
TIMEOUT_S = 0.1


class SpyPid(WienerPid):
    """The real controller, recording the dt of every update."""

    def __init__(self, *args, **kwargs) -> None:
        self.dts: list[float] = []
        super().__init__(*args, **kwargs)

    def update(self, reference_deg, measured_deg, dt_s):
        self.dts.append(dt_s)
        return super().update(reference_deg, measured_deg, dt_s)


class BrokenPid(WienerPid):
    """A controller whose step says it refused its own output (the last check's case)."""

    def update(self, reference_deg, measured_deg, dt_s):
        return ControlStep(reference_deg, measured_deg, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                           0.0, True, 'output nan us is outside 0 to 277 us: held at 0')


def _loop(cls=SpyPid, oscillation=OscillationSettings(), **config) -> ControlLoop:
    fields = {'gains': GAINS, 'pw_max_us': 277.0, 'angle_max_deg': 70.0, **config}
    return ControlLoop(cls(WienerPidConfig(**fields), MODEL), Guard(TIMEOUT_S, 70.0),
                       oscillation)


def _running(loop: ControlLoop, t: float = 0.0, reference: float = 30.0) -> float:
    """Arm, send a reference, feed one angle; return the time of that step."""
    loop.on_armed(True)
    loop.on_reference(reference)
    command = loop.on_angle(t, 10.0)
    assert command is not None and command.reason == '' and command.pulse_width_us > 0.0
    return t


def _stream(loop: ControlLoop, t0: float, t1: float, angle: float = 10.0, period: float = 0.01):
    """Feed angles at 100 Hz from t0 (exclusive) to t1; return the commands."""
    out = []
    k = 1
    while t0 + k * period <= t1 + 1e-9:
        command = loop.on_angle(t0 + k * period, angle)
        if command is not None:
            out.append(command)
        k += 1
    return out


def test_angles_at_100_hz_give_commands_at_50_hz():
    loop = _loop()
    _running(loop)
    commands = _stream(loop, 0.0, 1.0)
    assert len(commands) == 50
    assert all(0.0 < c.pulse_width_us <= 277.0 for c in commands)
    assert len(commands[0].state) == len(STATE_FIELDS)


def test_dt_is_the_elapsed_time_and_the_nominal_period_after_a_gap_or_a_hold():
    loop = _loop()
    _running(loop)
    loop.on_angle(0.021, 10.0)  # elapsed 21 ms
    loop.on_angle(0.200, 10.0)  # 179 ms > MAX_DT_S: nominal period
    loop.on_angle(0.218, 10.0)
    assert loop.controller.dts[0] == CONTROL_PERIOD_S  # first active step
    assert loop.controller.dts[1] == pytest.approx(0.021)
    assert loop.controller.dts[2] == CONTROL_PERIOD_S
    assert loop.controller.dts[3] == pytest.approx(0.018)


def test_an_angle_more_than_3_ms_before_the_step_is_due_is_not_stepped():
    loop = _loop()
    _running(loop)  # step at 0: due 0.020
    assert loop.on_angle(0.010, 10.0) is None
    assert loop.on_angle(0.0165, 10.0) is None
    assert loop.on_angle(0.0175, 10.0) is not None


def test_one_sample_a_few_ms_late_does_not_skip_the_next_period():
    loop = _loop()
    _running(loop)  # step at 0; due 0.020
    assert loop.on_angle(0.010, 10.0) is None
    assert loop.on_angle(0.026, 10.0) is not None  # the 20 ms sample, 6 ms late
    assert loop.on_angle(0.0305, 10.0) is None  # the 30 ms sample
    step = loop.on_angle(0.040, 10.0)  # the 40 ms sample: on the grid, 14 ms after
    assert step is not None  # a 15 ms rule from the last step skipped it (30 ms gap)
    assert loop.on_angle(0.050, 10.0) is None
    assert loop.on_angle(0.060, 10.0) is not None


def test_late_samples_lose_no_period_where_the_last_step_rule_lost_one_in_a_hundred():
    import random
    rng = random.Random(3)
    times = []  # 60 s at 100 Hz: 0.4 ms jitter, 2 % of the samples 5-15 ms late, in order
    for k in range(1, 6001):
        late = rng.uniform(0.0, 0.0004) + (rng.uniform(0.005, 0.015) if rng.random() < 0.02
                                           else 0.0)
        times.append(max(0.01 * k + late, times[-1] if times else 0.0))
    loop = _loop()
    _running(loop)
    steps = [0.0] + [t for t in times if loop.on_angle(t, 10.0) is not None]
    old, last = [0.0], 0.0  # the rule before: the first angle 15 ms after the last step
    for t in times:
        if t - last >= 0.015:
            old.append(t)
            last = t
    assert 3000 <= len(steps) <= 3001  # one command per 20 ms period
    assert len(old) < 2980  # what the rule before gave on the same samples
    assert min(b - a for a, b in zip(steps, steps[1:])) >= 0.008


def test_samples_queued_by_a_stall_step_once_and_the_grid_restarts():
    loop = _loop()
    _running(loop)
    assert loop.on_angle(0.020, 10.0) is not None
    # a 45 ms stall: the 30, 40, 50 and 60 ms samples arrive together at 65 ms
    stepped = [loop.on_angle(0.065 + 1e-4 * k, 10.0) is not None for k in range(4)]
    assert stepped == [True, False, False, False]
    assert loop.on_angle(0.070, 10.0) is None  # 5 ms after the burst's step: too soon
    assert loop.on_angle(0.080, 10.0) is None  # due 85 ms: 5 ms early
    assert loop.on_angle(0.090, 10.0) is not None


def test_timer_is_silent_while_steps_run_and_while_the_angle_is_only_late():
    loop = _loop()
    _running(loop)
    assert loop.on_timer(0.02) is None  # a step ran 20 ms ago
    assert loop.on_timer(0.05) is None  # 50 ms old: late, within the 100 ms timeout


def test_lost_feedback_gives_zero_every_period_one_error_and_one_disarm():
    loop = _loop()
    _running(loop)
    commands = [loop.on_timer(0.02 * k) for k in range(1, 30)]
    zeros = [c for c in commands if c is not None]
    assert zeros and all(c.pulse_width_us == 0.0 for c in zeros)
    assert zeros[0].cause is Cause.STALE and 'stale' in zeros[0].reason
    first_late = next(k for k, c in enumerate(commands) if c is not None)
    assert (first_late + 1) * 0.02 > TIMEOUT_S  # nothing before the timeout
    assert len(zeros) == len(commands) - first_late  # then every period
    errors = [n for c in zeros for n in c.notes if n.level is Level.ERROR]
    assert len(errors) == 1 and '0 us: feedback stale' in errors[0].text
    assert sum(c.disarm for c in zeros) == 1


def test_after_lost_feedback_control_resumes_only_on_a_new_reference():
    loop = _loop()
    _running(loop)
    loop.on_timer(0.2)  # stale
    held = _stream(loop, 0.2, 0.5)
    assert held and all(c.pulse_width_us == 0.0 for c in held)
    assert held[-1].reason.startswith('waiting for a new reference after: feedback stale')
    loop.on_reference(30.0)
    resumed = _stream(loop, 0.5, 0.6)
    assert resumed[-1].pulse_width_us > 0.0 and resumed[-1].reason == ''


def test_unrequested_disarm_gives_zero_without_a_disarm_request_and_needs_a_reference():
    loop = _loop()
    _running(loop)
    loop.on_armed(False)
    command = loop.on_angle(0.02, 10.0)
    assert command.pulse_width_us == 0.0 and command.cause is Cause.NOT_ARMED
    assert not command.disarm and command.notes[0].level is Level.INFO
    loop.on_armed(True)
    assert loop.on_angle(0.04, 10.0).pulse_width_us == 0.0  # arming alone does not resume
    loop.on_reference(30.0)
    assert loop.on_angle(0.06, 10.0).pulse_width_us > 0.0


def test_over_angle_is_a_fault_logged_once():
    loop = _loop()
    _running(loop)
    commands = _stream(loop, 0.0, 0.2, angle=72.0)
    assert all(c.pulse_width_us == 0.0 and c.cause is Cause.OVER_LIMIT for c in commands)
    assert sum(c.disarm for c in commands) == 1
    assert sum(len(c.notes) for c in commands) == 1


def test_reference_rejected_when_not_finite_and_clamped_above_the_limit():
    loop = _loop()
    rejected = loop.on_reference(math.nan)
    assert rejected.value is None and 'rejected' in rejected.warning
    assert loop.guard.references_received == 0
    clamped = loop.on_reference(95.0)
    assert clamped.value == 70.0 and 'clamped to 70' in clamped.warning


def test_a_refused_controller_output_is_a_fault_and_never_sent():
    loop = _loop(cls=BrokenPid)
    loop.on_armed(True)
    loop.on_reference(30.0)
    command = loop.on_angle(0.0, 10.0)
    assert command.pulse_width_us == 0.0 and command.cause is Cause.CONTROLLER
    assert command.disarm and 'outside 0 to 277' in command.reason


def test_oscillation_first_reduces_the_gains_then_stops_with_a_disarm():
    loop = _loop(oscillation=OscillationSettings(window_s=2.0, amplitude_deg=1.0,
                                                 sign_changes=4, gain_factor=0.5))
    _running(loop, reference=30.0)
    t, commands = 0.0, []
    for k in range(1, 400):  # the angle swings +-5 deg around the reference at 2 Hz
        t = 0.01 * k
        angle = 30.0 + 5.0 * math.sin(2.0 * math.pi * 2.0 * t)
        command = loop.on_angle(t, angle)
        if command is not None:
            commands.append((t, command))
        if command is not None and command.cause is Cause.OSCILLATION:
            break
    warned = [(t, n) for t, c in commands for n in c.notes if n.level is Level.WARN]
    assert len(warned) == 1 and 'gains reduced x0.5' in warned[0][1].text
    assert loop.controller.config.gains.kp == pytest.approx(GAINS.kp * 0.5)
    t_stop, stop = commands[-1]
    assert stop.cause is Cause.OSCILLATION and stop.pulse_width_us == 0.0 and stop.disarm
    assert 'stimulation stopped' in stop.reason
    assert warned[0][0] < 1.5 and t_stop < 3.0  # 4 sign changes take 1 s at 2 Hz
    diag = loop.diagnostics(t_stop)
    assert diag.level is Level.ERROR and 'oscillation guard' in diag.message
    assert diag.values['oscillation_events'] == 2
    later = _stream(loop, t_stop, t_stop + 0.2, angle=30.0)
    assert all(c.pulse_width_us == 0.0 for c in later)
    assert loop.diagnostics(t_stop + 0.2).values['last_fault'].startswith('oscillation guard')


def test_diagnostics_levels():
    loop = _loop()
    assert loop.diagnostics(0.0).level is Level.WARN  # waiting: no angle yet
    _running(loop)
    assert loop.diagnostics(0.01).level is Level.INFO
    loop.on_timer(0.2)
    assert loop.diagnostics(0.2).level is Level.ERROR
