# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Tuning on the identified model, the closed-loop simulation and the time-optimal bound."""

import math

import numpy as np
import pytest

from wrist_fes.control.pid import PidGains
from wrist_fes.control.tuner import FastPlant, loop_gain, PlantVariant, robust_variants
from wrist_fes.control.tuner import simulate_step, time_optimal_settling_s, tune
from wrist_fes.control.wiener_pid import WienerPid, WienerPidConfig
from wrist_fes.errors import ConfigError
from wrist_fes.model.wiener import LinearBlock, Sigmoid, WienerModel

S1 = WienerModel.paper('S1')


@pytest.fixture(scope='module')
def tuned_s1():
    # a short budget and 5 s steps keep this fast; the benchmark runs the full tuning
    return tune(S1, 350.0, duration_s=5.0, max_evaluations=60)


def test_fast_plant_matches_the_model_simulation():
    odd = WienerModel(LinearBlock(b=(0.6, 0.3), f=(1.2, -0.25), delay_samples=2), S1.sigmoid,
                      input_gain=(0.8, 0.5), structure='hammerstein_wiener')
    u = np.random.default_rng(3).uniform(0.0, 350.0, 300)
    for model in (S1, odd):
        plant = FastPlant(model)
        fast = [plant.angle()] + [plant.step(v) for v in u[:-1]]
        assert fast == pytest.approx(list(model.simulate(u)), abs=1e-9)


def test_time_optimal_bound_matches_the_first_order_solution():
    # full 350 us from rest: x[k] = 350 K (1 - f1^k); the 5 % edge of 30 deg is 28.5 deg
    edge_x = S1.sigmoid.inverse(30.0 - 0.05 * (30.0 - S1.rest_angle_deg))
    k = math.log(1.0 - edge_x / (350.0 * S1.linear.dc_gain)) / math.log(S1.linear.f[0])
    assert time_optimal_settling_s(S1, 30.0) == pytest.approx(k * 0.02, abs=0.002)


def test_time_optimal_bound_is_nan_when_the_limit_cannot_reach_the_band():
    assert math.isnan(time_optimal_settling_s(S1, 50.0, u_max_us=100.0))
    assert time_optimal_settling_s(S1, 30.0, 277.0) > time_optimal_settling_s(S1, 30.0, 350.0)


def test_tuned_gains_on_paper_s1_meet_overshoot_and_the_bound(tuned_s1):
    for metrics in tuned_s1.metrics:
        bound = time_optimal_settling_s(S1, metrics.reference_deg)
        assert metrics.overshoot_pct <= 1.0
        assert bound <= metrics.settling_time_s <= 1.2 * bound
        assert metrics.ss_rmse_deg < 0.05
    assert [m.reference_deg for m in tuned_s1.metrics] == [30.0, 50.0]
    assert tuned_s1.evaluations <= 60 + 3  # the budget holds (Nelder-Mead may overrun by one)


def test_tuning_beats_its_starting_point(tuned_s1):
    k = 2.0  # the first starting point: kp = 2 / K, Ti = tau, no derivative
    tau = S1.linear.time_constant_samples * S1.sample_time_s
    kp = k / loop_gain(S1, (30.0, 50.0), 'wiener')
    start = PidGains(kp=kp, ki=kp / tau)
    config = WienerPidConfig(gains=start, pw_max_us=350.0, angle_max_deg=67.32)
    run = simulate_step(S1, WienerPid(config, S1), 30.0).metrics()
    assert tuned_s1.metrics[0].settling_time_s < run.settling_time_s


def test_offset_is_tuned_within_the_threshold_and_predicted_with_it():
    result = tune(S1, 277.0, mode='plain', duration_s=5.0, max_evaluations=40, offset=True)
    assert 0.0 <= result.offset_us <= min(S1.threshold_us(), 0.95 * 277.0)
    config = WienerPidConfig(gains=result.gains, pw_max_us=277.0, angle_max_deg=67.32,
                             feedforward=False, mode='plain', offset_us=result.offset_us)
    again = simulate_step(S1, WienerPid(config, S1), 30.0).metrics()
    assert again.settling_time_s == pytest.approx(result.metrics[0].settling_time_s)
    assert tune(S1, 277.0, mode='plain', duration_s=5.0, max_evaluations=12).offset_us == 0.0


def test_plain_mode_tunes_gains_in_us_per_deg():
    result = tune(S1, 277.0, mode='plain', duration_s=5.0, max_evaluations=30)
    assert result.mode == 'plain' and not result.feedforward
    assert all(m.overshoot_pct < 5.0 for m in result.metrics)
    # us per deg are ~ 1 / (deg per us) = 1 / (dy/du): far above the us per x-unit gains
    assert result.gains.kp > 1.0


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


@pytest.mark.parametrize('kwargs,match', [({'mode': 'lqr'}, 'mode'),
                                          ({'references': (80.0,)}, 'references'),
                                          ({'max_evaluations': 2}, 'max_evaluations'),
                                          ({'variants': ()}, 'variants'),
                                          ({'offset': True, 'feedforward': True},
                                           'needs feedforward=False')])
def test_tune_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        tune(S1, 350.0, **kwargs)
