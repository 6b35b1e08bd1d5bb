# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Tests of wrist_fes.model.structures: parameter vectors, conversion, fits, NARX."""


import numpy as np
import pytest

from wrist_fes.errors import IdentificationError
from wrist_fes.identification.ramp import ramp_profile
from wrist_fes.model.narx import fit_narx
from wrist_fes.model.structures import bernstein_gain, fit_wiener, FitData, identity_fractions
from wrist_fes.model.structures import InitialGuess, structure_names, STRUCTURES
from wrist_fes.model.wiener import LinearBlock, Sigmoid, WienerModel

NOISE_DEG = 0.3
GUESS = InitialGuess(a_deg=60.0, centre_us=200.0, width_us=25.0, tau_s=0.3)


def _pw() -> np.ndarray:
    return np.concatenate([np.zeros(50), ramp_profile(350.0, 2.0), np.zeros(100)])


@pytest.mark.parametrize('name', sorted(STRUCTURES))
def test_converted_model_reproduces_the_fit_parametrisation(name):
    structure = STRUCTURES[name]
    theta, low, high = structure.initial(GUESS)
    rng = np.random.default_rng(5)
    theta = np.clip(theta + rng.normal(0.0, 0.05, theta.size) * (high - low) * 0.1, low, high)
    model = structure.to_model(theta, delay=2)
    u = _pw()
    expected = structure.predict_rel(theta, 2, u)
    assert np.allclose(model.simulate(u) - model.rest_angle_deg, expected, atol=1e-8)
    assert model.structure == name
    assert model.linear.b[0] + sum(model.linear.b[1:]) == pytest.approx(1.0)


def test_bernstein_identity_fractions_give_the_identity_polynomial():
    for degree in (2, 3, 5):
        gain = bernstein_gain(identity_fractions(degree))
        assert np.allclose(gain, [1.0] + [0.0] * (degree - 1), atol=1e-12)


def test_bernstein_polynomials_are_monotone_and_map_350_to_350():
    rng = np.random.default_rng(2)
    s = np.linspace(0.0, 1.0, 201)
    for _ in range(20):
        gain = bernstein_gain(rng.uniform(0.0, 1.0, 4))
        v = s * np.polyval(list(reversed(gain)), s)
        assert np.all(np.diff(v) >= -1e-12)
        assert v[-1] == pytest.approx(1.0)


def _steps() -> np.ndarray:
    levels = [0.0, 250.0, 0.0, 200.0, 300.0, 0.0, 150.0, 0.0]
    return np.repeat(levels, 60)


def _data(model: WienerModel, n: int = 4, noise: float = NOISE_DEG,
          u: np.ndarray | None = None) -> FitData:
    rng = np.random.default_rng(9)
    u = _pw() if u is None else u
    y = model.simulate(u) - model.rest_angle_deg
    return FitData.stack([u] * n, [y + rng.normal(0.0, noise, u.size) for _ in range(n)])


def test_delay_grid_finds_a_pure_delay_and_lowers_the_cost():
    true = WienerModel(LinearBlock((1.0,), (0.8,), delay_samples=6),
                       Sigmoid(60.0, 120.0, 1000.0), structure='wiener1_delay')
    data = _data(true, u=_steps())  # steps show a dead time; a slow ramp barely does
    plain = fit_wiener('wiener1', data, GUESS)
    delayed = fit_wiener('wiener1_delay', data, GUESS)
    assert plain.delay_samples == 0
    assert delayed.delay_samples == 6
    assert delayed.cost < plain.cost


def test_hammerstein_wiener_fits_a_curved_input_better_than_wiener1():
    true = WienerModel(LinearBlock((1.0,), (0.9,)), Sigmoid(60.0, 150.0, 1500.0),
                       input_gain=(0.2, 0.0, 0.8), structure='hammerstein_wiener')
    data = _data(true)
    floor = 0.5 * NOISE_DEG ** 2 * np.count_nonzero(data.mask)  # least-squares cost of the noise
    assert fit_wiener('hammerstein_wiener', data, GUESS).cost < 1.1 * floor
    assert fit_wiener('wiener1', data, GUESS).cost > 1.5 * floor


def test_narx_baseline_fits_and_simulates_finite_output():
    data = _data(WienerModel.paper('S1'), n=3)
    model = fit_narx(data, term_counts=(3, 4))
    y = model.simulate_rel(_pw())
    assert y.shape == _pw().shape and np.all(np.isfinite(y))
    assert len(model.terms) in (3, 4)
    assert model.describe()['structure'] == 'narx'


def test_unknown_structure_names_are_rejected_with_the_allowed_list():
    with pytest.raises(IdentificationError, match="'arx'.*wiener1"):
        structure_names(['wiener1', 'arx'])
    with pytest.raises(IdentificationError, match='unknown'):
        fit_wiener('narx', _data(WienerModel.paper('S1'), n=1), GUESS)
