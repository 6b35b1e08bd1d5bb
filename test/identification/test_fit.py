# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Tests of wrist_fes.identification.fit: trials, Eq. 3, splits, the fit, the report."""

import json
import math

import numpy as np
import pytest

from wrist_fes.errors import IdentificationError
from wrist_fes.identification.export import subject_report, subject_values
from wrist_fes.identification.fit import _select, fit_structure, identify
from wrist_fes.identification.ramp import ramp_profile
from wrist_fes.identification.results import IterationResult, StructureResult
from wrist_fes.identification.scoring import best_fit_percent, splits
from wrist_fes.identification.trials import find_trials, Trial
from wrist_fes.model.wiener import WienerModel
from wrist_fes.storage.subject import subject_yaml_text

T = 0.02


def _ramp_pw(step_us: float = 2.0, rest_before: int = 50, rest_after: int = 200) -> np.ndarray:
    return np.concatenate([np.zeros(rest_before), ramp_profile(350.0, step_us),
                           np.zeros(rest_after)])


def _model_trials(model: WienerModel, n: int, noise_deg: float, seed: int,
                  offset_deg: float = 0.0) -> list:
    rng = np.random.default_rng(seed)
    pw = _ramp_pw()
    t = np.arange(pw.size) * T
    y = model.simulate(pw) + offset_deg
    return [Trial(f'trial{i + 1:02d}', t, pw, y + rng.normal(0.0, noise_deg, pw.size))
            for i in range(n)]


@pytest.fixture(scope='module')
def paper_trials():
    return _model_trials(WienerModel.paper('S1'), 6, 0.5, seed=3, offset_deg=2.0)


def test_fit_recovers_the_paper_model_from_noisy_ramps(paper_trials):
    model = fit_structure('wiener1', paper_trials)
    true = WienerModel.paper('S1')
    assert model.linear.f[0] == pytest.approx(true.linear.f[0], abs=0.002)
    assert model.sigmoid.a_deg == pytest.approx(true.sigmoid.a_deg, abs=1.0)
    # Centre and width of the static curve in us: x0 / dc and b / dc.
    dc, dc_true = model.linear.dc_gain, true.linear.dc_gain
    assert model.sigmoid.x0 / dc == pytest.approx(true.sigmoid.x0 / dc_true, abs=2.0)
    assert model.sigmoid.b / dc == pytest.approx(true.sigmoid.b / dc_true, rel=0.05)


def test_best_fit_matches_a_hand_computed_case():
    # ||y - y_hat|| = 1, mean 1.5, ||y - mean|| = sqrt(5).
    y, y_hat = [0.0, 1.0, 2.0, 3.0], [0.0, 1.0, 2.0, 2.0]
    assert best_fit_percent(y, y_hat) == pytest.approx(100.0 * (1.0 - 1.0 / math.sqrt(5.0)))
    assert best_fit_percent(y, y) == 100.0
    assert best_fit_percent(y, [1.5] * 4) == pytest.approx(0.0)


def test_best_fit_rejects_a_constant_measurement_and_mismatched_shapes():
    with pytest.raises(IdentificationError, match='constant'):
        best_fit_percent([1.0, 1.0], [1.0, 2.0])
    with pytest.raises(IdentificationError, match='shape'):
        best_fit_percent([1.0, 2.0], [1.0])


def test_splits_are_seeded_disjoint_and_cover_every_trial():
    first = splits(10, seed=7)
    assert first == splits(10, seed=7)
    assert first != splits(10, seed=8)
    assert len(first) == 3
    for split in first:
        assert len(split.validation) == 2 and len(split.identification) == 8
        assert not set(split.validation) & set(split.identification)
        assert set(split.validation) | set(split.identification) == set(range(10))
    assert len({s.validation for s in first}) == 3


def test_splits_reject_a_validation_count_out_of_range():
    with pytest.raises(IdentificationError, match='n_validation=3'):
        splits(3, seed=0, n_validation=3)


def _stream(ramps, rate_hz=100.0, rest_s=4.0, angle_fn=None):
    """Return (t, pw, angle) of ramps separated by rest; angle_fn(pw, i) gives the angle."""
    dt = 1.0 / rate_hz
    t_parts, pw_parts, angle_parts = [], [], []
    t0 = 0.0
    for i, ramp in enumerate(ramps):
        pw = np.concatenate([np.zeros(int(rest_s * rate_hz)), np.repeat(ramp, 2)])
        t = t0 + np.arange(pw.size) * dt
        angle = angle_fn(pw, i) if angle_fn else pw / 10.0
        t_parts.append(t)
        pw_parts.append(pw)
        angle_parts.append(angle)
        t0 = t[-1] + dt
    tail = np.zeros(int(rest_s * rate_hz))
    t_parts.append(t0 + np.arange(tail.size) * dt)
    pw_parts.append(tail)
    angle_parts.append(tail.copy())
    return np.concatenate(t_parts), np.concatenate(pw_parts), np.concatenate(angle_parts)


def test_find_trials_cuts_each_ramp_with_a_second_of_rest_around_it():
    ramp = ramp_profile(100.0, 2.0)  # 101 pulses, about 2 s at 50 Hz
    t, pw, angle = _stream([ramp, ramp, ramp])
    trials = find_trials(t, pw, t, angle)
    assert [tr.name for tr in trials] == ['trial01', 'trial02', 'trial03']
    for trial in trials:
        assert trial.usable
        assert np.allclose(np.diff(trial.t_s), T)
        active = np.flatnonzero(trial.pw_us > 0)
        assert active[0] * T == pytest.approx(1.0, abs=0.03)
        assert (trial.pw_us.size - 1 - active[-1]) * T == pytest.approx(1.0, abs=0.05)
        assert trial.pw_us.max() == 100.0
        assert np.allclose(trial.angle_deg, trial.pw_us / 10.0, atol=0.21)


def test_find_trials_skips_a_cut_ramp_and_a_short_blip_and_bridges_a_dropout():
    ramp = ramp_profile(100.0, 2.0)
    holed = ramp.copy()
    holed[40:45] = 0.0  # 0.1 s of zeros inside the ramp: same trial
    t, pw, angle = _stream([ramp, np.array([50.0, 50.0, 50.0]), holed])
    start = np.flatnonzero(pw > 0)[0] + 20  # the record starts inside the first ramp
    trials = find_trials(t[start:], pw[start:], t[start:], angle[start:])
    assert len(trials) == 1
    assert trials[0].pw_us.max() == 100.0
    assert np.count_nonzero(trials[0].pw_us > 0) >= ramp.size - 10


def test_find_trials_flags_a_trial_without_angle_as_no_angle():
    ramp = ramp_profile(100.0, 2.0)
    t, pw, angle = _stream([ramp, ramp])
    second = t > t[np.flatnonzero(pw > 0)[-1]] - 1.0
    keep = ~(second & (t < t[-1] - 3.0))  # the angle stream stops during the second ramp
    trials = find_trials(t, pw, t[keep], angle[keep])
    assert [tr.status for tr in trials] == ['ok', 'no_angle']


def test_electrode_off_trial_is_flagged_and_left_out_of_the_fit():
    model = WienerModel.paper('S1')
    ramp = ramp_profile(350.0, 5.0)

    def angle(pw, i):
        y = model.simulate(np.repeat(pw[::2], 2)[:pw.size]) if i != 1 else np.zeros(pw.size)
        return y + np.random.default_rng(i).normal(0.0, 0.3, pw.size)
    t, pw, ang = _stream([ramp] * 4, angle_fn=angle)
    trials = find_trials(t, pw, t, ang)
    assert [tr.electrode_off for tr in trials] == [False, True, False, False]
    report = identify(trials, seed=0, structures=('wiener1',))
    assert 'trial02' not in report.trials
    assert report.excluded == (('trial02', 'electrode_off'),)


def test_identify_needs_two_usable_trials(paper_trials):
    with pytest.raises(IdentificationError, match='need at least 2'):
        identify(paper_trials[:1], structures=('wiener1',))


@pytest.fixture(scope='module')
def report(paper_trials):
    return identify(paper_trials, seed=1, structures=('wiener1', 'wiener1_delay'))


def test_report_scores_every_validation_trial_and_keeps_the_best_iteration(report):
    result = report.structure('wiener1')
    assert len(result.iterations) == 3
    for it in result.iterations:
        assert len(it.validation_trials) == 1 and len(it.identification_trials) == 5
        assert all(90.0 < p <= 100.0 for p in it.best_fit_percent)
    assert result.best.mean_percent == max(it.mean_percent for it in result.iterations)
    assert report.kept in ('wiener1', 'wiener1_delay')
    assert report.kept_model is report.kept_result.best.model


def test_report_json_holds_structures_iterations_kept_model_and_table_1(report):
    data = json.loads(json.dumps(report.to_json()))
    it = data['structures']['wiener1']['iterations'][0]
    assert set(it) >= {'validation', 'identification_trials', 'mean_percent', 'sd_percent'}
    assert it['validation'][0]['trial'].startswith('trial')
    assert data['kept']['parameters']['model.structure'] == data['kept']['structure']
    table_1 = {'max_flexion_deg', 'rise_time_s', 'pw_thresh_us', 'pw_sat_us'}
    assert set(data['characteristics']['mean_sd']) == table_1
    assert data['paper_best_fit_percent'] == {'S1': 79.06, 'S2': 78.50}


def test_subject_values_take_limits_from_the_measured_ramp(report):
    values = subject_values(report, 'S9')
    summary = report.summary_dict
    assert values['subject.id'] == 'S9'
    assert values['stimulation.pw_max_us'] == pytest.approx(min(350.0, summary['pw_sat_us'][0]))
    assert values['safety.angle_max_deg'] == pytest.approx(
        min(90.0, summary['max_flexion_deg'][0] + 5.0))
    assert WienerModel.from_subject(values) == report.kept_model
    text = subject_yaml_text(values, subject_report(report))
    assert text.startswith('/**:\n  ros__parameters:')


def _result(name: str, percent: float) -> StructureResult:
    iteration = IterationResult(1, ('a',), ('b',), (percent,), 0.1, model=None)
    return StructureResult(name, (iteration,))


def test_selection_keeps_a_richer_structure_only_if_clearly_better():
    close = [_result('wiener1', 90.0), _result('hammerstein_wiener', 90.3), _result('narx', 99.0)]
    assert _select(close, None) == 'wiener1'
    better = [_result('wiener1', 90.0), _result('hammerstein_wiener', 91.0)]
    assert _select(better, None) == 'hammerstein_wiener'
    assert _select(better, 'wiener1') == 'wiener1'
    with pytest.raises(IdentificationError, match='no controller-usable'):
        _select([_result('narx', 99.0)], None)
