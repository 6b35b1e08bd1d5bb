# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Tuning on the identified model, the closed-loop simulation and the time-optimal bound."""

from dataclasses import replace
import math

import pytest

from wrist_fes.control.pid import PidGains
from wrist_fes.control.plants import PlantVariant, prior_variants, robust_variants
from wrist_fes.control.plants import simulate_step
from wrist_fes.control.tuner import Checker, conservative_design, Constraints
from wrist_fes.control.tuner import FALLBACK_CONSTRAINTS, loop_gain, operating_angles
from wrist_fes.control.tuner import time_optimal_settling_s, tune
from wrist_fes.control.wiener_pid import WienerPid, WienerPidConfig
from wrist_fes.errors import ConfigError, TuningError
from wrist_fes.model.wiener import LinearBlock, Sigmoid, WienerModel

S1 = WienerModel.paper('S1')


@pytest.fixture(scope='module')
def tuned_s1():
    # a short budget and 5 s steps keep this fast; the benchmark runs the full tuning
    return tune(S1, 350.0, duration_s=5.0, max_evaluations=60, constraints=None)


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


@pytest.mark.parametrize('kwargs,match', [({'mode': 'lqr'}, 'mode'),
                                          ({'references': (80.0,)}, 'references'),
                                          ({'max_evaluations': 2}, 'max_evaluations'),
                                          ({'variants': ()}, 'variants'),
                                          ({'offset': True, 'feedforward': True},
                                           'needs feedforward=False')])
def test_tune_rejects_bad_arguments(kwargs, match):
    with pytest.raises(ConfigError, match=match):
        tune(S1, 350.0, **kwargs)


HW = WienerModel(LinearBlock(b=(1.0,), f=(0.92,), delay_samples=1),
                 Sigmoid(66.8, 106.0, 3429.0), input_gain=(3.9, -7.8, 7.8, -3.9, 1.0),
                 structure='hammerstein_wiener')


@pytest.fixture(scope='module')
def constrained():
    variants = robust_variants(HW)
    return tune(HW, 277.0, mode='plain', offset=True, duration_s=5.0, max_evaluations=40,
                variants=variants, nominal=variants[0],
                uncertainty=variants + prior_variants(HW))


def test_constrained_tuning_meets_every_constraint_over_the_set(constrained):
    check = constrained.check
    assert constrained.status in ('met', 'detuned') and check.ok
    names = [c.name for c in check.constraints]
    assert names == ['overshoot', 'gain margin', 'phase margin', 'delay margin']
    assert all(m.overshoot_pct <= 2.0 for m in constrained.metrics)
    plants = {row.plant for row in check.margins}
    assert {'muscle', 'late, weak', 'late, strong', 'prior slow', 'prior fast'} <= plants
    angles = sorted({row.reference_deg for row in check.margins})
    assert angles == pytest.approx([10.0, 50.0 / 3, 20.0, 30.0, 100.0 / 3, 50.0])
    assert min(row.margins.gain for row in check.margins) >= 2.0
    binding = check.binding
    assert binding.slack == min(c.slack for c in check.constraints)
    assert binding.text().startswith(binding.name)


def test_the_unconstrained_design_of_the_same_law_misses_the_margins(constrained):
    variants = robust_variants(HW)
    free = tune(HW, 277.0, mode='plain', offset=True, duration_s=5.0, max_evaluations=40,
                variants=variants, nominal=variants[0], constraints=None)
    assert free.check is None
    config = WienerPidConfig(gains=free.gains, pw_max_us=277.0, angle_max_deg=70.0,
                             feedforward=False, mode='plain', offset_us=free.offset_us)
    checker = Checker(HW, config, (30.0, 50.0), variants[0], variants + prior_variants(HW))
    assert not checker.check(config).ok  # the margins change the design


def test_a_design_that_meets_nothing_is_an_error_with_a_conservative_fallback():
    impossible = Constraints(delay_margin_s=20.0)  # only a very slow loop gets there
    with pytest.raises(TuningError, match='no plain design met the constraints') as err:
        tune(S1, 277.0, mode='plain', duration_s=4.0, max_evaluations=10,
             constraints=impossible)
    fallback = err.value.fallback
    assert fallback.status == 'fallback' and fallback.check.ok
    assert fallback.gains.kp == 0.0 and fallback.gains.kd == 0.0 and fallback.gains.ki > 0.0
    assert fallback.offset_us == 0.0 and not fallback.feedforward
    assert min(row.margins.delay_s for row in fallback.check.margins) >= 20.0
    assert 'delay margin' in str(err.value) and 'conservative fallback' in str(err.value)


def test_conservative_design_is_the_largest_integral_gain_meeting_the_margins():
    config = WienerPidConfig(gains=PidGains(1.0), pw_max_us=277.0, angle_max_deg=70.0,
                             feedforward=False, mode='plain')
    checker = Checker(S1, config, (30.0,), PlantVariant(label='model'), ())
    design, check = conservative_design(checker)
    assert check.ok
    bigger = replace(design, gains=PidGains(0.0, design.gains.ki * 1.05, 0.0, design.gains.n))
    assert not checker.check(bigger, constraints=FALLBACK_CONSTRAINTS).ok


def test_operating_angles_cover_the_way_up_to_each_reference():
    assert operating_angles((30.0,)) == pytest.approx((10.0, 20.0, 30.0))


@pytest.mark.parametrize('field,value', [('overshoot_pct', 0.0), ('gain_margin', 1.0),
                                         ('phase_margin_deg', math.nan),
                                         ('delay_margin_s', -1.0)])
def test_constraints_reject_bad_limits(field, value):
    with pytest.raises(ConfigError, match=field):
        Constraints(**{field: value})
