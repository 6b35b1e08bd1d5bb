# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The tuner's plants: the model, its surrogates, the limb stage, the closed-loop step."""

import math

import numpy as np
import pytest

from wrist_fes.control.pid import PidGains
from wrist_fes.control.plants import dynamics_variants, FastPlant, identified_dynamics
from wrist_fes.control.plants import PlantVariant, prior_variants, robust_variants, simulate_step
from wrist_fes.control.wiener_pid import WienerPid, WienerPidConfig
from wrist_fes.errors import ConfigError
from wrist_fes.model.wiener import LinearBlock, Sigmoid, WienerModel

S1 = WienerModel.paper('S1')


def test_fast_plant_matches_the_model_simulation():
    odd = WienerModel(LinearBlock(b=(0.6, 0.3), f=(1.2, -0.25), delay_samples=2), S1.sigmoid,
                      input_gain=(0.8, 0.5), structure='hammerstein_wiener')
    u = np.random.default_rng(3).uniform(0.0, 350.0, 300)
    for model in (S1, odd):
        plant = FastPlant(model)
        fast = [plant.angle()] + [plant.step(v) for v in u[:-1]]
        assert fast == pytest.approx(list(model.simulate(u)), abs=1e-9)


def test_extra_delay_delays_the_command():
    config = WienerPidConfig(gains=PidGains(kp=0.01, ki=0.01), pw_max_us=350.0,
                             angle_max_deg=67.32)
    plain = simulate_step(S1, WienerPid(config, S1), 30.0, duration_s=1.0)
    late = simulate_step(S1, WienerPid(config, S1), 30.0, duration_s=1.0,
                         variant=PlantVariant(extra_delay_samples=2))
    assert late.angle_deg[1:3] == pytest.approx([S1.rest_angle_deg] * 2)
    assert plain.angle_deg[2] > late.angle_deg[2]


def test_weaker_plant_needs_the_integral_to_reach_the_reference():
    config = WienerPidConfig(gains=PidGains(kp=0.05, ki=0.0), pw_max_us=350.0,
                             angle_max_deg=67.32)
    nominal = simulate_step(S1, WienerPid(config, S1), 30.0)
    weak = simulate_step(S1, WienerPid(config, S1), 30.0, variant=PlantVariant(gain_scale=0.8))
    assert nominal.angle_deg[-1] == pytest.approx(30.0, abs=0.1)
    assert weak.angle_deg[-1] < 29.0  # feedforward from the nominal model falls short


def _steps(plant, u, n):
    return np.array([plant.step(u) for _ in range(n)])


def test_static_first_surrogate_keeps_the_static_curve_and_answers_at_once():
    steep = WienerModel(LinearBlock(b=(1.0,), f=(0.92,), delay_samples=1),
                        Sigmoid(66.8, 106.0, 3429.0), input_gain=(3.9, -7.8, 7.8, -3.9, 1.0),
                        structure='hammerstein_wiener')
    u = float(steep.static_inverse(30.0))
    model = _steps(FastPlant(steep), u, 400)
    surrogate = _steps(FastPlant(steep, PlantVariant('static_first')), u, 400)
    assert model[-1] == pytest.approx(30.0, abs=0.01)
    assert surrogate[-1] == pytest.approx(30.0, abs=0.01)  # the same static curve
    # a step from rest: the steep Wiener model waits for x to charge, the surrogate rises
    assert model[10] < 1.0 < 10.0 < surrogate[10]


def test_time_scale_and_extra_lag_keep_the_static_gain():
    variant = PlantVariant('static_first', extra_delay_samples=3, extra_lag_s=0.1,
                           time_scale=0.5)
    u = float(S1.static_inverse(40.0))
    y = _steps(FastPlant(S1, variant), u, 1500)
    assert y[:3] == pytest.approx([S1.rest_angle_deg] * 3)  # the extra delay
    assert y[-1] == pytest.approx(40.0, abs=0.01)
    half = FastPlant(S1, PlantVariant('static_first', time_scale=0.5))
    full = FastPlant(S1, PlantVariant('static_first'))
    assert _steps(half, u, 30)[-1] > _steps(full, u, 30)[-1]  # twice as fast


def test_robust_variants_are_muscle_like_surrogates():
    variants = robust_variants(S1)
    assert all(v.structure == 'static_first' and v.extra_delay_samples >= 3 for v in variants)
    assert min(v.gain_scale for v in variants) < 1.0 < max(v.gain_scale for v in variants)


@pytest.mark.parametrize('kwargs,match', [({'structure': 'arx'}, 'structure'),
                                          ({'extra_delay_samples': -1}, 'extra_delay'),
                                          ({'gain_scale': 0.0}, 'gain_scale'),
                                          ({'time_scale': math.nan}, 'time_scale'),
                                          ({'extra_lag_s': -0.1}, 'extra_lag_s')])
def test_plant_variant_rejects_bad_values(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        PlantVariant(**kwargs)


def test_limb_stage_has_unit_dc_gain_and_the_overshoot_of_its_damping():
    zeta = 0.5
    variant = PlantVariant('dynamics', natural_frequency_rad_s=7.0, damping_ratio=zeta)
    u = float(S1.static_inverse(30.0))
    y = _steps(FastPlant(S1, variant), u, 500)
    rest = S1.rest_angle_deg
    expected = math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta))
    assert y[-1] == pytest.approx(30.0, abs=0.01)
    assert (y.max() - 30.0) / (30.0 - rest) == pytest.approx(expected, rel=0.02)


def test_dynamics_structure_is_the_static_curve_through_its_own_lag_and_delay():
    variant = PlantVariant('dynamics', extra_delay_samples=4, extra_lag_s=0.2)
    u = float(S1.static_inverse(40.0))
    y = _steps(FastPlant(S1, variant), u, 600)
    assert y[:4] == pytest.approx([S1.rest_angle_deg] * 4)
    assert y[4] > S1.rest_angle_deg
    k63 = int(np.argmax(y >= S1.rest_angle_deg + 0.632 * (40.0 - S1.rest_angle_deg)))
    assert (k63 - 4) * 0.02 == pytest.approx(0.2, abs=0.03)  # the lag alone: S1's block is gone
    assert y[-1] == pytest.approx(40.0, abs=0.01)


def test_identified_dynamics_need_every_key():
    values = {'dynamics.delay_s': 0.085, 'dynamics.activation_tau_s': 0.2,
              'dynamics.natural_frequency_rad_s': 7.0, 'dynamics.damping_ratio': 0.5,
              'dynamics.gain': 1.1, 'model.sample_time_s': 0.02}
    plant = identified_dynamics(values)
    assert plant.structure == 'dynamics' and plant.extra_delay_samples == 4
    assert (plant.extra_lag_s, plant.natural_frequency_rad_s, plant.damping_ratio,
            plant.gain_scale) == (0.2, 7.0, 0.5, 1.1)
    assert identified_dynamics({**values, 'dynamics.gain': None}) is None
    assert identified_dynamics({}) is None
    around = dynamics_variants(plant)
    assert max(v.extra_delay_samples for v in around) == 6  # +40 ms
    assert min(v.damping_ratio for v in around) == pytest.approx(0.4)
    scales = {round(v.gain_scale, 3) for v in around}
    assert scales == {1.1, round(1.1 * 0.85, 3), round(1.1 * 1.15, 3)}


def test_prior_variants_are_the_slow_late_and_the_fast_early_corner():
    slow, fast = prior_variants(S1)
    assert (slow.extra_delay_samples, slow.natural_frequency_rad_s, slow.damping_ratio) == \
        (6, 5.0, 0.5)
    assert (fast.extra_delay_samples, fast.natural_frequency_rad_s, fast.damping_ratio) == \
        (3, 10.0, 1.0)
