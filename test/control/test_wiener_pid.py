# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The Wiener-inverse PID (paper Fig. 3)."""

from dataclasses import replace
import math

from hypothesis import given, settings, strategies as st
import numpy as np
import pytest

from wrist_fes.control.pid import PidGains
from wrist_fes.control.wiener_pid import InputMap, scalar_inverse, WienerPid
from wrist_fes.control.wiener_pid import WienerPidConfig
from wrist_fes.errors import ConfigError, ControlError
from wrist_fes.model.wiener import LinearBlock, Sigmoid, WienerModel
from wrist_fes.storage.subject import paper_subject

DT = 0.02
MODEL = WienerModel.paper('S1')
GAINS = PidGains(kp=0.05, ki=0.04, kd=0.002, n=20.0)


def _controller(**overrides):
    fields = {'gains': GAINS, 'pw_max_us': 277.0, 'angle_max_deg': 70.0, **overrides}
    return WienerPid(WienerPidConfig(**fields), MODEL)


def _loop(controller, reference, steps, state=None, y=None):
    """Close the loop on the paper's S1 model; return (state, y, angles, steps)."""
    state = MODEL.initial_state() if state is None else state
    y = MODEL.rest_angle_deg if y is None else y
    angles, out = [], []
    for _ in range(steps):
        step = controller.update(reference, y, DT)
        state, y = MODEL.step(state, step.output_us)
        angles.append(y)
        out.append(step)
    return state, y, np.asarray(angles), out


@pytest.mark.parametrize('angle', [0.0, -5.0, -1e6])
def test_inverse_of_angle_at_or_below_zero_is_clamped_finite(angle):
    step = _controller().update(30.0, angle, DT)
    assert math.isfinite(step.x_meas)
    assert step.x_meas == pytest.approx(MODEL.sigmoid.inverse(0.05))


@pytest.mark.parametrize('angle', [MODEL.sigmoid.a_deg, MODEL.sigmoid.a_deg + 10.0, 1e6])
def test_inverse_of_angle_above_ceiling_is_clamped_finite(angle):
    step = _controller().update(30.0, angle, DT)
    assert math.isfinite(step.x_meas)
    assert step.x_meas == pytest.approx(MODEL.sigmoid.inverse(MODEL.sigmoid.a_deg - 0.05))
    assert step.output_us == 0.0  # far above the reference: no stimulation


def test_scalar_inverse_agrees_with_the_model_inverse():
    fast = scalar_inverse(MODEL.sigmoid, 0.05)
    angles = np.linspace(-10.0, 80.0, 181)
    expected = MODEL.sigmoid.inverse(angles, 0.05)
    assert [fast(float(a)) for a in angles] == pytest.approx(list(expected), rel=1e-12)


def test_pid_acts_on_the_linear_domain_error():
    step = _controller(feedforward=False).update(30.0, 10.0, DT)
    expected = MODEL.sigmoid.inverse(30.0) - MODEL.sigmoid.inverse(10.0)
    assert step.error == pytest.approx(expected)
    assert step.p == pytest.approx(GAINS.kp * expected)


def test_feedforward_is_the_static_inverse_of_the_reference():
    step = _controller().update(30.0, 30.0, DT)
    assert step.feedforward_us == pytest.approx(MODEL.static_inverse(30.0))
    assert MODEL.static_curve(step.feedforward_us) == pytest.approx(30.0, abs=1e-6)


def test_reference_is_clamped_to_zero_and_angle_max():
    controller = _controller(angle_max_deg=60.0)
    assert controller.update(75.0, 10.0, DT).reference_deg == 60.0
    assert controller.update(-3.0, 10.0, DT).reference_deg == 0.0


def test_closed_loop_reaches_the_reference_on_the_model():
    _, _, angles, _ = _loop(_controller(), 30.0, 500)
    assert np.max(np.abs(angles[-100:] - 30.0)) < 0.05  # the last 2 s


def test_output_saturates_at_pw_max_and_reports_it():
    _, _, _, steps = _loop(_controller(gains=PidGains(kp=1.0, ki=1.0)), 60.0, 10)
    assert steps[0].output_us == 277.0
    assert steps[0].saturated


def _recovery_s(anti_windup):
    """Saturate 10 s on an unreachable 50 deg, then step to 30 deg; return time to +-1.5 deg."""
    controller = _controller(pw_max_us=150.0, anti_windup=anti_windup)  # 50 deg needs 176 us
    state, y, _, steps = _loop(controller, 50.0, 500)
    assert all(s.output_us == 150.0 for s in steps[100:])
    _, _, angles, _ = _loop(controller, 30.0, 250, state, y)
    outside = np.nonzero(np.abs(angles - 30.0) > 1.5)[0]
    return (outside[-1] + 1) * DT if outside.size else 0.0


def test_anti_windup_recovers_quickly_after_long_saturation():
    assert _recovery_s('conditional') < 1.0


def test_conditional_default_recovers_faster_than_back_calculation():
    # the reason conditional integration is WienerPidConfig's default
    assert WienerPidConfig(gains=GAINS, pw_max_us=1.0, angle_max_deg=1.0).anti_windup == \
        'conditional'
    assert _recovery_s('conditional') < _recovery_s('back_calculation')


def test_no_derivative_kick_on_reference_step():
    gains = PidGains(kp=0.05, ki=0.04, kd=0.05, n=50.0)
    stepped, held = _controller(gains=gains), _controller(gains=gains)
    _, _, _, steps = _loop(stepped, 20.0, 50)
    _loop(held, 20.0, 50)
    y = steps[-1].measurement_deg
    kicked = stepped.update(45.0, y, DT)
    quiet = held.update(20.0, y, DT)
    assert kicked.d == pytest.approx(quiet.d, abs=1e-12)
    assert kicked.p > quiet.p + 100.0  # the step itself does act, through P


def _mid_rise(controller):
    """Run S1 to the first unsaturated step after the rise began; return that step."""
    state, y = MODEL.initial_state(), MODEL.rest_angle_deg
    while True:
        step = controller.update(30.0, y, DT)
        state, y = MODEL.step(state, step.output_us)
        if step.measurement_deg > 5.0 and not step.saturated:
            return step


def test_bumpless_gain_change_keeps_the_output():
    controller, twin = _controller(), _controller()
    last = _mid_rise(controller)
    _mid_rise(twin)
    controller.reconfigure(WienerPidConfig(gains=PidGains(kp=0.5, ki=0.04, kd=0.002, n=20.0),
                                           pw_max_us=277.0, angle_max_deg=70.0))
    # same measurement as the last step: continuity, not a jump of (0.5 - 0.05) * error
    changed = controller.update(30.0, last.measurement_deg, DT)
    unchanged = twin.update(30.0, last.measurement_deg, DT)
    assert abs(0.45 * unchanged.error) > 50.0
    assert changed.output_us == pytest.approx(unchanged.output_us, abs=1.0)


def test_switching_feedforward_off_is_bumpless():
    controller = _controller()
    state, y, _, _ = _loop(controller, 30.0, 100)
    before = controller.last_output_us
    controller.reconfigure(WienerPidConfig(gains=GAINS, pw_max_us=277.0, angle_max_deg=70.0,
                                           feedforward=False))
    after = controller.update(30.0, y, DT)
    assert after.feedforward_us == 0.0
    assert after.output_us == pytest.approx(before, abs=2.0)


def test_offset_is_added_only_while_the_reference_is_above_zero():
    controller = _controller(feedforward=False, offset_us=100.0, gains=PidGains(kp=0.0))
    up = controller.update(30.0, 0.0, DT)
    assert up.feedforward_us == 100.0 and up.output_us == pytest.approx(100.0)
    rest = controller.update(0.0, 0.0, DT)
    assert rest.feedforward_us == 0.0 and rest.output_us == 0.0


def test_offset_shortens_the_dead_time_of_a_plain_pid_on_the_model():
    def first_move_s(offset):
        controller = _controller(mode='plain', feedforward=False, offset_us=offset,
                                 gains=PidGains(kp=1.0, ki=5.0))
        _, _, angles, _ = _loop(controller, 30.0, 250)
        return np.argmax(angles > MODEL.rest_angle_deg + 1.0) * DT
    threshold = MODEL.threshold_us()
    assert first_move_s(0.8 * threshold) < first_move_s(0.0) - 0.2


def test_changing_the_offset_live_is_bumpless():
    controller = _controller(feedforward=False, offset_us=50.0)
    state, y, _, _ = _loop(controller, 30.0, 100)
    before = controller.last_output_us
    controller.reconfigure(WienerPidConfig(gains=GAINS, pw_max_us=277.0, angle_max_deg=70.0,
                                           feedforward=False, offset_us=120.0))
    after = controller.update(30.0, y, DT)
    assert after.feedforward_us == 120.0
    assert after.output_us == pytest.approx(before, abs=2.0)


@pytest.mark.parametrize('fields, text', [
    ({'offset_us': 277.0, 'feedforward': False}, 'offset_us=277.0 is out of range'),
    ({'offset_us': -1.0, 'feedforward': False}, 'offset_us=-1.0 is out of range'),
    ({'offset_us': math.nan, 'feedforward': False}, 'offset_us=nan is out of range'),
    ({'offset_us': 50.0, 'feedforward': True}, 'needs feedforward=false'),
])
def test_config_rejects_a_bad_offset(fields, text):
    with pytest.raises(ConfigError, match=text):
        WienerPidConfig(gains=GAINS, pw_max_us=277.0, angle_max_deg=70.0, **fields)


def test_slew_limit_bounds_each_rise_but_never_a_fall():
    controller = _controller(slew_us_per_s=500.0, gains=PidGains(kp=1.0, ki=1.0))
    _, _, _, steps = _loop(controller, 50.0, 100)
    outputs = np.array([0.0] + [s.output_us for s in steps])
    assert np.max(np.diff(outputs)) <= 500.0 * DT + 1e-9
    assert outputs[1] == pytest.approx(10.0)
    y = steps[-1].measurement_deg
    dropped = controller.update(0.0, y, DT).output_us  # reference to rest: 0 at once
    assert outputs[-1] > 100.0 and dropped == 0.0


HW = WienerModel(LinearBlock(b=(1.0,), f=(0.92,), delay_samples=1), Sigmoid(66.8, 106.0, 3429.0),
                 input_gain=(3.9, -7.8, 7.8, -3.9, 1.0), structure='hammerstein_wiener')


def test_input_map_matches_the_model_polynomial_and_inverts_it():
    imap = InputMap(HW)
    u = np.linspace(0.0, 350.0, 71)
    assert [imap.forward(float(x)) for x in u] == pytest.approx(list(HW.input_map(u)))
    round_trip = [imap.inverse(imap.forward(float(x))) for x in u]
    assert round_trip == pytest.approx(list(u), abs=0.05)
    assert imap.inverse(-5.0) == 0.0 and imap.inverse(1e6) == 350.0
    assert InputMap(MODEL).identity and InputMap(MODEL).inverse(123.0) == 123.0


def test_hammerstein_wiener_model_is_controlled_to_the_reference():
    # the PID computes v and the command is P^-1(v): P-only with feedforward converges
    config = WienerPidConfig(gains=PidGains(kp=0.05), pw_max_us=350.0, angle_max_deg=66.0)
    controller = WienerPid(config, HW)
    state, y = HW.initial_state(), HW.rest_angle_deg
    for _ in range(300):
        state, y = HW.step(state, controller.update(40.0, y, DT).output_us)
    assert y == pytest.approx(40.0, abs=0.05)
    step = controller.update(40.0, y, DT)
    assert step.feedforward_us == pytest.approx(HW.static_inverse(40.0), abs=1e-6)


def test_plain_mode_uses_degrees_without_the_inverse():
    config = WienerPidConfig(gains=PidGains(kp=2.0), pw_max_us=277.0, angle_max_deg=70.0,
                             feedforward=False, mode='plain')
    step = WienerPid(config).update(30.0, 20.0, DT)
    assert (step.x_ref, step.x_meas, step.error) == (30.0, 20.0, 10.0)
    assert step.output_us == pytest.approx(20.0)


def test_wiener_mode_needs_a_model():
    with pytest.raises(ConfigError, match='WienerModel'):
        WienerPid(WienerPidConfig(gains=GAINS, pw_max_us=277.0, angle_max_deg=70.0))


@pytest.mark.parametrize('field,value', [('pw_max_us', 600.0), ('pw_max_us', 0.0),
                                         ('angle_max_deg', 120.0), ('slew_us_per_s', -1.0),
                                         ('mode', 'linear'), ('feedforward', 1)])
def test_config_rejects_out_of_range_values_naming_the_field(field, value):
    with pytest.raises(ConfigError, match=field):
        WienerPidConfig(**{'gains': GAINS, 'pw_max_us': 277.0, 'angle_max_deg': 70.0,
                           field: value})


def test_config_from_subject_reads_control_and_limits():
    values = paper_subject('S2')
    config = WienerPidConfig.from_subject(values)
    assert config.gains == PidGains(values['control.kp'], values['control.ki'],
                                    values['control.kd'], values['control.n'])
    assert (config.pw_max_us, config.angle_max_deg) == (271.0, values['safety.angle_max_deg'])
    assert config.mode == 'wiener'
    plain = WienerPidConfig.from_subject({**values, 'control.mode': 'plain'})
    assert plain.mode == 'plain'


@pytest.mark.parametrize('reference,angle', [(math.nan, 10.0), (30.0, math.inf),
                                             (30.0, math.nan), (-math.inf, 5.0)])
def test_non_finite_input_gives_zero_and_a_reason(reference, angle):
    controller = _controller()
    _loop(controller, 30.0, 20)
    step = controller.update(reference, angle, DT)
    assert step.output_us == 0.0
    assert 'not finite' in step.reason
    assert controller.last_output_us == 0.0


@pytest.mark.parametrize('dt', [0.0, -DT, math.nan])
def test_update_rejects_bad_dt(dt):
    with pytest.raises(ControlError, match='dt_s'):
        _controller().update(30.0, 10.0, dt)


_ANY_FLOAT = st.floats(allow_nan=True, allow_infinity=True)


@settings(max_examples=150, deadline=None)
@given(steps=st.lists(st.tuples(_ANY_FLOAT, _ANY_FLOAT), min_size=1, max_size=30),
       kp=st.floats(0.0, 1e3), ki=st.floats(0.0, 1e4), kd=st.floats(0.0, 1e3),
       slew=st.sampled_from([0.0, 100.0, 1e5]), feedforward=st.booleans(),
       mode=st.sampled_from(['wiener', 'plain']), hammerstein=st.booleans(),
       offset=st.sampled_from([0.0, 130.0, 276.9]))
def test_output_is_always_within_zero_and_pw_max(steps, kp, ki, kd, slew, feedforward, mode,
                                                 hammerstein, offset):
    config = WienerPidConfig(gains=PidGains(kp=kp, ki=ki, kd=kd, n=100.0), pw_max_us=277.0,
                             angle_max_deg=70.0, slew_us_per_s=slew, feedforward=feedforward,
                             mode=mode, offset_us=0.0 if feedforward else offset)
    controller = WienerPid(config, HW if hammerstein else MODEL)
    for reference, angle in steps:
        out = controller.update(reference, angle, DT).output_us
        assert math.isfinite(out) and 0.0 <= out <= 277.0


def test_setpoint_weight_zero_puts_p_on_the_measurement_only():
    kick = _controller(feedforward=False).update(30.0, 5.0, DT)
    calm = _controller(feedforward=False, setpoint_weight=0.0).update(30.0, 5.0, DT)
    assert kick.p > 0.0 and calm.p < 0.0  # P = kp (0 x_ref - x_meas): no kick on the step
    assert calm.output_us < kick.output_us


def test_changing_the_setpoint_weight_live_is_bumpless():
    changed, twin = _controller(feedforward=False), _controller(feedforward=False)
    for c in (changed, twin):
        _loop(c, 30.0, 50)
    changed.reconfigure(replace(changed.config, setpoint_weight=0.0))
    # the same next input gives the same command as without the change
    assert changed.update(30.0, 25.0, DT).output_us == pytest.approx(
        twin.update(30.0, 25.0, DT).output_us, abs=1e-6)


def test_config_rejects_a_bad_setpoint_weight():
    with pytest.raises(ConfigError, match='setpoint_weight'):
        WienerPidConfig(gains=GAINS, pw_max_us=277.0, angle_max_deg=70.0, setpoint_weight=1.5)
