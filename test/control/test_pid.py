# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The PID core: law, anti-windup, derivative on measurement, bumpless gains, guards."""

import math

import pytest

from wrist_fes.control.pid import Pid, PidGains
from wrist_fes.errors import ConfigError, ControlError

DT = 0.02


def _first_order_loop(pid, setpoint, steps, gain=1.0, tau_s=0.5, y=0.0, low=None, high=None):
    """Close the loop around dy/dt = (gain u - y) / tau (forward Euler); return y and terms."""
    out = []
    for _ in range(steps):
        terms = pid.update(setpoint, y, DT, low=low, high=high)
        y += DT * (gain * terms.output - y) / tau_s
        out.append((y, terms))
    return out


def test_proportional_term_is_kp_times_error():
    pid = Pid(PidGains(kp=2.0), (-100.0, 100.0))
    terms = pid.update(setpoint=5.0, measurement=2.0, dt_s=DT)
    assert terms.p == pytest.approx(6.0)
    assert terms.output == pytest.approx(6.0)
    assert not terms.saturated


def test_integral_accumulates_ki_error_dt():
    pid = Pid(PidGains(kp=0.0, ki=3.0), (-100.0, 100.0))
    for _ in range(10):
        terms = pid.update(1.0, 0.0, DT)
    assert terms.i == pytest.approx(10 * 3.0 * 1.0 * DT)


def test_output_is_clamped_to_the_limits():
    pid = Pid(PidGains(kp=100.0), (0.0, 50.0))
    high = pid.update(10.0, 0.0, DT)
    low = pid.update(-10.0, 0.0, DT)
    assert high.output == 50.0 and high.saturated and high.unsaturated == pytest.approx(1000)
    assert low.output == 0.0 and low.saturated


def test_step_window_narrows_the_limits():
    pid = Pid(PidGains(kp=100.0), (0.0, 50.0))
    assert pid.update(10.0, 0.0, DT, low=0.0, high=5.0).output == 5.0
    with pytest.raises(ControlError, match='low=6'):
        pid.update(10.0, 0.0, DT, low=6.0, high=5.0)


def test_no_derivative_kick_on_setpoint_step():
    pid = Pid(PidGains(kp=1.0, kd=5.0, n=50.0), (-1e6, 1e6))
    pid.update(0.0, 3.0, DT)
    terms = pid.update(40.0, 3.0, DT)
    assert terms.d == 0.0
    assert terms.p == pytest.approx(37.0)


def test_derivative_acts_on_measurement_with_filter():
    pid = Pid(PidGains(kp=0.0, kd=1.0, n=10.0), (-1e6, 1e6))
    pid.update(0.0, 0.0, DT)
    first = pid.update(0.0, 1.0, DT).d
    # backward Euler of N s / (s + N) on a unit measurement step: -kd N / (1 + N dt)
    assert first == pytest.approx(-10.0 / (1.0 + 10.0 * DT))
    second = pid.update(0.0, 1.0, DT).d
    assert abs(second) < abs(first)  # the filtered derivative decays once m is constant


def test_first_update_has_no_derivative():
    pid = Pid(PidGains(kp=0.0, kd=100.0), (-1e6, 1e6))
    assert pid.update(0.0, 25.0, DT).d == 0.0


@pytest.mark.parametrize('strategy', ['back_calculation', 'conditional'])
def test_anti_windup_recovers_quickly_after_long_saturation(strategy):
    gains = PidGains(kp=2.0, ki=4.0)
    limited = Pid(gains, (0.0, 1.0), anti_windup=strategy)
    # 10 s with an unreachable setpoint (the plant saturates at y = 1), then a reachable one
    _first_order_loop(limited, 5.0, 500)
    after = _first_order_loop(limited, 0.5, 200, y=1.0)
    recovered = next(k for k, (y, _) in enumerate(after) if abs(y - 0.5) < 0.05)
    assert recovered * DT < 1.5
    assert limited.integral < 2.0  # bounded, not the ~200 a plain integrator reaches


def test_without_anti_windup_the_integral_would_have_grown():
    # the reference the anti-windup test compares against: the same loop, no limits
    free = Pid(PidGains(kp=2.0, ki=4.0), (-1e9, 1e9))
    for _ in range(500):
        free.update(5.0, 1.0, DT)
    assert free.integral > 100.0


def test_back_calculation_tracks_the_saturated_output():
    pid = Pid(PidGains(kp=1.0, ki=1.0), (0.0, 1.0), tracking_time_s=DT)
    for _ in range(50):
        terms = pid.update(10.0, 0.0, DT)
    # Tt = dt: the integral is reset each step so that P + I equals the limit
    assert terms.p + pid.integral == pytest.approx(1.0)


def _ramped(gains, steps=20):
    pid = Pid(gains, (-1e6, 1e6))
    for k in range(steps):
        last = pid.update(10.0, 0.2 * k, DT)
    return pid, last


def test_bumpless_gain_change_keeps_the_output():
    old = PidGains(kp=1.0, ki=2.0, kd=0.5, n=20.0)
    pid, before = _ramped(old)
    twin, _ = _ramped(old)
    pid.set_gains(PidGains(kp=4.0, ki=3.0, kd=0.5, n=20.0))
    m = 0.2 * 19  # the measurement holds still across the switch
    changed = pid.update(10.0, m, DT)
    unchanged = twin.update(10.0, m, DT)
    naive_jump = (4.0 - 1.0) * unchanged.error
    assert abs(naive_jump) > 10.0
    # continuity: only the new integral increment differs, not the P jump
    assert changed.output == pytest.approx(unchanged.output + (3.0 - 2.0) * changed.error * DT)
    assert changed.p == pytest.approx(4.0 * unchanged.error)
    assert before.output != 0.0


def test_bumpless_derivative_gain_change_has_no_jump():
    pid, _ = _ramped(PidGains(kp=1.0, kd=0.5, n=20.0))
    twin, _ = _ramped(PidGains(kp=1.0, kd=0.5, n=20.0))
    pid.set_gains(PidGains(kp=1.0, kd=5.0, n=20.0))
    # the ramp continues at 0.2 per step = 10 /s; a naive switch would jump (5 - 0.5) * 10
    changed = pid.update(10.0, 0.2 * 20, DT).output
    unchanged = twin.update(10.0, 0.2 * 20, DT).output
    assert abs(changed - unchanged) < 0.01 * (5.0 - 0.5) * 10.0


def test_reset_clears_integral_and_derivative_state():
    pid = Pid(PidGains(kp=0.0, ki=1.0, kd=1.0), (-1e6, 1e6))
    for k in range(10):
        pid.update(1.0, float(k), DT)
    pid.reset()
    assert pid.integral == 0.0
    assert pid.update(1.0, 50.0, DT).d == 0.0


@pytest.mark.parametrize('dt', [0.0, -0.02, math.nan, math.inf])
def test_update_rejects_bad_dt_naming_it(dt):
    with pytest.raises(ControlError, match='dt_s'):
        Pid(PidGains(kp=1.0), (0.0, 1.0)).update(1.0, 0.0, dt)


@pytest.mark.parametrize('field', ['setpoint', 'measurement', 'feedforward'])
@pytest.mark.parametrize('bad', [math.nan, math.inf, -math.inf])
def test_update_rejects_non_finite_inputs_naming_them(field, bad):
    args = {'setpoint': 1.0, 'measurement': 0.0, 'feedforward': 0.0, field: bad}
    pid = Pid(PidGains(kp=1.0, ki=1.0), (0.0, 1.0))
    with pytest.raises(ControlError, match=field):
        pid.update(dt_s=DT, **args)
    assert pid.integral == 0.0  # a refused step changes nothing


@pytest.mark.parametrize('kwargs,name', [({'kp': -1.0}, 'kp'), ({'kp': 1.0, 'ki': math.nan}, 'ki'),
                                         ({'kp': 1.0, 'kd': -0.1}, 'kd'),
                                         ({'kp': 1.0, 'n': 0.0}, 'n')])
def test_gains_reject_negative_or_non_finite(kwargs, name):
    with pytest.raises(ConfigError, match=name):
        PidGains(**kwargs)


def test_limits_and_strategy_are_validated():
    with pytest.raises(ConfigError, match='output_limits'):
        Pid(PidGains(kp=1.0), (1.0, 1.0))
    with pytest.raises(ConfigError, match='anti_windup'):
        Pid(PidGains(kp=1.0), (0.0, 1.0), anti_windup='clamp')


def test_default_tracking_time_follows_astrom_rule():
    assert PidGains(kp=2.0, ki=4.0).tracking_time_s() == pytest.approx(0.5)
    assert PidGains(kp=2.0, ki=4.0, kd=1.0).tracking_time_s() == pytest.approx(0.5)
    assert PidGains(kp=2.0, ki=8.0, kd=0.5).tracking_time_s() == pytest.approx(0.25)
    assert math.isinf(PidGains(kp=2.0).tracking_time_s())


def test_setpoint_weight_zero_puts_p_on_the_measurement_only():
    pid = Pid(PidGains(kp=2.0), (-100.0, 100.0), setpoint_weight=0.0)
    pid.update(0.0, 1.0, DT)
    stepped = pid.update(10.0, 1.0, DT)
    assert stepped.p == pytest.approx(-2.0)  # the setpoint step gives no proportional kick
    assert stepped.error == pytest.approx(9.0)


def test_setpoint_weight_change_is_bumpless():
    pid = Pid(PidGains(kp=2.0, ki=1.0), (-100.0, 100.0))
    twin = Pid(PidGains(kp=2.0, ki=1.0), (-100.0, 100.0))
    for pid_ in (pid, twin):
        pid_.update(10.0, 1.0, DT)
    pid.set_setpoint_weight(0.0)
    assert pid.update(10.0, 1.0, DT).output == pytest.approx(twin.update(10.0, 1.0, DT).output)
    with pytest.raises(ConfigError, match='setpoint_weight'):
        pid.set_setpoint_weight(1.5)


def test_integrate_false_holds_the_integral():
    pid = Pid(PidGains(kp=0.0, ki=1.0), (-100.0, 100.0))
    pid.update(1.0, 0.0, DT)
    held = pid.integral
    pid.update(1.0, 0.0, DT, integrate=False)
    assert pid.integral == held and held > 0.0
