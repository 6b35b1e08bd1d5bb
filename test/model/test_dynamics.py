# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The step-dynamics model: delay, activation, second-order limb (model/dynamics.py)."""

import numpy as np
import pytest
from scipy import signal

from wrist_fes.errors import ModelError
from wrist_fes.model.dynamics import LimbDynamics, zoh
from wrist_fes.model.wiener import WienerModel

TRUTH = LimbDynamics(delay_s=0.08, activation_tau_s=0.2, deactivation_tau_s=0.12,
                     natural_frequency_rad_s=7.0, damping_ratio=0.55, gain=1.0)


@pytest.mark.parametrize('den', [[0.15 / 49, 0.15 * 1.2 / 7 + 1 / 49, 0.15 + 1.2 / 7, 1.0],
                                 np.polymul([1 / 7, 1.0], [1 / 49, 2 / 7, 1.0]),  # triple pole
                                 [1 / 3600, 6 / 60, 1.0]])
@pytest.mark.parametrize('step_s', [0.002, 0.02])
def test_zoh_matches_scipy_cont2discrete_also_for_repeated_poles(den, step_s):
    den = np.asarray(den, dtype=float)
    b, a = zoh(den, step_s)
    bb, aa, _ = signal.cont2discrete((np.array([den[-1]]), den), step_s, method='zoh')
    np.testing.assert_allclose(a, aa, atol=1e-10)
    np.testing.assert_allclose(b, np.ravel(bb), rtol=1e-7, atol=1e-14)
    assert b[0] == 0.0 and np.sum(b) / np.sum(a) == pytest.approx(1.0)


def test_values_are_checked_and_round_trip_through_subject_keys():
    with pytest.raises(ModelError, match='damping_ratio=0.01 is out of range: allowed 0.05 to 5'):
        LimbDynamics(0.05, 0.1, 0.1, 8.0, 0.01)
    with pytest.raises(ModelError, match='delay_s'):
        LimbDynamics(float('nan'), 0.1, 0.1, 8.0, 0.5)
    values = TRUTH.to_values()
    assert set(values) == {'dynamics.delay_s', 'dynamics.activation_tau_s',
                           'dynamics.deactivation_tau_s', 'dynamics.natural_frequency_rad_s',
                           'dynamics.damping_ratio', 'dynamics.gain'}
    assert LimbDynamics.from_values(values) == TRUTH
    assert LimbDynamics.from_values({'model.structure': 'wiener1'}) is None
    with pytest.raises(ModelError, match='come together'):
        LimbDynamics.from_values({'dynamics.delay_s': 0.05})


def test_step_response_delay_rise_and_under_damped_overshoot():
    t, y = TRUTH.step_response(4.0)
    assert np.all(y[t <= 0.08] == 0.0), 'nothing moves before the delay'
    assert y[np.searchsorted(t, 0.1)] > 0.0
    assert y[-1] == pytest.approx(1.0, abs=1e-3)
    over = LimbDynamics(0.0, 0.005, 0.005, 7.0, 0.3).step_response(3.0)[1]
    assert over.max() == pytest.approx(1.0 + np.exp(-np.pi * 0.3 / np.sqrt(1 - 0.09)), abs=0.01)


def test_activation_falls_with_its_own_time_constant():
    v = np.r_[np.ones(150), np.zeros(150)]  # 3 s on, 3 s off at 50 Hz
    quick_fall = LimbDynamics(0.0, 0.3, 0.05, 30.0, 1.0).simulate(v)
    slow_fall = LimbDynamics(0.0, 0.3, 0.3, 30.0, 1.0).simulate(v)
    np.testing.assert_allclose(quick_fall[:150], slow_fall[:150])  # the same rise
    k = 150 + 15  # 0.3 s after the step down
    assert quick_fall[k] < 0.1 < slow_fall[k]


def test_simulate_is_the_basis_times_the_levels_and_matches_the_linear_block():
    v = np.r_[np.zeros(10), 20.0 * np.ones(60), 35.0 * np.ones(60), 20.0 * np.ones(60)]
    d = LimbDynamics(0.06, 0.15, 0.15, 7.0, 0.6, gain=1.2)
    basis, levels = d.basis(v)
    np.testing.assert_array_equal(levels, [20.0, 35.0])
    np.testing.assert_allclose(d.simulate(v), basis @ (1.2 * levels))
    block = d.linear_block(0.02)
    assert block.delay_samples == 3 and block.dc_gain == pytest.approx(1.0)
    exact = 1.2 * signal.lfilter(block.numerator, block.denominator, v)
    assert np.max(np.abs(d.simulate(v) - exact)) < 0.01 * 35.0, 'mid-step hold on 2 ms'


def test_plant_keeps_the_static_curve_and_takes_the_dynamics():
    model = WienerModel.paper('S1')
    plant = TRUTH.plant(model)
    u = np.array([0.0, 100.0, 200.0, 300.0])
    np.testing.assert_allclose(plant.static_curve(u), model.static_curve(u))
    assert plant.linear.delay_samples == 4 and len(plant.linear.f) == 3
