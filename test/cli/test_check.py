# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
``wrist-fes check``: the tuning check on a person, through the real processes.

The virtual device, ``stim_bridge`` and ``angle_filter`` run as the person's graph;
``wrist-fes check`` starts ``wiener_pid`` in check mode itself, makes the steps, and
writes the verified gains. Before the check ``wiener_pid`` refuses the file; after
it, the same file starts.
"""

import pytest

from wrist_fes.cli.check import write_check
from wrist_fes.control.check import CheckSettings, judge_step, TuningCheck
from wrist_fes.control.pid import PidGains
from wrist_fes.control.verification import fingerprint, verification_problem
from wrist_fes.storage.subject import load_subject, paper_subject, write_subject

PLAIN = {**paper_subject('S1'), 'control.mode': 'plain', 'control.feedforward': False,
         'control.kp': 0.5, 'control.ki': 2.0, 'control.offset_us': 100.0}


def _passing_step(reference=20.0):
    t = [0.02 * k for k in range(1, 301)]
    y = [reference * (1.0 - 2.718281828 ** (-tk / 0.2)) for tk in t]
    return judge_step(t, y, reference, 0.0)


def test_a_verified_check_writes_gains_fingerprint_and_report(tmp_path):
    path = write_subject(tmp_path / 'S1.yaml', PLAIN)
    check = TuningCheck(PidGains(1.0, 4.0, 0.0, 20.0), CheckSettings(detune_factor=0.5))
    check.record([judge_step([0.02 * k for k in range(1, 301)], [25.0] * 300, 20.0, 0.0)])
    check.record([_passing_step(), _passing_step()])
    write_check(path, check)
    subject = load_subject(path)
    assert (subject['control.kp'], subject['control.ki']) == (0.5, 2.0)
    assert subject['control.verified'] == fingerprint(subject.values)
    assert verification_problem(subject.values) == ''
    assert subject.check['result'] == 'verified' and subject.check['rounds'] == 2
    assert subject.check['gain_factor'] == 0.5


def test_a_failed_check_writes_the_report_only(tmp_path):
    path = write_subject(tmp_path / 'S1.yaml', PLAIN)
    check = TuningCheck(PidGains(1.0, 4.0), CheckSettings(max_rounds=1))
    check.record([judge_step([0.02 * k for k in range(1, 301)], [25.0] * 300, 20.0, 0.0)])
    write_check(path, check)
    subject = load_subject(path)
    assert subject['control.kp'] == 0.5 and subject['control.verified'] == 'none'  # untouched
    assert subject.check['result'] == 'failed' and 'overshoot' in subject.check['summary']


@pytest.mark.ros
def test_check_on_the_virtual_person_verifies_and_then_wiener_pid_starts(procs, tmp_path):
    path = write_subject(tmp_path / 'S1.yaml', PLAIN)
    refused = procs.start('refused', ['wiener_pid', '--ros-args', '--params-file', str(path)])
    assert refused.wait_exit(30) == 2 and 'closed-loop control refused' in refused.output()
    link, events = tmp_path / 'tty', tmp_path / 'events.jsonl'
    procs.start('vdev', ['wrist-fes', 'virtual-device', '--link', str(link), '--events',
                         str(events), '--seed', '4']).wait_for('virtual device ready')
    bridge = procs.start('bridge', ['stim_bridge', '--ros-args', '--params-file', str(path),
                                    '-p', f'port:={link}'])
    bridge.wait_for('configure: ok', 30)
    procs.start('filter', ['angle_filter', '--ros-args', '-p', 'calibration_s:=0.5']) \
        .wait_for('publishing wrist/angle', 30)
    check = procs.start('check', ['wrist-fes', 'check', str(path), '--steps', '1',
                                  '--logs', str(tmp_path / 'check')])
    assert check.wait_exit(240) == 0, check.output()[-3000:]
    out = check.output()
    assert 'tuning check round 1' in out and 'tuning check: verified' in out
    subject = load_subject(path)
    assert subject.check['result'] == 'verified'
    assert verification_problem(subject.values) == ''
    assert 'wiener_pid' in (tmp_path / 'check' / 'wiener_pid_check1.log').read_text()
    started = procs.start('controller', ['wiener_pid', '--ros-args', '--params-file',
                                         str(path)])
    started.wait_for('0 us until armed and a reference', 30)
    assert started.popen.poll() is None
