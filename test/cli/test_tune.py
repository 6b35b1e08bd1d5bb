# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""``wrist-fes tune``: in-place rewrite that keeps comments and other keys."""

from dataclasses import replace
import json

import pytest

from wrist_fes.cli import main as cli
from wrist_fes.cli.tune import gains_of, plants_for, rewrite_control, rewrite_gains
from wrist_fes.control.pid import PidGains
from wrist_fes.control.plants import NOMINAL
from wrist_fes.control.tracking import SS_NOTE
from wrist_fes.errors import ConfigError, TuningError
from wrist_fes.model.wiener import WienerModel
from wrist_fes.storage.subject import load_subject, paper_subject, Subject, write_subject

CONTROL_LINES = ('kp:', 'ki:', 'kd:', 'n:', 'mode:', 'feedforward:', 'offset_us:')
FAST = ['--nominal', '--evaluations', '12']


@pytest.fixture
def subject_file(tmp_path):
    path = write_subject(tmp_path / 'S1.yaml', paper_subject('S1'),
                         report={'best_fit_percent': 79.06, 'trials': [1, 2, 3]},
                         header='subject S1 (paper Table 2)\nkept: this header comment')
    text = path.read_text().replace('    control:\n',
                                    '    # a hand-written comment above control\n    control:\n')
    path.write_text(text)
    return path


def _is_control_line(line):
    return line.strip().startswith(CONTROL_LINES)


def test_in_place_write_keeps_comments_and_unrelated_keys(subject_file, capsys):
    before = subject_file.read_text()
    assert cli.main(['tune', str(subject_file), *FAST, '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    after = subject_file.read_text()
    old_lines, new_lines = before.splitlines(), after.splitlines()
    assert len(old_lines) == len(new_lines)
    changed = [(o, n) for o, n in zip(old_lines, new_lines) if o != n]
    assert changed, 'the gains were not rewritten'
    for old, new in changed:
        assert _is_control_line(old), f'an unrelated line changed: {old!r} -> {new!r}'
        assert old.split('#', 1)[1] == new.split('#', 1)[1]  # the unit comment stays
    assert '# a hand-written comment above control' in after
    assert '# kept: this header comment' in after
    subject = load_subject(subject_file)
    assert subject.report['best_fit_percent'] == 79.06
    assert gains_of(subject) == PidGains(**report['after']['gains'])
    assert subject['control.mode'] == report['mode']
    assert subject['control.feedforward'] == report['feedforward']
    assert subject['control.offset_us'] == report['offset_us']
    assert report['written'] is True and report['note'] == SS_NOTE
    costs = [c['cost'] for c in report['candidates']]
    assert len(costs) == 3 and report['cost'] == min(costs)  # auto keeps the lowest cost


def test_text_report_shows_before_after_and_the_rmse_window(subject_file, capsys):
    assert cli.main(['tune', str(subject_file), *FAST]) == 0
    out = capsys.readouterr().out
    assert 'before: kp 0.5, ki 5, kd 0, n 20' in out
    assert '(chosen)' in out and '| after |' in out and SS_NOTE in out
    assert 'time-optimal settling bound' in out


def test_dry_run_does_not_write(subject_file, capsys):
    before = subject_file.read_text()
    assert cli.main(['tune', str(subject_file), *FAST, '--dry-run']) == 0
    assert subject_file.read_text() == before
    assert 'nothing written' in capsys.readouterr().out


@pytest.mark.parametrize('mode,feedforward', [('plain', False), ('wiener', True)])
def test_single_law_modes_write_that_law(subject_file, capsys, mode, feedforward):
    assert cli.main(['tune', str(subject_file), *FAST, '--mode', mode, '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    assert [c['mode'] for c in report['candidates']] == [mode]
    subject = load_subject(subject_file)
    assert (subject['control.mode'], subject['control.feedforward']) == (mode, feedforward)


def test_bad_subject_is_refused_naming_the_key(tmp_path, capsys):
    values = dict(paper_subject('S1'))
    path = write_subject(tmp_path / 'bad.yaml', values)
    path.write_text(path.read_text().replace('pw_max_us: 277.0', 'pw_max_us: 600.0'))
    assert cli.main(['tune', str(path), *FAST]) == 2
    assert 'stimulation.pw_max_us' in capsys.readouterr().err


def test_rewrite_refuses_a_file_without_control(tmp_path):
    path = tmp_path / 'odd.yaml'
    path.write_text('/**:\n  ros__parameters:\n    subject:\n      id: x\n')
    with pytest.raises(ConfigError, match='control'):
        rewrite_gains(path, PidGains(kp=1.0))
    assert path.read_text().endswith('id: x\n')  # untouched


def test_rewrite_keeps_tiny_gains_as_numbers(subject_file):
    gains = PidGains(kp=1e-05, ki=2.5e-06, kd=0.0, n=1000.0)
    rewrite_gains(subject_file, gains)
    assert gains_of(load_subject(subject_file)) == gains


def test_laws_without_feedforward_tune_the_offset_unless_told_not_to(subject_file, capsys):
    assert cli.main(['tune', str(subject_file), *FAST, '--mode', 'plain', '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    offset = report['candidates'][0]['offset_us']
    assert 0.0 <= offset <= load_subject(subject_file)['stimulation.pw_max_us']
    assert load_subject(subject_file)['control.offset_us'] == offset
    assert cli.main(['tune', str(subject_file), *FAST, '--mode', 'plain', '--no-offset',
                     '--json']) == 0
    assert json.loads(capsys.readouterr().out)['candidates'][0]['offset_us'] == 0.0
    assert load_subject(subject_file)['control.offset_us'] == 0.0


def test_rewrite_adds_the_offset_to_a_file_written_before_it_existed(subject_file):
    text = ''.join(line for line in subject_file.read_text().splitlines(keepends=True)
                   if 'offset_us:' not in line)
    subject_file.write_text(text)
    assert load_subject(subject_file)['control.offset_us'] == 0.0  # the default
    rewrite_control(subject_file, PidGains(kp=1.0), 'plain', False, 110.5)
    subject = load_subject(subject_file)
    assert subject['control.offset_us'] == 110.5 and subject['control.mode'] == 'plain'


def test_default_plants_report_the_constraints_and_the_binding_one(subject_file, capsys):
    assert cli.main(['tune', str(subject_file), '--evaluations', '12', '--mode', 'plain',
                     '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    assert report['nominal']['label'] == 'muscle'
    assert report['setpoint_weight'] == 0.0  # no proportional kick (bench_robust)
    assert load_subject(subject_file)['control.setpoint_weight'] == 0.0
    assert {v['label'] for v in report['uncertainty']} >= {'prior slow', 'prior fast'}
    check = report['check']
    assert check['ok'] and report['status'] in ('met', 'detuned')
    assert [c['name'] for c in check['constraints']] == ['overshoot', 'gain margin',
                                                         'phase margin', 'delay margin']
    assert check['binding'].split()[0] in ('overshoot', 'gain', 'phase', 'delay')


def test_identified_dynamics_become_the_nominal_plant():
    values = {**paper_subject('S1'), 'dynamics.delay_s': 0.085,
              'dynamics.activation_tau_s': 0.2, 'dynamics.natural_frequency_rad_s': 7.0,
              'dynamics.damping_ratio': 0.5, 'dynamics.gain': 1.0}
    model = WienerModel.paper('S1')
    plants = plants_for(Subject(values=values), model)
    assert plants.nominal.label == 'identified dynamics'
    assert plants.cost[0] == plants.nominal and len(plants.uncertainty) == 4
    ramp_only = plants_for(Subject(values=paper_subject('S1')), model)
    assert ramp_only.nominal.label == 'muscle' and len(ramp_only.uncertainty) == 5
    assert plants_for(Subject(values=values), model, nominal_only=True).cost == NOMINAL


def _no_design(monkeypatch):
    from wrist_fes.cli import tune as tune_cli
    real = tune_cli.tune

    def failing(*args, **kwargs):
        result = real(*args, **kwargs)
        fallback = replace(result, gains=PidGains(0.0, 0.01, 0.0, 20.0), status='fallback',
                           offset_us=0.0, feedforward=False)
        raise TuningError('no plain design met the constraints: phase margin 30 deg < 45 '
                          'deg (prior slow at 50 deg)', fallback)
    monkeypatch.setattr(tune_cli, 'tune', failing)


def test_no_design_is_an_error_that_writes_nothing(subject_file, capsys, monkeypatch):
    _no_design(monkeypatch)
    before = subject_file.read_text()
    assert cli.main(['tune', str(subject_file), *FAST, '--mode', 'plain']) == 3
    err = capsys.readouterr().err
    assert 'phase margin 30 deg < 45 deg' in err and 'nothing written' in err
    assert subject_file.read_text() == before


def test_fallback_flag_writes_the_conservative_design(subject_file, capsys, monkeypatch):
    _no_design(monkeypatch)
    assert cli.main(['tune', str(subject_file), *FAST, '--mode', 'plain', '--fallback',
                     '--json']) == 0
    captured = capsys.readouterr()
    assert 'conservative integral-only fallback' in captured.err
    assert json.loads(captured.out)['status'] == 'fallback'
    assert gains_of(load_subject(subject_file)) == PidGains(0.0, 0.01, 0.0, 20.0)


def test_a_new_tuning_resets_the_verification(subject_file):
    text = subject_file.read_text().replace('verified: none', 'verified: 0123456789abcdef')
    subject_file.write_text(text + '    check:\n      rounds: 1\n')
    assert load_subject(subject_file).check == {'rounds': 1}
    rewrite_gains(subject_file, PidGains(kp=1.0))
    subject = load_subject(subject_file)
    assert subject['control.verified'] == 'none' and subject.check == {}


def test_default_references_follow_the_identified_range(tmp_path, capsys):
    values = {**paper_subject('S1'), 'model.sigmoid_a_deg': 45.0, 'safety.angle_max_deg': 50.0}
    path = write_subject(tmp_path / 'low.yaml', values)
    assert cli.main(['tune', str(path), *FAST, '--mode', 'plain', '--dry-run', '--json']) == 0
    report = json.loads(capsys.readouterr().out)
    assert report['references_source'] == 'range'
    assert report['references'] == [pytest.approx(0.4 * 44.7, abs=0.3),
                                    pytest.approx(0.6 * 44.7, abs=0.3)]
    assert '40 % and 60 % of the identified range' in report['references_text']
    assert [m['reference_deg'] for m in report['after']['predicted']] == report['references']
    assert cli.main(['tune', str(path), *FAST, '--mode', 'plain', '--dry-run', '--json',
                     '--references', '10,20']) == 0
    given = json.loads(capsys.readouterr().out)
    assert given['references'] == [10.0, 20.0] and given['references_source'] == 'argument'
