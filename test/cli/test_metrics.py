# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""``wrist-fes metrics BAG``: trials found from the reference, Table 4 style summary."""

import json

import numpy as np
import pytest

from wrist_fes.cli import main as cli
from wrist_fes.control.pid import PidGains
from wrist_fes.control.plants import simulate_step
from wrist_fes.control.tracking import SS_NOTE
from wrist_fes.control.wiener_pid import WienerPid, WienerPidConfig
from wrist_fes.model.wiener import WienerModel
from wrist_fes.storage import bag_format, bag_messages, bag_writer

S1 = WienerModel.paper('S1')
T0_NS = 1_700_000_000 * 10 ** 9


def _runs():
    config = WienerPidConfig(gains=PidGains(kp=0.3, ki=0.1), pw_max_us=277.0,
                             angle_max_deg=70.0)
    return [simulate_step(S1, WienerPid(config, S1), ref, duration_s=10.0)
            for ref in (30.0, 50.0, 30.0)]


@pytest.fixture(scope='module')
def tracking_bag(tmp_path_factory):
    """Write three 10 s closed-loop trials (30, 50, 30 deg) with 3 s rests between."""
    path = tmp_path_factory.mktemp('bags') / 'tracking'
    writer = bag_writer.BagWriter(path)
    writer.add_topic('wrist/reference', bag_format.FLOAT64)
    writer.add_topic('wrist/angle', bag_format.FLOAT64, reliable=False)
    start_s = 0.0
    for run in _runs():
        ns = T0_NS + int(start_s * 1e9)
        writer.write('wrist/reference', ns, bag_messages.float64(run.reference_deg))
        for t, y in zip(run.t_s, run.angle_deg):
            writer.write('wrist/angle', ns + int(round(t * 1e9)) + 1, bag_messages.float64(y))
        rest_ns = ns + int(10.5e9)
        writer.write('wrist/reference', rest_ns, bag_messages.float64(0.0))
        start_s += 13.0
    writer.close()
    return path


def test_metrics_json_matches_the_simulated_trials(tracking_bag, capsys):
    assert cli.main(['metrics', str(tracking_bag), '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    assert report['note'] == SS_NOTE
    trials = report['trials']
    assert [t['reference_deg'] for t in trials] == [30.0, 50.0, 30.0]
    for trial, run in zip(trials, _runs()):
        expected = run.metrics()
        assert trial['settling_time_s'] == pytest.approx(expected.settling_time_s, abs=0.02)
        assert trial['overshoot_pct'] == pytest.approx(expected.overshoot_pct, abs=0.05)
        assert trial['complete'] is True
    by_ref = {s['reference_deg']: s for s in report['by_reference']}
    assert by_ref[30.0]['n'] == 2 and by_ref[50.0]['n'] == 1
    rises = [t['rise_time_s'] for t in trials if t['reference_deg'] == 30.0]
    assert by_ref[30.0]['mean']['rise_time_s'] == pytest.approx(np.mean(rises))


def test_metrics_text_has_trials_summary_and_the_rmse_window(tracking_bag, capsys):
    assert cli.main(['metrics', str(tracking_bag)]) == 0
    out = capsys.readouterr().out
    assert out.count(SS_NOTE) == 2
    assert '| 30 | 2 |' in out and '| 50 | 1 |' in out


def test_metrics_names_missing_topics(tmp_path, capsys):
    path = tmp_path / 'empty'
    writer = bag_writer.BagWriter(path)
    writer.add_topic('wrist/angle', bag_format.FLOAT64)
    writer.write('wrist/angle', T0_NS, bag_messages.float64(1.0))
    writer.close()
    assert cli.main(['metrics', str(path)]) == 2
    assert 'wrist/reference' in capsys.readouterr().err


@pytest.fixture(scope='module')
def profile_bag(tmp_path_factory):
    """Write a played repeated task (3 repetitions, 1 s rests), the angle 0.1 s late."""
    from wrist_fes.control.player import ProfilePlayer
    from wrist_fes.control.profiles import check_profile, MinimumJerk, Move, Repeat
    from wrist_fes.nodes.reference_profile import PROGRESS_FIELDS
    checked = check_profile(Repeat(MinimumJerk(0.0, (Move(30.0, 1.0, 0.5),
                                                     Move(0.0, 1.0, 0.5))), 3, 1.0), 60.0)
    path = tmp_path_factory.mktemp('bags') / 'profile'
    writer = bag_writer.BagWriter(path)
    writer.add_topic('wrist/reference', bag_format.FLOAT64)
    writer.add_topic('wrist/angle', bag_format.FLOAT64, reliable=False)
    writer.add_topic('reference_profile/progress', bag_format.FLOAT64_ARRAY)
    writer.add_topic('reference_profile/profile', bag_format.STRING)
    info = {'profile': checked.profile.to_dict(), 'key': checked.profile.key(), 'sections': [
        {'label': s.label} for s in checked.sections]}
    writer.write('reference_profile/profile', T0_NS, bag_messages.string(json.dumps(info)))
    player = ProfilePlayer()
    player.load(checked)
    player.start(1.0)
    k = 0
    while True:
        t = 1.0 + k * 0.02
        tick = player.tick(t)
        if not tick.publish:
            break
        ns = T0_NS + int(round(t * 1e9))
        writer.write('wrist/reference', ns, bag_messages.float64(tick.reference_deg))
        late = checked.value(max(0.0, tick.elapsed_s - 0.1))
        writer.write('wrist/angle', ns + 1, bag_messages.float64(late))
        if k % 5 == 0:
            writer.write('reference_profile/progress', ns + 2, bag_messages.labelled_array(
                PROGRESS_FIELDS, (tick.state.value, tick.elapsed_s, checked.duration_s,
                                  tick.section, tick.repetition, 3, tick.reference_deg)))
        k += 1
    writer.close()
    return path


def test_metrics_of_a_played_profile_per_repetition(profile_bag, capsys):
    assert cli.main(['metrics', str(profile_bag), '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    rows = report['trajectories']
    labels = [r['label'] for r in rows]
    assert labels == ['repeat 1: repetition 1', 'repeat 1: rest 1', 'repeat 1: repetition 2',
                      'repeat 1: rest 2', 'repeat 1: repetition 3', 'repeat 1: rest 3']
    assert all(r['lag_s'] is None for r in rows if 'rest' in r['label'])  # 0 deg: no lag
    for row in (r for r in rows if 'repetition' in r['label']):
        assert row['lag_s'] == pytest.approx(0.1, abs=0.02)
        assert 0.5 < row['rmse_deg'] < 5.0 and row['rmse_without_lag_deg'] < 0.3
    assert report['trials'] == []  # the profile's moves are not step trials
    assert cli.main(['metrics', str(profile_bag)]) == 0
    assert '| repeat 1: repetition 2 |' in capsys.readouterr().out
