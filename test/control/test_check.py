# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The tuning check's judgement of a step and its bounded detune loop."""

import math

import numpy as np
import pytest

from wrist_fes.control.check import check_reference_deg, CheckSettings, judge_step
from wrist_fes.control.check import sign_changes, TuningCheck
from wrist_fes.control.pid import PidGains
from wrist_fes.errors import ConfigError

T = np.arange(1, 301) * 0.02  # 6 s at 50 Hz
REF = 20.0


def _response(overshoot=0.0, tau=0.25, wobble_hz=0.0, wobble_deg=0.0, final=REF):
    """Return a step response: first order, an optional overshoot bump and a sine."""
    y = final * (1.0 - np.exp(-T / tau))
    y += overshoot / 100.0 * REF * np.exp(-((T - 4 * tau) / tau) ** 2)
    return y + wobble_deg * np.sin(2.0 * math.pi * wobble_hz * T)


def test_a_clean_fast_step_passes():
    result = judge_step(T, _response(), REF, 0.0)
    assert result.passed and not result.slow
    assert result.overshoot_pct == 0.0 and result.settling_s < 1.0


@pytest.mark.parametrize('kwargs,failure', [
    ({'overshoot': 12.0}, 'overshoot'),
    ({'wobble_hz': 1.5, 'wobble_deg': 2.0}, 'oscillation'),
    ({'final': 17.0}, 'unsettled'),
])
def test_failures_are_named(kwargs, failure):
    result = judge_step(T, _response(**kwargs), REF, 0.0)
    assert not result.passed and failure in result.failures


def test_a_guard_event_fails_the_step():
    result = judge_step(T, _response(), REF, 0.0, guard_acted=True)
    assert result.failures == ('guard',)


def test_a_slow_stable_step_passes_flagged_slow():
    result = judge_step(T, _response(tau=0.8), REF, 0.0)
    assert result.passed and result.slow and result.settling_s > 1.5


def test_sign_changes_use_a_hysteresis_band():
    error = np.array([5, 0.4, -0.4, 0.4, -5, -0.2, 5, 5])
    assert sign_changes(error, 1.0) == 2


def test_check_reference_is_a_fraction_of_the_span_below_the_limit():
    assert check_reference_deg(60.0, 70.0) == pytest.approx(24.0)
    assert check_reference_deg(60.0, 20.0) == pytest.approx(15.0)
    with pytest.raises(ConfigError, match='no room'):
        check_reference_deg(5.0, 70.0)


def _step(passed: bool):
    return judge_step(T, _response(overshoot=0.0 if passed else 20.0), REF, 0.0)


def test_the_loop_detunes_after_a_failed_round_and_verifies_the_passing_gains():
    tuned = PidGains(2.0, 8.0, 0.1, 20.0)
    check = TuningCheck(tuned, CheckSettings(detune_factor=0.5))
    assert check.gains == tuned and check.factor == 1.0
    check.record([_step(False), _step(True)])
    assert not check.done and check.gains == PidGains(1.0, 4.0, 0.05, 20.0)
    check.record([_step(True), _step(True)])
    assert check.done and check.verified.gains == PidGains(1.0, 4.0, 0.05, 20.0)
    report = check.report()
    assert report['result'] == 'verified' and report['rounds'] == 2
    assert report['gain_factor'] == 0.5 and report['overshoot_pct'] == [0.0, 0.0]
    assert all(isinstance(v, float) for v in report['settling_s'] + report['sign_changes'])
    assert check.summary().startswith('verified with the gains x0.5; round 1 (gains x1): '
                                      'failed: overshoot; round 2 (gains x0.5): passed')


def test_the_loop_is_bounded_and_fails_without_verifying():
    check = TuningCheck(PidGains(2.0, 8.0), CheckSettings(max_rounds=2))
    check.record([_step(False)])
    check.record([_step(False)])
    assert check.done and check.verified is None
    assert check.report()['result'] == 'failed'
    with pytest.raises(ConfigError, match='done'):
        check.record([_step(True)])


@pytest.mark.parametrize('field,value', [('fraction', 0.9), ('steps', 0), ('max_rounds', 6),
                                         ('detune_factor', 1.0), ('step_s', math.inf)])
def test_settings_reject_out_of_range_values(field, value):
    with pytest.raises(ConfigError, match=field):
        CheckSettings(**{field: value})


def test_a_round_that_only_failed_to_settle_ends_the_check():
    check = TuningCheck(PidGains(2.0, 8.0))
    check.record([judge_step(T, _response(final=17.0), REF, 0.0)])
    assert check.done and check.verified is None and len(check.rounds) == 1
