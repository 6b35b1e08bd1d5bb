# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The subject file: schema validation names the key and range; the writer round-trips."""

import pytest

from wrist_fes.errors import ConfigError
from wrist_fes.storage import subject as s

import yaml


def _write(tmp_path, values, report=None):
    return s.write_subject(tmp_path / 'S.yaml', values, report, header='test')


def test_written_file_is_ros_parameter_format_and_round_trips(tmp_path):
    values = s.paper_subject('S1')
    path = _write(tmp_path, values, {'best_fit_pct': [90.5], 'kept': 'wiener1'})
    tree = yaml.safe_load(path.read_text())
    assert list(tree) == ['/**'] and 'ros__parameters' in tree['/**']
    loaded = s.load_subject(path)
    assert loaded.values == s.validate(values)
    assert loaded.report == {'best_fit_pct': [90.5], 'kept': 'wiener1'}
    assert '# us; pulse-width ceiling' in path.read_text()


@pytest.mark.parametrize('key,value,needle', [
    ('stimulation.pw_max_us', 600.0,
     'stimulation.pw_max_us=600.0 is out of range: allowed 1 to 350 us'),
    ('control.kp', -1.0, 'control.kp=-1.0 is out of range'),
    ('safety.angle_max_deg', 120.0, 'safety.angle_max_deg=120.0 is out of range: allowed 5 to 90'),
    ('control.ki', 'fast', 'control.ki must be a number, allowed 0 to 10000'),
    ('model.delay_samples', 2.5, 'model.delay_samples must be an integer'),
    ('model.structure', 'neural', "model.structure='neural' is not allowed: one of wiener1"),
])
def test_bad_values_are_refused_naming_key_and_range(tmp_path, key, value, needle):
    path = _write(tmp_path, s.paper_subject('S1'))
    text = path.read_text()
    leaf = key.split('.')[1]
    lines = [(f'      {leaf}: {value!r}'.replace("'", '') if isinstance(value, str) else
              f'      {leaf}: {value}') if ln.startswith(f'      {leaf}:') else ln
             for ln in text.splitlines()]
    path.write_text('\n'.join(lines) + '\n')
    with pytest.raises(ConfigError) as err:
        s.load_subject(path)
    assert needle in str(err.value)
    assert str(path) in str(err.value)


def test_missing_and_unknown_keys_are_named(tmp_path):
    path = _write(tmp_path, s.paper_subject('S2'))
    text = path.read_text()
    path.write_text('\n'.join(ln for ln in text.splitlines() if 'sigmoid_b:' not in ln))
    with pytest.raises(ConfigError, match='required key model.sigmoid_b is missing'):
        s.load_subject(path)
    path.write_text(text.replace('      kd:', '      kdd:'))
    with pytest.raises(ConfigError, match='unknown key control.kdd'):
        s.load_subject(path)


def test_not_ros_format_and_unreadable_files_are_refused(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('model: {a: 1}\nother: 2\n')
    with pytest.raises(ConfigError, match='one top-level node key'):
        s.load_subject(bad)
    bad.write_text('/**:\n  params: {}\n')
    with pytest.raises(ConfigError, match='ros__parameters'):
        s.load_subject(bad)
    bad.write_text('/**: [unclosed\n')
    with pytest.raises(ConfigError, match='not valid YAML'):
        s.load_subject(bad)
    with pytest.raises(ConfigError, match='cannot read'):
        s.load_subject(tmp_path / 'missing.yaml')


@pytest.mark.parametrize('key', s.STIMULATION)
def test_every_stimulation_setting_must_be_in_the_file(key):
    # The current in a person's arm comes from that person's file, never from a default.
    values = {k: v for k, v in s.paper_subject('S1').items() if k != key}
    with pytest.raises(ConfigError, match=f'required key {key} is missing'):
        s.validate(values)


def test_optional_keys_get_defaults_and_writer_validates_first(tmp_path):
    values = {k: v for k, v in s.paper_subject('S1').items() if k != 'control.slew_us_per_s'}
    checked = s.validate(values)
    assert checked['control.slew_us_per_s'] == 0.0
    with pytest.raises(ConfigError, match='pw_max_us'):
        _write(tmp_path, {**values, 'stimulation.pw_max_us': 351.0})


@pytest.mark.parametrize('changes, needle', [
    ({'control.feedforward': False, 'control.offset_us': 277.0},
     'control.offset_us=277.0 is out of range: allowed 0 up to below stimulation.pw_max_us'),
    ({'control.feedforward': True, 'control.offset_us': 100.0},
     'control.offset_us=100.0 needs control.feedforward false'),
    ({'control.feedforward': False, 'control.offset_us': 351.0},
     'control.offset_us=351.0 is out of range: allowed 0 to 350 us'),
])
def test_dead_zone_offset_is_checked_against_pw_max_and_feedforward(changes, needle):
    with pytest.raises(ConfigError, match=needle):
        s.validate({**s.paper_subject('S1'), **changes})
    assert s.validate({**s.paper_subject('S1'), 'control.feedforward': False,
                       'control.offset_us': 120.0})['control.offset_us'] == 120.0


def test_angle_limit_far_above_model_ceiling_is_refused():
    values = {**s.paper_subject('S1'), 'model.sigmoid_a_deg': 30.0, 'safety.angle_max_deg': 70.0}
    with pytest.raises(ConfigError, match='far above the model ceiling'):
        s.validate(values)


def test_shipped_config_files_are_valid():
    from pathlib import Path
    files = sorted((Path(__file__).resolve().parents[2] / 'config').glob('*.yaml'))
    assert files
    for path in files:
        assert s.load_subject(path).values['stimulation.pw_max_us'] <= 350.0
