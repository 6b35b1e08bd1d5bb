# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The session controller on a toy person: preview feedforward, learning, capacity, disarm."""

import math

import numpy as np
import pytest

from wrist_fes.control.fatigue import FatigueSettings, FatigueState
from wrist_fes.control.ilc import IlcConfig
from wrist_fes.control.pid import PidGains
from wrist_fes.control.profiles import check_profile, MinimumJerk, Move, Repeat, Sine, Step
from wrist_fes.control.session import Preview, SessionController, SessionSettings
from wrist_fes.control.wiener_pid import WienerPid, WienerPidConfig
from wrist_fes.errors import ConfigError
from wrist_fes.model.wiener import LinearBlock, Sigmoid, WienerModel

DT = 0.02


class ToyPerson:
    """The paper's S1 model with an extra command delay and a capacity on its ceiling."""

    def __init__(self, model, capacity=1.0, delay=3):
        self.model = model
        self.state = model.initial_state()
        self.pending = [0.0] * delay
        self.capacity = capacity
        self.raw = model.rest_angle_deg
        self.t = 0.0

    @property
    def angle(self):
        c = self.capacity(self.t) if callable(self.capacity) else self.capacity
        return c * self.raw

    def step(self, pw_us):
        self.pending.append(pw_us)
        self.state, self.raw = self.model.step(self.state, self.pending.pop(0))
        self.t += DT


@pytest.fixture(scope='module')
def model():
    return WienerModel.paper('S1')


def _controller(model, **settings):
    config = WienerPidConfig(gains=PidGains(2.0, 8.0), pw_max_us=300.0, angle_max_deg=60.0,
                             feedforward=False, mode='plain')
    return SessionController(WienerPid(config, model), model, SessionSettings(**settings))


def _play(controller, person, profile, preview=True, t0=0.0):
    checked = check_profile(profile, 60.0)
    rows = []
    for k in range(int(round(checked.duration_s / DT))):
        t = t0 + k * DT
        ahead = checked.lookahead(k * DT, 25)
        p = Preview(ahead.values_deg, t, DT, ahead.task_key, ahead.repetition, ahead.index,
                    ahead.samples) if preview else None
        step = controller.step(t, ahead.values_deg[0], person.angle, DT, p)
        rows.append((t, ahead.values_deg[0], person.angle, step))
        person.step(step.control.output_us)
    return rows


def _rmse(rows, start=0.0, end=math.inf):
    e = [r - y for t, r, y, _ in rows if start <= t < end]
    return float(np.sqrt(np.mean(np.square(e))))


def test_preview_feedforward_beats_the_feedback_alone(model):
    sine = Sine(30.0, 10.0, 0.5, 12.0)
    with_preview = _play(_controller(model, ff_lead_s=0.06), ToyPerson(model), sine)
    without = _play(_controller(model, ff_lead_s=0.06), ToyPerson(model), sine, preview=False)
    assert all(s.preview_used for *_, s in with_preview)
    assert not any(s.preview_used for *_, s in without)
    assert _rmse(with_preview, 4.0) < 0.25 * _rmse(without, 4.0)
    assert _rmse(with_preview, 4.0) < 0.5


def test_a_stale_or_disagreeing_preview_is_not_used(model):
    controller = _controller(model)
    stale = Preview((30.0,) * 5, received_s=0.0)
    assert not controller.step(0.5, 30.0, 0.0, DT, stale).preview_used
    other = Preview((10.0,) * 5, received_s=1.0)
    assert not controller.step(1.0, 30.0, 0.0, DT, other).preview_used
    assert controller.step(1.5, 30.0, 0.0, DT, Preview((30.2,) * 5, 1.49)).preview_used
    configured = _controller(model, ff_mode='configured')
    assert not configured.step(0.0, 30.0, 0.0, DT, Preview((30.0,) * 5, 0.0)).preview_used


def test_learning_over_repetitions_halves_the_error():
    # a muscle as fast as the virtual persons' (0.25 s), not the paper's 1.2 s model that
    # cannot fall from 40 deg within a second at 0 us
    model = WienerModel(LinearBlock((1.0,), (0.92,)), Sigmoid(66.0, 600.0, 3000.0))
    task = MinimumJerk(0.0, (Move(40.0, 1.0, 0.5), Move(0.0, 1.0, 0.5)))
    profile = Repeat(task, 6, rest_s=1.0)
    pw_max = 300.0
    learner = _controller(model, ilc=IlcConfig(pw_max_us=pw_max))
    rows = _play(learner, ToyPerson(model, delay=6), profile)
    reps = [s for s in profile.sections() if s.repetition]
    rmse = [_rmse(rows, s.start_s, s.end_s) for s in reps]
    assert rmse[4] <= 0.5 * rmse[0], rmse
    updates = [s.ilc_update for *_, s in rows if s.ilc_update is not None]
    assert [u.repetition for u in updates] == [1, 2, 3, 4, 5, 6]
    assert all(u.learned for u in updates)
    assert max(s.control.output_us for *_, s in rows) <= pw_max
    plain = _play(_controller(model), ToyPerson(model, delay=6), profile)
    assert _rmse(rows, reps[4].start_s, reps[4].end_s) < \
        0.5 * _rmse(plain, reps[4].start_s, reps[4].end_s)
    # a new task starts from zero
    _play(learner, ToyPerson(model), Repeat(Step(20.0, 1.0), 1, 0.5), t0=100.0)
    assert learner.ilc.task_key == Step(20.0, 1.0).key()


def test_capacity_estimate_reaches_the_weaker_muscle_and_feeds_the_inverse(model):
    controller = _controller(model)
    rows = _play(controller, ToyPerson(model, capacity=0.7), Step(30.0, 60.0))
    assert controller.capacity == pytest.approx(0.7, abs=0.03)
    assert controller.pid.capacity == pytest.approx(controller.capacity)
    assert _rmse(rows, 40.0) < 0.3
    fixed = _controller(model, adapt=False)
    _play(fixed, ToyPerson(model, capacity=0.7), Step(30.0, 5.0))
    assert fixed.pid.capacity == 1.0


def test_an_unreachable_target_ramps_down_and_asks_to_disarm(model):
    controller = _controller(model, fatigue=FatigueSettings(
        saturation_s=1.0, rampdown_after_s=2.0, rampdown_s=1.0))
    fading = lambda t: max(0.25, 1.0 - 0.05 * t)  # noqa: E731
    rows = _play(controller, ToyPerson(model, capacity=fading), Step(40.0, 30.0))
    states = [s.fatigue.state for *_, s in rows]
    assert FatigueState.UNREACHABLE in states and FatigueState.RAMP_DOWN in states
    first_disarm = next(k for k, (*_, s) in enumerate(rows) if s.disarm)
    ramp = [s.control.output_us for *_, s in rows if s.fatigue.state == FatigueState.RAMP_DOWN]
    assert ramp[-1] < ramp[0] * 0.1
    assert all(s.control.output_us == 0.0 for *_, s in rows[first_disarm:])
    assert any('unreachable' in s.fatigue.message for *_, s in rows)
    controller.reset()
    assert controller.monitor.state == FatigueState.OK


def test_hold_keeps_a_ramp_down_until_rearm_and_runs_the_estimator(model):
    controller = _controller(model, fatigue=FatigueSettings(
        saturation_s=1.0, rampdown_after_s=1.0, rampdown_s=0.5))
    fading = lambda t: max(0.25, 1.0 - 0.08 * t)  # noqa: E731
    rows = _play(controller, ToyPerson(model, capacity=fading), Step(40.0, 20.0))
    assert rows[-1][3].disarm
    step = controller.hold(40.0, 10.0, 'stimulator not armed')
    assert step.output_us == 0.0 and step.reason == 'stimulator not armed'
    assert controller.monitor.state == FatigueState.DISARM  # a hold does not undo it
    again = controller.step(30.0, 40.0, 10.0, DT)
    assert again.disarm and again.control.output_us == 0.0
    controller.rearm()
    assert controller.step(30.02, 20.0, 10.0, DT).control.output_us > 0.0


def test_bad_settings_are_refused():
    with pytest.raises(ConfigError, match='ff_mode'):
        SessionSettings(ff_mode='magic')
    with pytest.raises(ConfigError, match='preview_timeout_s'):
        SessionSettings(preview_timeout_s=0.0)
