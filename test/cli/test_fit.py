# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Tests of ``wrist-fes fit`` (wrist_fes.cli.fit): bags in, report and subject file out."""

import json
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest
from rosbags.rosbag2 import StoragePlugin, Writer

from wrist_fes.errors import BagError
from wrist_fes.identification.pipeline import fit_bags, load_trials
from wrist_fes.identification.ramp import ramp_profile
from wrist_fes.model.wiener import WienerModel
from wrist_fes.storage import bag_format, bag_messages, bag_writer
from wrist_fes.storage.subject import load_subject

T0_NS = 1_700_000_000_000_000_000
N_TRIALS = 4


def _session(rest_s: float = 3.0):
    """Return 100 Hz (t_s, pw_us, angle_deg) of N_TRIALS fast ramps on the paper's S1 model."""
    model = WienerModel.paper('S1')
    pulses = np.concatenate([np.zeros(int(rest_s * 50))]
                            + [np.concatenate([ramp_profile(350.0, 5.0),
                                               np.zeros(int(rest_s * 50))])
                               for _ in range(N_TRIALS)])
    angle = model.simulate(pulses) + 1.0 + np.random.default_rng(0).normal(0, 0.3, pulses.size)
    pw_100 = np.repeat(pulses, 2)
    angle_100 = np.repeat(angle, 2)
    return np.arange(pw_100.size) * 0.01, pw_100, angle_100


def _write_mcap(path: Path, with_angle: bool = True) -> Path:
    t, pw, angle = _session()
    with bag_writer.BagWriter(path) as writer:
        writer.add_topic('stim/applied_pulse_width', bag_format.FLOAT64)
        writer.add_topic('stim/pulse_width', bag_format.FLOAT64)
        if with_angle:
            writer.add_topic('wrist/angle', bag_format.FLOAT64)
        for i, (ti, p, a) in enumerate(zip(t, pw, angle)):
            t_ns = T0_NS + int(round(ti * 1e9))
            writer.write('stim/applied_pulse_width', t_ns, bag_messages.float64(float(p)))
            if i % 2 == 0:
                writer.write('stim/pulse_width', t_ns - 2_000_000, bag_messages.float64(float(p)))
            if with_angle:
                writer.write('wrist/angle', t_ns + 3_000_000, bag_messages.float64(float(a)))
    return path


def _write_sqlite3(path: Path) -> Path:
    """Write a bag like ``ros2 bag record -s sqlite3``: commanded pulse width and angle."""
    t, pw, angle = _session()
    with Writer(path, version=8, storage_plugin=StoragePlugin.SQLITE3) as writer:
        pw_conn = writer.add_connection('/stim/pulse_width', bag_format.FLOAT64,
                                        typestore=bag_format.TYPESTORE)
        angle_conn = writer.add_connection('/wrist/angle', bag_format.FLOAT64,
                                           typestore=bag_format.TYPESTORE)
        for i, (ti, p, a) in enumerate(zip(t, pw, angle)):
            t_ns = T0_NS + int(round(ti * 1e9))
            if i % 2 == 0:
                writer.write(pw_conn, t_ns, bag_messages.serialize(bag_messages.float64(float(p))))
            writer.write(angle_conn, t_ns + 1_000_000,
                         bag_messages.serialize(bag_messages.float64(float(a))))
    return path


def _wrist_fes(*args: str) -> subprocess.CompletedProcess:
    code = 'import sys; from wrist_fes.cli.main import main; sys.exit(main(sys.argv[1:]))'
    return subprocess.run([sys.executable, '-c', code, *args], capture_output=True, text=True,
                          timeout=120)


def test_fit_command_prints_json_and_writes_the_subject_file(tmp_path):
    bag = _write_mcap(tmp_path / 'session')
    out = tmp_path / 'S7.yaml'
    result = _wrist_fes('fit', str(bag), '-o', str(out), '--json', '--subject-id', 'S7',
                        '--figures', str(tmp_path / 'figs'))
    assert result.returncode == 0, result.stderr
    report = json.loads(result.stdout)
    assert report['trials'] == [f'trial{i + 1:02d}' for i in range(N_TRIALS)]
    assert set(report['structures']) == {'wiener1', 'wiener1_delay', 'wiener2_delay',
                                         'hammerstein_wiener', 'narx'}
    for structure in report['structures'].values():
        assert len(structure['iterations']) == 3
        assert all(v['trial'] in report['trials']
                   for it in structure['iterations'] for v in it['validation'])
    kept = report['kept']
    assert kept['held_out_mean_percent'] > 90.0
    subject = load_subject(out)
    assert subject['subject.id'] == 'S7'
    assert subject['model.structure'] == kept['structure']
    a_deg = kept['parameters']['model.sigmoid_a_deg']
    assert subject['model.sigmoid_a_deg'] == pytest.approx(a_deg)
    assert subject.report['structure'] == kept['structure']
    assert subject['stimulation.pw_max_us'] <= 350.0
    assert '# deg; flexion above this stops stimulation' in out.read_text()
    assert (tmp_path / 'figs' / 'static_curve.png').is_file()
    assert report['dynamics'] == {'skipped': 'the session has no excitation trials'}
    assert 'dynamics.delay_s' not in subject.values


def test_fit_command_fits_the_excitation_block_of_a_session(tmp_path):
    from wrist_fes.identification.session import SessionConfig
    from wrist_fes.sim.offline_session import record_session
    config = SessionConfig(trials=3, rest_s=2.0, excitation_trials=2, excitation_s=4.0)
    bag = record_session('F05', 0, config, tmp_path / 'bag').bag
    out = tmp_path / 'F05.yaml'
    result = _wrist_fes('fit', str(bag), '-o', str(out), '--structures', 'wiener1')
    assert result.returncode == 0, result.stderr
    assert 'dynamics (excitation block): delay ' in result.stdout
    subject = load_subject(out)
    assert 0.0 < subject['dynamics.delay_s'] < 0.15  # F05: 90 ms electromechanical delay
    assert 5.0 < subject['dynamics.natural_frequency_rad_s'] < 13.0  # F05: 9 rad/s


def test_fit_command_names_the_missing_angle_topic(tmp_path):
    bag = _write_mcap(tmp_path / 'no_angle', with_angle=False)
    result = _wrist_fes('fit', str(bag), '--json')
    assert result.returncode != 0
    assert 'wrist/angle' in result.stderr
    assert result.stdout == ''


def test_sqlite3_bag_with_the_commanded_pulse_width_is_read(tmp_path):
    bag = _write_sqlite3(tmp_path / 'recorded')
    trials, topic = load_trials([bag])
    assert topic == 'stim/pulse_width'
    assert len(trials) == N_TRIALS and all(t.usable for t in trials)
    report = fit_bags([bag], structures=('wiener1',)).report
    assert report.kept == 'wiener1'


def test_an_explicit_pulse_width_topic_must_exist(tmp_path):
    bag = _write_sqlite3(tmp_path / 'recorded')
    with pytest.raises(BagError, match='stim/applied_pulse_width'):
        load_trials([bag], pw_topic='stim/applied_pulse_width')
