# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Tests of wrist_fes.model.wiener: Eq. 1-2, simulation, stepping and inverses."""

import math

import numpy as np
import pytest

from wrist_fes.errors import ModelError
from wrist_fes.model.wiener import LinearBlock, Sigmoid, WienerModel
from wrist_fes.storage.subject import paper_subject, Subject, validate


def _ramp(n_rest: int = 50) -> np.ndarray:
    up = np.arange(0.0, 351.0)
    return np.concatenate([np.zeros(n_rest), up, up[::-1], np.zeros(n_rest)])


def test_sigmoid_is_half_the_ceiling_at_its_centre():
    sig = Sigmoid(60.0, 1000.0, 8000.0)
    assert sig(8000.0) == pytest.approx(30.0)
    assert sig(8000.0 + 1000.0) == pytest.approx(60.0 / (1.0 + math.exp(-1.0)))


def test_sigmoid_inverse_round_trips_inside_the_range():
    sig = Sigmoid(67.32, 1618.0, 9090.0)
    y = np.linspace(1.0, 66.0, 50)
    assert np.allclose(sig(sig.inverse(y)), y, atol=1e-9)


def test_sigmoid_inverse_is_finite_for_angles_at_or_outside_the_range():
    sig = Sigmoid(60.0, 1000.0, 8000.0)
    x = sig.inverse(np.array([-20.0, 0.0, 60.0, 75.0]), margin_deg=0.5)
    assert np.all(np.isfinite(x))
    assert sig(x[0]) == pytest.approx(0.5) and sig(x[1]) == pytest.approx(0.5)
    assert sig(x[3]) == pytest.approx(59.5)
    assert isinstance(sig.inverse(10.0), float)


def test_sigmoid_inverse_rejects_a_margin_outside_half_the_ceiling():
    with pytest.raises(ModelError, match='margin_deg=40'):
        Sigmoid(60.0, 1000.0, 8000.0).inverse(10.0, margin_deg=40.0)


def test_sigmoid_derivative_matches_a_finite_difference():
    sig = Sigmoid(62.3, 1327.0, 7870.0)
    x = np.linspace(4000.0, 12000.0, 9)
    h = 1e-3
    numeric = (sig(x + h) - sig(x - h)) / (2 * h)
    assert np.allclose(sig.derivative(x), numeric, rtol=1e-6)


@pytest.mark.parametrize('args, name', [((0.0, 1.0, 0.0), 'a_deg=0.0'),
                                        ((10.0, -2.0, 0.0), 'b=-2.0'),
                                        ((10.0, 1.0, math.nan), 'x0=nan')])
def test_sigmoid_rejects_bad_parameters_naming_them(args, name):
    with pytest.raises(ModelError, match=name):
        Sigmoid(*args)


def test_linear_dc_gain_of_the_paper_s1_block_is_about_61():
    block = LinearBlock((1.0,), (0.9837,))
    assert block.dc_gain == pytest.approx(1.0 / (1.0 - 0.9837))
    x = block.simulate(np.full(2000, 2.0))
    assert x[-1] == pytest.approx(2.0 * block.dc_gain, rel=1e-6)


def test_linear_simulate_follows_the_difference_equation_with_delay():
    block = LinearBlock((0.7, -0.2), (1.1, -0.3), delay_samples=2)
    u = np.random.default_rng(1).uniform(0, 300, 200)
    x = np.zeros_like(u)
    for k in range(len(u)):
        acc = 0.0
        for i, fi in enumerate(block.f, start=1):
            acc += fi * x[k - i] if k - i >= 0 else 0.0
        for j, bj in enumerate(block.b):
            lag = k - 1 - block.delay_samples - j
            acc += bj * u[lag] if lag >= 0 else 0.0
        x[k] = acc
    assert np.allclose(block.simulate(u), x)


def test_linear_delay_shifts_the_first_response_sample():
    u = np.zeros(20)
    u[0] = 1.0
    for delay in (0, 3):
        x = LinearBlock((1.0,), (0.5,), delay_samples=delay).simulate(u)
        first = int(np.flatnonzero(x)[0])
        assert first == 1 + delay


def test_linear_step_reproduces_simulate_from_a_rest_state():
    block = LinearBlock((1.0, 0.4), (1.2, -0.35), delay_samples=1)
    u = _ramp()
    x = block.simulate(u, x_init=3.0)
    state = block.initial_state(3.0)
    stepped = [state.x]
    for uk in u[:-1]:
        state, xk = block.step(state, uk)
        stepped.append(xk)
    assert np.allclose(stepped, x)


def test_linear_rest_state_is_an_equilibrium():
    block = LinearBlock((2.0,), (0.9,))
    u_rest = 5.0 / block.dc_gain
    x = block.simulate(np.full(50, u_rest), x_init=5.0)
    assert np.allclose(x, 5.0)


def test_linear_block_rejects_unstable_poles():
    with pytest.raises(ModelError, match='unstable'):
        LinearBlock((1.0,), (1.01,))


@pytest.mark.parametrize('delay', [-1, 21, 1.5])
def test_linear_block_rejects_delays_out_of_range(delay):
    with pytest.raises(ModelError, match='delay_samples'):
        LinearBlock((1.0,), (0.5,), delay_samples=delay)


def test_linear_simulate_rejects_non_finite_input():
    with pytest.raises(ModelError, match='non-finite'):
        LinearBlock((1.0,), (0.5,)).simulate(np.array([0.0, math.inf]))


def test_paper_model_is_table_2_and_round_trips_through_subject_values():
    model = WienerModel.paper('S1')
    assert model.linear.f == (0.9837,)
    assert (model.sigmoid.a_deg, model.sigmoid.b, model.sigmoid.x0) == (67.32, 1618.0, 9090.0)
    assert WienerModel.from_subject(model.to_subject_values()) == model
    subject = Subject(values=validate(paper_subject('S2')))
    assert WienerModel.from_subject(subject) == WienerModel.paper('S2')


def test_paper_model_ramp_response_starts_at_rest_and_reaches_its_ceiling():
    model = WienerModel.paper('S1')
    y = model.simulate(_ramp())
    assert y[0] == pytest.approx(model.rest_angle_deg)
    assert model.sigmoid.a_deg - 1.0 < y.max() <= model.sigmoid.a_deg


def test_model_step_reproduces_simulate():
    model = WienerModel(LinearBlock((0.5, 0.4), (1.3, -0.4), 2), Sigmoid(60.0, 900.0, 7000.0),
                        input_gain=(0.6, 0.4), structure='hammerstein_wiener')
    u = _ramp()
    y = model.simulate(u)
    state = model.initial_state()
    stepped = [model.rest_angle_deg]
    for uk in u[:-1]:
        state, yk = model.step(state, uk)
        stepped.append(yk)
    assert np.allclose(stepped, y)


def test_static_inverse_undoes_the_static_curve_in_the_response_range():
    for gain in ((1.0,), (0.3, 0.9, -0.2)):
        model = WienerModel(LinearBlock((1.0,), (0.98,)), Sigmoid(60.0, 800.0, 7000.0),
                            input_gain=gain)
        u = np.linspace(100.0, 250.0, 16)
        assert np.allclose(model.static_inverse(model.static_curve(u)), u, atol=0.05)


def test_threshold_is_where_the_static_curve_passes_five_percent_of_its_span():
    model = WienerModel.paper('S1')
    rest, a = model.rest_angle_deg, model.sigmoid.a_deg
    threshold = model.threshold_us()
    assert model.static_curve(threshold) == pytest.approx(rest + 0.05 * (a - rest), abs=1e-6)
    assert 0.0 < threshold < model.threshold_us(0.5) < 350.0
    for bad in (0.0, 1.0, -0.1, math.nan, 1):
        with pytest.raises(ModelError, match='fraction='):
            model.threshold_us(bad)


def test_static_inverse_is_clamped_to_the_stimulator_range():
    # Centre at x0 / dc_gain = 600 us: angles above rest need more than 350 us.
    model = WienerModel(LinearBlock((1.0,), (0.98,)), Sigmoid(60.0, 100.0, 30000.0))
    assert model.static_inverse(30.0) == 350.0
    low = WienerModel.paper('S1').static_inverse(np.array([-10.0, 0.0]))
    assert np.array_equal(low, [0.0, 0.0])


def test_input_map_is_the_identity_for_unit_gain():
    model = WienerModel.paper('S2')
    u = np.linspace(0.0, 350.0, 8)
    assert np.array_equal(model.input_map(u), u)
    poly = WienerModel(model.linear, model.sigmoid, input_gain=(0.5, 0.5))
    assert poly.input_map(350.0) == pytest.approx(350.0)
    assert poly.input_map(175.0) == pytest.approx(350.0 * (0.25 + 0.125))


def test_model_rejects_a_non_monotone_input_polynomial():
    with pytest.raises(ModelError, match='non-decreasing'):
        WienerModel(LinearBlock((1.0,), (0.9,)), Sigmoid(60.0, 1.0, 1.0),
                    input_gain=(1.0, -1.0))


def test_model_rejects_a_negative_dc_gain_and_an_unknown_structure():
    with pytest.raises(ModelError, match='DC gain'):
        WienerModel(LinearBlock((-1.0,), (0.9,)), Sigmoid(60.0, 1.0, 1.0))
    with pytest.raises(ModelError, match="structure='narx'"):
        WienerModel(LinearBlock((1.0,), (0.9,)), Sigmoid(60.0, 1.0, 1.0), structure='narx')


def test_from_subject_names_a_missing_key():
    values = paper_subject('S1')
    del values['model.sigmoid_b']
    with pytest.raises(ModelError, match='model.sigmoid_b'):
        WienerModel.from_subject(values)
