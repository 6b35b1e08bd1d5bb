# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Capacity estimate, time left and the ramp-down-and-disarm policy, on a fake clock."""

import math

import pytest

from wrist_fes.control.fatigue import CapacityEstimator, CapacitySettings, FatigueMonitor
from wrist_fes.control.fatigue import FatigueSettings, FatigueState
from wrist_fes.errors import ConfigError
from wrist_fes.model.wiener import WienerModel

DT = 0.02


@pytest.fixture(scope='module')
def model():
    return WienerModel.paper('S1')


def _drive(estimator, model, pw_us, seconds, capacity):
    """Feed a constant pulse width; the 'person' is the model with its ceiling times capacity."""
    state = model.initial_state()
    y = model.rest_angle_deg
    out = None
    for k in range(int(round(seconds / DT))):
        c = capacity(k * DT) if callable(capacity) else capacity
        out = estimator.update(pw_us, c * y)
        state, y = model.step(state, pw_us)
    return out


def test_estimate_converges_to_the_weaker_muscle(model):
    estimator = CapacityEstimator(model)
    assert estimator.capacity == 1.0
    estimate = _drive(estimator, model, 220.0, 60.0, 0.7)
    assert estimate.capacity == pytest.approx(0.7, abs=0.01)
    assert estimate.informative and estimate.model_angle_deg > 20.0


def test_estimate_follows_a_decline_within_the_window(model):
    estimator = CapacityEstimator(model, CapacitySettings(window_s=10.0))
    decline = lambda t: 1.0 - 0.003 * t  # noqa: E731
    estimate = _drive(estimator, model, 220.0, 120.0, decline)
    assert estimate.capacity == pytest.approx(decline(120.0), abs=0.04)
    assert estimate.capacity > decline(120.0)  # it lags the truth a little


def test_rest_teaches_nothing_and_relaxes_towards_one(model):
    settings = CapacitySettings(recovery_time_s=60.0)
    estimator = CapacityEstimator(model, settings)
    _drive(estimator, model, 220.0, 60.0, 0.6)
    tired = estimator.capacity
    estimate = _drive(estimator, model, 0.0, 60.0, 0.6)
    assert not estimate.informative
    assert 1.0 - estimator.capacity == pytest.approx((1.0 - tired) * math.exp(-1.0), rel=0.03)


def test_fast_moves_and_bad_inputs_are_not_informative(model):
    estimator = CapacityEstimator(model, CapacitySettings(max_rate_dps=1.0))
    first = estimator.update(300.0, math.nan)
    assert not first.informative and estimator.capacity == 1.0
    rising = [estimator.update(300.0, 0.0).informative for _ in range(25)]
    assert not any(rising)  # the model moves faster than 1 deg/s while it rises
    assert estimator.update(math.inf, 10.0).capacity == 1.0


def test_capacity_stays_in_its_range(model):
    estimator = CapacityEstimator(model, CapacitySettings(capacity_range=(0.3, 1.2)))
    assert _drive(estimator, model, 220.0, 60.0, 0.05).capacity == pytest.approx(0.3)
    estimator.reset()
    assert _drive(estimator, model, 220.0, 60.0, 3.0).capacity == pytest.approx(1.2)


def test_needed_capacity_is_the_reference_over_the_static_top(model):
    monitor = FatigueMonitor(model, 300.0)
    top = float(model.static_curve(300.0))
    rest = model.rest_angle_deg
    assert monitor.needed_capacity(top) == pytest.approx(1.0)
    assert monitor.needed_capacity(rest + 0.5 * (top - rest)) == pytest.approx(0.5)
    assert monitor.needed_capacity(-5.0) == 0.0


def _feed(monitor, t_from, t_to, reference, angle, command, capacity):
    statuses = []
    t = t_from
    while t < t_to - 1e-9:
        c = capacity(t) if callable(capacity) else capacity
        a = angle(t) if callable(angle) else angle
        statuses.append((t, monitor.update(t, reference, a, command, c)))
        t = round(t + DT, 6)
    return statuses


def test_time_left_from_a_falling_trend(model):
    monitor = FatigueMonitor(model, 300.0)
    needed = monitor.needed_capacity(30.0)
    falling = lambda t: 1.0 - 0.004 * t  # noqa: E731
    statuses = _feed(monitor, 0.0, 60.0, 30.0, 30.0, 200.0, falling)
    left = statuses[-1][1].time_left_s
    assert left == pytest.approx((falling(60.0) - needed) / 0.004, rel=0.03)
    steady = FatigueMonitor(model, 300.0)
    assert math.isinf(_feed(steady, 0.0, 60.0, 30.0, 30.0, 200.0, 0.9)[-1][1].time_left_s)


def test_warning_before_unreachable_then_ramp_down_and_disarm(model):
    settings = FatigueSettings(warn_s=30.0, repeat_s=10.0, saturation_s=2.0,
                               rampdown_after_s=10.0, rampdown_s=3.0)
    monitor = FatigueMonitor(model, 300.0, settings)
    needed = monitor.needed_capacity(35.0)
    falling = lambda t: needed + 0.004 * (100.0 - t)  # noqa: E731  reaches needed at 100 s
    statuses = _feed(monitor, 0.0, 100.0, 35.0, 35.0, 250.0, falling)
    warns = [(t, s) for t, s in statuses if s.message and s.level == 'warn']
    assert warns, 'no warning before the target became unreachable'
    first = warns[0][0]
    assert 65.0 <= first <= 72.0  # about 30 s before 100 s
    assert 'left before 35.0 deg becomes unreachable' in warns[0][1].message
    assert all(b - a >= 10.0 - 1e-6 for (a, _), (b, _) in zip(warns, warns[1:]))
    assert statuses[-1][1].state == FatigueState.WARN
    # now the command sits at pw_max and the angle is 3 deg short
    statuses = _feed(monitor, 100.0, 102.5, 35.0, 32.0, 300.0, needed - 0.01)
    states = [s.state for _, s in statuses]
    assert states[0] != FatigueState.UNREACHABLE and states[-1] == FatigueState.UNREACHABLE
    unreachable = [s for _, s in statuses if s.state == FatigueState.UNREACHABLE][0]
    assert unreachable.level == 'error' and 'ramping down and disarming in 10 s' in \
        unreachable.message
    statuses = _feed(monitor, 102.5, 117.0, 35.0, 32.0, 300.0, needed - 0.02)
    ramp = [(t, s) for t, s in statuses if s.state == FatigueState.RAMP_DOWN]
    assert ramp and ramp[0][0] == pytest.approx(112.0, abs=0.1)
    ceilings = [s.ceiling_us for _, s in ramp]
    assert ceilings[0] == pytest.approx(300.0, abs=3.0)
    assert all(b <= a for a, b in zip(ceilings, ceilings[1:]))
    mid = [s.ceiling_us for t, s in ramp if abs(t - 113.5) < 0.011][0]
    assert mid == pytest.approx(150.0, abs=3.0)  # linear over 3 s
    last = statuses[-1][1]
    assert last.state == FatigueState.DISARM and last.ceiling_us == 0.0
    disarm = [s for _, s in statuses if s.state == FatigueState.DISARM][0]
    assert 'disarming' in disarm.message
    # a lower reference does not undo a ramp-down; reset does
    assert monitor.update(120.0, 10.0, 10.0, 0.0, 0.9).state == FatigueState.DISARM
    monitor.reset()
    assert monitor.update(121.0, 10.0, 10.0, 100.0, 0.9).state == FatigueState.OK


def test_unreachable_clears_when_the_target_is_reached_again(model):
    monitor = FatigueMonitor(model, 300.0, FatigueSettings(saturation_s=1.0))
    _feed(monitor, 0.0, 1.5, 40.0, 36.0, 300.0, 0.5)
    assert monitor.state == FatigueState.UNREACHABLE
    statuses = _feed(monitor, 1.5, 3.0, 40.0, 39.5, 280.0, 0.9)
    assert monitor.state == FatigueState.OK
    assert any('reachable again' in s.message for _, s in statuses)


def test_near_pw_max_for_a_while_warns_without_a_trend(model):
    monitor = FatigueMonitor(model, 300.0, FatigueSettings(near_max_s=3.0))
    statuses = _feed(monitor, 0.0, 4.0, 30.0, 30.0, 290.0, 0.9)
    assert statuses[100][1].state == FatigueState.OK
    assert statuses[-1][1].state == FatigueState.WARN
    assert any('near pw_max' in s.message for _, s in statuses)


def test_rest_is_never_unreachable(model):
    monitor = FatigueMonitor(model, 300.0, FatigueSettings(saturation_s=0.5))
    statuses = _feed(monitor, 0.0, 5.0, 0.0, -3.0, 0.0, 0.3)
    assert {s.state for _, s in statuses} == {FatigueState.OK}


@pytest.mark.parametrize('cls, field, value', [
    (CapacitySettings, 'window_s', 0.0), (CapacitySettings, 'min_angle_deg', 0.0),
    (CapacitySettings, 'capacity_range', (1.2, 2.0)), (FatigueSettings, 'warn_s', -1.0),
    (FatigueSettings, 'rampdown_s', 100.0), (FatigueSettings, 'near_max_fraction', 1.5),
])
def test_bad_settings_are_refused(cls, field, value):
    with pytest.raises(ConfigError, match=field.split('_')[0]):
        cls(**{field: value})
