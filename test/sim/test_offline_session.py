# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The session offline on a virtual subject, and the pipeline on its bag.

One short session (3 ramps, 2 excitation trials) on the virtual S1, through the same
session object the node runs, written with the node's bag writer and fitted with the
node's pipeline: ramps and excitation trials are told apart, the dynamics keys land
in the subject file and the fit report.
"""

import json

import pytest

from wrist_fes.identification import pipeline
from wrist_fes.identification.session import Outcome, SessionConfig
from wrist_fes.model.dynamics import LimbDynamics
from wrist_fes.sim.offline_session import record_session
from wrist_fes.storage import bag_reader
from wrist_fes.storage.subject import DYNAMICS_KEYS, load_subject

SHORT = SessionConfig(trials=3, rest_s=2.0, excitation_trials=2, excitation_s=4.0)


@pytest.fixture(scope='module')
def session_bag(tmp_path_factory):
    bag = tmp_path_factory.mktemp('offline') / 'bag'
    return record_session('S1', 0, SHORT, bag)


def test_the_offline_session_runs_ramps_then_excitation_into_one_bag(session_bag):
    assert session_bag.outcome == Outcome.DONE
    labels = [p.label for p in bag_reader.bag_parts([session_bag.bag])]
    assert labels == ['trial 1', 'trial 2', 'trial 3', 'excitation 1', 'excitation 2']
    levels = session_bag.levels
    assert 120.0 < levels.threshold_us < levels.low_us < levels.high_us < levels.saturation_us
    assert session_bag.true_angle_deg.size == session_bag.t_s.size > 0
    assert any('excitation block: 2 trial(s)' in line for line in session_bag.logs)


def test_load_session_splits_ramps_from_excitation_trials(session_bag):
    trials = pipeline.load_session([session_bag.bag])
    assert [t.name for t in trials.ramps] == ['trial01', 'trial02', 'trial03']
    assert [t.name for t in trials.excitation] == ['excitation01', 'excitation02']
    assert trials.excitation_topic == 'stim/pulse_width'
    assert trials.topic == 'stim/applied_pulse_width'
    assert all(t.pw_us.max() <= session_bag.levels.high_us + 1e-9 for t in trials.excitation)
    ramps, topic = pipeline.load_trials([session_bag.bag])
    assert [t.name for t in ramps] == ['trial01', 'trial02', 'trial03'] and topic == trials.topic


def test_fit_bags_writes_the_dynamics_keys_and_the_fit_report(session_bag, tmp_path):
    out = pipeline.fit_bags([session_bag.bag], tmp_path / 'S1.yaml', structures=('wiener1',))
    assert out.dynamics is not None and out.dynamics_note == ''
    subject = load_subject(tmp_path / 'S1.yaml')
    assert all(key in subject.values for key in DYNAMICS_KEYS)
    dynamics = LimbDynamics.from_values(subject.values)
    assert 0.02 <= dynamics.delay_s <= 0.12  # S1: 60 ms electromechanical delay
    assert dynamics.activation_tau_s > dynamics.deactivation_tau_s  # S1: 0.22 s / 0.12 s
    assert subject['dynamics.fit_percent'] > 70.0
    report = json.loads(out.fit_report_file.read_text())
    assert report['dynamics']['trials'] == ['excitation01', 'excitation02']
    assert report['dynamics']['pw_topic'] == 'stim/pulse_width'
    assert 'dynamics from 2 excitation trial(s): delay' in (tmp_path / 'S1.yaml').read_text()
    assert [t.name for t in out.trials] == ['trial01', 'trial02', 'trial03']


def test_a_session_without_excitation_gives_no_dynamics_keys(tmp_path):
    config = SessionConfig(trials=2, rest_s=2.0, excitation_trials=0)
    recording = record_session('S2', 1, config, tmp_path / 'bag')
    out = pipeline.fit_bags([recording.bag], tmp_path / 'S2.yaml', structures=('wiener1',))
    assert out.dynamics is None and out.dynamics_note == 'the session has no excitation trials'
    subject = load_subject(tmp_path / 'S2.yaml')
    assert not any(key in subject.values for key in DYNAMICS_KEYS)
    assert 'dynamics' not in (tmp_path / 'S2.yaml').read_text().split('ros__parameters')[1]
    report = json.loads(out.fit_report_file.read_text())
    assert report['dynamics'] == {'skipped': 'the session has no excitation trials'}
