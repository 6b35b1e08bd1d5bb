# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Reference profiles: values, sections, JSON round trip, validation and clamping."""

import json
import math

import numpy as np
import pytest

from wrist_fes.control.profiles import check_profile, minimum_jerk, MinimumJerk, Move
from wrist_fes.control.profiles import parse_profile, profile_from_dict, Ramp, read_csv
from wrist_fes.control.profiles import Repeat, Samples, Sequence, Sine, Step
from wrist_fes.errors import ConfigError, ProfileError


def test_step_ramp_and_sine_values():
    assert Step(30.0, 10.0).values([0.0, 5.0, 10.0]).tolist() == [30.0, 30.0, 30.0]
    ramp = Ramp(0.0, 40.0, 4.0)
    assert ramp.values([0.0, 1.0, 4.0, 9.0]).tolist() == [0.0, 10.0, 40.0, 40.0]
    sine = Sine(30.0, 12.0, 0.25, 32.0)
    assert sine.value(0.0) == pytest.approx(30.0)
    assert sine.value(1.0) == pytest.approx(42.0)  # a quarter period
    assert sine.value(3.0) == pytest.approx(18.0)
    assert Sine(30.0, 12.0, 0.25, 32.0, phase_deg=90.0).value(0.0) == pytest.approx(42.0)


def test_minimum_jerk_shape_and_holds():
    s = np.linspace(0.0, 1.0, 101)
    shape = minimum_jerk(s)
    assert shape[0] == 0.0 and shape[-1] == pytest.approx(1.0)
    assert shape[50] == pytest.approx(0.5)
    assert np.all(np.diff(shape) >= 0.0)
    # zero velocity at both ends: the first differences vanish there
    assert shape[1] - shape[0] < 1e-4 and shape[-1] - shape[-2] < 1e-4
    profile = MinimumJerk(0.0, (Move(40.0, 1.0, 0.5), Move(0.0, 1.0, 0.5)))
    assert profile.duration_s == pytest.approx(3.0)
    t = np.array([0.0, 0.5, 1.0, 1.25, 1.5, 2.0, 2.5, 3.0])
    assert profile.values(t) == pytest.approx([0.0, 20.0, 40.0, 40.0, 40.0, 20.0, 0.0, 0.0])


def test_repeat_values_and_sections():
    task = Ramp(0.0, 20.0, 2.0)
    profile = Repeat(task, 3, rest_s=1.0)
    assert profile.duration_s == pytest.approx(9.0)
    assert profile.value(1.0) == pytest.approx(10.0)
    assert profile.value(2.5) == 0.0  # rest at 0 deg
    assert profile.value(4.0) == pytest.approx(10.0)  # second repetition
    sections = profile.sections()
    reps = [s for s in sections if s.repetition is not None]
    assert [s.repetition for s in reps] == [1, 2, 3]
    assert [s.start_s for s in reps] == pytest.approx([0.0, 3.0, 6.0])
    assert {s.task_key for s in reps} == {task.key()}
    rests = [s for s in sections if s.repetition is None]
    assert [v for s in rests for v in (s.start_s, s.end_s)] == pytest.approx([2, 3, 5, 6, 8, 9])


def test_sequence_concatenates_and_prefixes_sections():
    profile = Sequence((Ramp(0.0, 30.0, 2.0), Sine(30.0, 10.0, 0.5, 4.0)))
    assert profile.duration_s == pytest.approx(6.0)
    assert profile.value(1.0) == pytest.approx(15.0)
    assert profile.value(2.5) == pytest.approx(30.0 + 10.0 * math.sin(math.pi * 0.5))
    labels = [s.label for s in profile.sections()]
    assert labels == ['part 1 ramp', 'part 2 sine']
    assert profile.sections()[1].start_s == pytest.approx(2.0)


def test_json_round_trip_of_every_kind(tmp_path):
    path = tmp_path / 'p.csv'
    path.write_text('t_s,angle_deg\n0,0\n1,10\n2,5\n')
    spec = {'kind': 'sequence', 'parts': [
        {'kind': 'step', 'angle_deg': 5.0, 'duration_s': 1.0},
        {'kind': 'ramp', 'start_deg': 5.0, 'end_deg': 10.0, 'duration_s': 1.0},
        {'kind': 'sine', 'offset_deg': 10.0, 'amplitude_deg': 2.0, 'frequency_hz': 1.0,
         'duration_s': 2.0, 'phase_deg': 0.0},
        {'kind': 'repeat', 'repetitions': 2, 'rest_s': 0.5, 'task': {
            'kind': 'minjerk', 'start_deg': 0.0, 'moves': [[20, 1.0, 0.2], [0, 1.0]]}},
        {'kind': 'csv', 'path': str(path)},
        {'kind': 'samples', 't_s': [0.0, 1.0], 'angle_deg': [0.0, 3.0]},
    ]}
    profile = parse_profile(json.dumps(spec))
    again = profile_from_dict(json.loads(json.dumps(profile.to_dict())))
    t = np.linspace(0.0, profile.duration_s, 500)
    assert np.array_equal(profile.values(t), again.values(t))
    assert profile.key() == again.key()
    assert profile.key() != Step(5.0, 2.0).key()


def test_csv_reading_with_header_comments_and_relative_path(tmp_path):
    (tmp_path / 'task.csv').write_text('# a task\ntime,angle\n0,0\n0.5,10\n1.0,0\n')
    profile = parse_profile('{"kind": "csv", "path": "task.csv"}', base=tmp_path)
    assert isinstance(profile, Samples)
    assert profile.duration_s == 1.0
    assert profile.value(0.25) == pytest.approx(5.0)


@pytest.mark.parametrize('text, message', [
    ('0,0\n1,x\n', 'row 2'),
    ('0,0\n1,5,7\n', 'row 2'),
    ('0,0\n0,5\n', 'does not increase'),
    ('1,0\n2,5\n', 'first time'),
    ('0,0\n', '2 to'),
    ('0,0\n1,nan\n', 'not finite'),
    ('0,0\n1,500\n', 'out of range'),
])
def test_bad_csv_is_refused_naming_the_row(tmp_path, text, message):
    path = tmp_path / 'bad.csv'
    path.write_text(text)
    with pytest.raises(ProfileError, match=message):
        read_csv(path)


def test_missing_csv_is_refused(tmp_path):
    with pytest.raises(ProfileError, match='cannot be read'):
        read_csv(tmp_path / 'none.csv')


@pytest.mark.parametrize('spec, message', [
    ({'kind': 'spiral'}, 'unknown: allowed'),
    ([1, 2], 'must be an object'),
    ({'kind': 'step', 'angle_deg': 30.0}, 'missing field'),
    ({'kind': 'step', 'angle_deg': 30.0, 'duration_s': 1.0, 'speed': 3}, 'unknown field'),
    ({'kind': 'step', 'angle_deg': math.nan, 'duration_s': 1.0}, 'angle_deg'),
    ({'kind': 'step', 'angle_deg': 30.0, 'duration_s': 0.0}, 'duration_s'),
    ({'kind': 'step', 'angle_deg': 30.0, 'duration_s': 7200.0}, 'duration_s'),
    ({'kind': 'step', 'angle_deg': True, 'duration_s': 1.0}, 'angle_deg'),
    ({'kind': 'sine', 'offset_deg': 30, 'amplitude_deg': 5, 'frequency_hz': 5,
      'duration_s': 10}, 'frequency_hz'),
    ({'kind': 'sine', 'offset_deg': 30, 'amplitude_deg': -5, 'frequency_hz': 0.5,
      'duration_s': 10}, 'amplitude_deg'),
    ({'kind': 'minjerk', 'moves': []}, 'at least one'),
    ({'kind': 'minjerk', 'moves': [[40, 0.01]]}, 'move_s'),
    ({'kind': 'minjerk', 'moves': ['x']}, 'must be'),
    ({'kind': 'repeat', 'task': {'kind': 'step', 'angle_deg': 1, 'duration_s': 1},
      'repetitions': 0}, 'repetitions'),
    ({'kind': 'repeat', 'task': {'kind': 'step', 'angle_deg': 1, 'duration_s': 1},
      'repetitions': 2.0}, 'repetitions'),
    ({'kind': 'repeat', 'task': {'kind': 'step', 'angle_deg': 1, 'duration_s': 1},
      'repetitions': 2, 'rest_s': -1}, 'rest_s'),
    ({'kind': 'sequence', 'parts': []}, 'at least one'),
    ({'kind': 'samples', 't_s': [0, 1], 'angle_deg': [0, 'a']}, 'numbers'),
    ({'kind': 'ramp', 'start_deg': [0], 'end_deg': 1, 'duration_s': 1}, 'start_deg'),
])
def test_bad_profiles_are_refused_with_the_field(spec, message):
    with pytest.raises(ProfileError, match=message):
        profile_from_dict(spec)


def test_profile_error_is_a_config_error_and_bad_json_is_refused():
    with pytest.raises(ConfigError, match='not JSON'):
        parse_profile('{"kind": "step", ')


def test_check_profile_clamps_with_a_warning():
    checked = check_profile(Sine(40.0, 20.0, 0.5, 4.0), angle_max_deg=50.0)
    assert checked.peak_deg == 50.0
    assert checked.values_deg.max() == 50.0 and checked.values_deg.min() >= 0.0
    assert checked.value(0.5) == 50.0  # the raw peak 60 deg is clamped
    assert checked.clamped_s > 0.0
    assert 'clamped' in checked.warning and '60.00' in checked.warning
    assert checked.t_s.size == 201  # every 20 ms sample from 0 to 4 s


def test_check_profile_negative_values_clamp_to_zero():
    checked = check_profile(Ramp(-10.0, 10.0, 2.0), angle_max_deg=60.0)
    assert checked.value(0.0) == 0.0
    assert checked.value(2.0) == pytest.approx(10.0)
    assert 'raw range -10.00' in checked.warning


def test_check_profile_inside_limits_has_no_warning_and_finds_sections():
    profile = Repeat(Step(30.0, 2.0), 2, rest_s=1.0)
    checked = check_profile(profile, angle_max_deg=60.0)
    assert checked.warning == '' and checked.clamped_s == 0.0
    assert checked.section_at(0.5).repetition == 1
    assert checked.section_at(2.5).repetition is None
    assert checked.section_at(3.5).repetition == 2
    assert checked.section_at(99.0) is None


@pytest.mark.parametrize('limit', [0.0, -5.0, math.nan, 120.0])
def test_check_profile_refuses_a_bad_limit(limit):
    with pytest.raises(ProfileError, match='angle_max_deg'):
        check_profile(Step(10.0, 1.0), limit)
