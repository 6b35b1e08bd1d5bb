# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Tracking metrics on analytic signals, trial detection and the Table 4 summary."""

import json
import math

import numpy as np
import pytest

from wrist_fes.control.tracking import find_tracking_trials, format_summary, format_trials
from wrist_fes.control.tracking import report_dict, SS_NOTE, summarize_by_reference
from wrist_fes.control.tracking import TrackingMetrics, trial_metrics
from wrist_fes.errors import ConfigError

T = np.arange(0.0, 10.0, 0.001)


def _first_order(tau_s, ref=30.0, y0=0.0):
    return y0 + (ref - y0) * (1.0 - np.exp(-T / tau_s))


def _second_order(zeta, wn, ref=30.0):
    wd = wn * math.sqrt(1.0 - zeta ** 2)
    phi = math.acos(zeta)
    return ref * (1.0 - np.exp(-zeta * wn * T) * np.sin(wd * T + phi) / math.sqrt(1 - zeta ** 2))


@pytest.mark.parametrize('tau', [0.3, 1.2])
def test_first_order_rise_time_is_ln9_tau(tau):
    m = trial_metrics(T, 30.0, _first_order(tau))
    assert m.rise_time_s == pytest.approx(math.log(9.0) * tau, rel=1e-3)  # 2.197 tau


@pytest.mark.parametrize('tau', [0.3, 1.2])
def test_first_order_settling_time_is_ln20_tau(tau):
    m = trial_metrics(T, 30.0, _first_order(tau))
    assert m.settling_time_s == pytest.approx(math.log(20.0) * tau, rel=1e-3)  # 2.996 tau


def test_first_order_has_no_overshoot_and_iae_tau_times_step():
    m = trial_metrics(T, 30.0, _first_order(0.5))
    assert m.overshoot_pct == 0.0
    assert m.iae_deg_s == pytest.approx(30.0 * 0.5, rel=1e-3)  # int of 30 exp(-t/tau)


def test_second_order_overshoot_matches_the_formula():
    zeta = 0.5
    m = trial_metrics(T, 30.0, _second_order(zeta, 6.0))
    expected = 100.0 * math.exp(-zeta * math.pi / math.sqrt(1 - zeta ** 2))  # 16.3 %
    assert m.overshoot_pct == pytest.approx(expected, rel=1e-3)


def test_settling_needs_to_stay_inside_the_band():
    # an underdamped response enters the 5 % band, leaves it, and comes back later
    y = _second_order(0.2, 8.0)
    m = trial_metrics(T, 30.0, y)
    first_entry = T[np.argmax(np.abs(y - 30.0) <= 1.5)]
    assert m.settling_time_s > first_entry + 0.2
    assert np.all(np.abs(y[T > m.settling_time_s + 1e-3] - 30.0) <= 1.5)


def test_steady_state_rmse_uses_only_the_last_5_s():
    y = _first_order(0.3).copy()
    y[T < 5.0 - 0.01] += 10.0  # errors early on do not count
    y[T >= 5.0] += 0.5  # a constant 0.5 deg offset in the window
    assert trial_metrics(T, 30.0, y).ss_rmse_deg == pytest.approx(0.5, rel=1e-3)


def test_unreached_and_unsettled_give_nan():
    y = _first_order(0.3, ref=20.0)  # levels off 10 deg short of 30
    m = trial_metrics(T, 30.0, y)
    assert math.isnan(m.rise_time_s) and math.isnan(m.settling_time_s)


def test_downward_step_is_measured_from_the_start_angle():
    y = _first_order(0.5, ref=30.0, y0=50.0)
    m = trial_metrics(T, 30.0, y)
    assert m.rise_time_s == pytest.approx(math.log(9.0) * 0.5, rel=1e-3)
    assert m.overshoot_pct == 0.0


def test_rejects_mismatched_or_flat_inputs():
    with pytest.raises(ConfigError, match='equal length'):
        trial_metrics(T, 30.0, T[:-1])
    with pytest.raises(ConfigError, match='no step'):
        trial_metrics(T, 0.0, np.zeros_like(T))
    with pytest.raises(ConfigError, match='increasing'):
        trial_metrics(T[::-1], 30.0, _first_order(0.5))


def _recording():
    """Return a recording: reference 30, rest, 50, rest at 10 Hz; first-order angle at 100 Hz."""
    ref_t = np.arange(0.0, 32.0, 0.1)
    ref_v = np.select([ref_t < 10, ref_t < 15, ref_t < 25], [30.0, 0.0, 50.0], 0.0)
    ang_t = np.arange(0.0, 32.0, 0.01)
    target = np.select([ang_t < 10, ang_t < 15, ang_t < 25], [30.0, 0.0, 50.0], 0.0)
    angle = np.zeros_like(ang_t)
    for k in range(1, ang_t.size):  # first order, tau 0.4 s
        angle[k] = angle[k - 1] + 0.01 / 0.4 * (target[k - 1] - angle[k - 1])
    return ref_t, ref_v, ang_t, angle


def test_each_step_to_a_non_zero_reference_starts_a_trial():
    trials = find_tracking_trials(*_recording())
    assert [(t.start_s, t.reference_deg) for t in trials] == [(0.0, 30.0), (15.0, 50.0)]
    assert all(t.complete for t in trials)
    assert trials[1].start_deg == pytest.approx(0.0, abs=0.01)  # rested back to ~0
    assert trials[1].t_s[0] == pytest.approx(0.0) and trials[1].t_s[-1] < 10.0


def test_a_trial_cut_short_by_the_next_step_is_marked_incomplete():
    ref_t = np.array([0.0, 4.0])
    ref_v = np.array([30.0, 45.0])
    ang_t = np.arange(0.0, 20.0, 0.01)
    angle = np.minimum(ang_t * 20.0, 30.0)
    trials = find_tracking_trials(ref_t, ref_v, ang_t, angle)
    assert [t.complete for t in trials] == [False, True]
    assert trials[1].start_deg == pytest.approx(30.0)


def test_non_finite_reference_messages_are_ignored():
    ref_t, ref_v, ang_t, angle = _recording()
    ref_v = ref_v.copy()
    ref_v[5] = math.nan
    assert len(find_tracking_trials(ref_t, ref_v, ang_t, angle)) == 2


def test_metrics_of_found_trials_match_the_first_order_response():
    trial = find_tracking_trials(*_recording())[0]
    m = trial.metrics()
    assert m.rise_time_s == pytest.approx(math.log(9.0) * 0.4, rel=0.05)


def _metric(ref, rise, settle=1.0):
    return TrackingMetrics(ref, rise, settle, 1.0, 0.1, 5.0, 10.0)


def test_summary_gives_mean_and_sample_sd_per_reference():
    summaries = summarize_by_reference([_metric(30.0, 1.0), _metric(50.0, 2.0),
                                        _metric(30.0, 3.0), _metric(50.0, 2.0)])
    assert [s.reference_deg for s in summaries] == [30.0, 50.0]
    assert summaries[0].mean['rise_time_s'] == pytest.approx(2.0)
    assert summaries[0].sd['rise_time_s'] == pytest.approx(math.sqrt(2.0))
    assert summaries[1].sd['rise_time_s'] == 0.0


def test_summary_leaves_unsettled_trials_out_of_the_mean_and_counts_them():
    s = summarize_by_reference([_metric(30.0, 1.0, math.nan), _metric(30.0, 1.0, 2.0)])[0]
    assert s.mean['settling_time_s'] == 2.0 and s.n == 2 and s.n_unsettled == 1


def test_every_report_states_the_rmse_window():
    metrics = [_metric(30.0, 1.0), _metric(30.0, math.nan)]
    summaries = summarize_by_reference(metrics)
    assert SS_NOTE == 'steady-state RMSE over the last 5 s of each 10 s trial'
    assert SS_NOTE in format_trials(metrics)
    assert SS_NOTE in format_summary(summaries)
    report = report_dict(metrics, summaries)
    assert report['note'] == SS_NOTE
    text = json.dumps(report, allow_nan=False)  # NaN became null: valid JSON
    assert json.loads(text)['trials'][1]['rise_time_s'] is None
