# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The console's reference-profile panel: ready profiles, allowed actions, what it saw."""

import pytest

from wrist_fes.console.profile_panel import (NOT_RUNNING, profile_actions, ProfilePanel,
                                             ready_profile, READY_PROFILES, reference_block)
from wrist_fes.control.player import PlayerState
from wrist_fes.control.profiles import check_profile, parse_profile
from wrist_fes.nodes.conversions import labelled_array_msg, labelled_values, profile_info_json
from wrist_fes.nodes.reference_profile import PROGRESS_FIELDS
from wrist_fes.storage.subject import paper_subject

S = PlayerState
ALLOWED = {'load': '', 'start': '', 'pause': '', 'stop': ''}


def test_the_ready_profiles_are_the_issue_s_step_sine_and_repeated_reach():
    by_name = {p.name: p for p in READY_PROFILES}
    assert set(by_name) == {'step', 'sine', 'reach'}
    sine = by_name['sine'].profile
    values = sine.values([3.0 + k * 0.05 for k in range(int(32.0 / 0.05))])  # the sine part
    assert values.min() == pytest.approx(18.0, abs=0.05)
    assert values.max() == pytest.approx(42.0, abs=0.05)
    assert sine.value(3.0 + 1.0) == pytest.approx(42.0), 'a quarter period of 0.25 Hz: peak'
    reach = by_name['reach'].profile
    reps = [s for s in reach.sections() if s.repetition is not None]
    assert len(reps) == 5 and len({s.task_key for s in reps}) == 1
    assert max(reach.values([k * 0.02 for k in range(1251)])) == pytest.approx(40.0)
    assert by_name['step'].profile.value(5.0) == 30.0


@pytest.mark.parametrize('ready', READY_PROFILES, ids=lambda p: p.name)
def test_each_ready_profile_is_what_the_node_will_parse_and_a_typical_subject_takes(ready):
    parsed = parse_profile(ready.text())
    assert parsed.key() == ready.profile.key()
    for name in ('S1', 'S2'):
        checked = check_profile(parsed, paper_subject(name)['safety.angle_max_deg'])
        assert checked.warning == '', f'{ready.name} clamped for {name}: {checked.warning}'
    page = ready.to_page()
    assert page['name'] == ready.name and page['duration_s'] == pytest.approx(
        ready.profile.duration_s)


@pytest.mark.parametrize('name', ['jump', '', None, 3, ['sine']])
def test_a_profile_that_is_not_ready_is_refused_naming_the_allowed(name):
    found, why = ready_profile(name)
    assert found is None and 'allowed step, sine, reach' in why


def test_nothing_is_allowed_while_the_node_is_not_running():
    for state in (None, *S):
        why = profile_actions(False, state, True, True)
        assert why == {a: NOT_RUNNING for a in ALLOWED}
    assert 'ros2 run wrist_fes reference_profile' in NOT_RUNNING


@pytest.mark.parametrize('state,loaded,armed,allowed', [
    (S.IDLE, False, True, {'load'}),
    (S.IDLE, True, True, {'load', 'start'}),
    (S.IDLE, True, False, {'load'}),
    (S.IDLE, True, None, {'load'}),
    (S.RUNNING, True, True, {'pause', 'stop'}),
    (S.PAUSED, True, True, {'start', 'stop'}),
    (S.PAUSED, True, False, {'stop'}),
    (S.DONE, True, True, {'load', 'start'}),
    (S.STOPPED, True, True, {'load', 'start'}),
    (None, False, True, {'load'}),
])
def test_which_actions_each_state_allows(state, loaded, armed, allowed):
    why = profile_actions(True, state, loaded, armed)
    assert {a for a, reason in why.items() if not reason} == allowed
    assert all(why[a] for a in ALLOWED if a not in allowed), 'a refusal without a reason'


def test_the_refusals_say_why():
    assert 'stop it before loading' in profile_actions(True, S.RUNNING, True, True)['load']
    assert 'arm first' in profile_actions(True, S.IDLE, True, False)['start']
    assert 'load one first' in profile_actions(True, S.IDLE, False, True)['start']
    assert 'already running' in profile_actions(True, S.RUNNING, True, True)['start']
    assert 'the profile is done' in profile_actions(True, S.DONE, True, True)['pause']


@pytest.mark.parametrize('state', [S.RUNNING, S.PAUSED])
def test_a_playing_profile_blocks_the_typed_reference(state):
    why = reference_block(True, state, 12.34)
    assert f'is {state.name.lower()} at 12.3 s' in why and 'would fight' in why
    assert reference_block(False, state) == '', 'a node that is gone plays nothing'


@pytest.mark.parametrize('state', [S.IDLE, S.DONE, S.STOPPED, None])
def test_an_idle_finished_or_stopped_profile_leaves_the_reference_free(state):
    assert reference_block(True, state, 1.0) == ''


def _progress(state: PlayerState, elapsed: float, repetition: int = 0) -> dict:
    msg = labelled_array_msg(PROGRESS_FIELDS, (float(state.value), elapsed, 25.0, 1.0,
                                               float(repetition), 5.0, 40.0))
    return labelled_values(msg)  # what the console node hands the panel


def test_the_panel_follows_the_node_s_progress_and_forgets_a_silent_node():
    panel = ProfilePanel()
    assert not panel.present(0.0) and panel.view(0.0, True)['message'] == NOT_RUNNING
    panel.set_status('idle', 10.0)
    assert panel.present(10.0) and panel.state() == S.IDLE
    panel.set_progress(_progress(S.RUNNING, 4.5, 2), 11.0)
    view = panel.view(11.5, True)
    assert view['state'] == 'running' and view['elapsed_s'] == 4.5
    assert (view['repetition'], view['repetitions'], view['duration_s']) == (2, 5, 25.0)
    assert 'running at 4.5 s' in view['reference_block']
    assert view['actions']['pause'] == '' and view['actions']['load']
    panel.set_status('running', 11.8)
    panel.set_progress(_progress(S.PAUSED, 5.0, 2), 11.9)
    assert panel.state() == S.PAUSED, 'the newest report wins'
    assert panel.present(14.9) and not panel.present(15.0), 'silent for over 3 s: gone'
    gone = panel.view(15.0, True)
    assert gone['reference_block'] == '' and gone['actions']['stop'] == NOT_RUNNING


def test_the_loaded_profile_and_the_node_s_clamp_warning_are_shown():
    ready = {p.name: p for p in READY_PROFILES}['sine']
    text = profile_info_json(check_profile(parse_profile(ready.text()), 40.0))  # the node's
    panel = ProfilePanel()
    panel.set_status('idle', 0.0)
    panel.set_profile(text, 0.0)
    loaded = panel.view(0.5, True)['loaded']
    assert loaded['name'] == 'sine' and loaded['kind'] == 'sequence'
    assert loaded['peak_deg'] == 40.0 and loaded['duration_s'] == pytest.approx(37.0)
    assert 'clamped to [0, safety.angle_max_deg=40]' in loaded['warning']
    assert panel.view(0.5, True)['actions']['start'] == ''
    panel.set_status('idle', 3.5)
    assert panel.view(3.5, True)['loaded'] is None, 'no description for over 3 s: not known'
    assert 'load one first' in panel.view(3.5, True)['actions']['start']


def test_a_profile_that_is_not_a_ready_one_is_shown_by_its_kind():
    text = profile_info_json(check_profile(parse_profile(
        '{"kind": "ramp", "start_deg": 0, "end_deg": 20, "duration_s": 4}'), 60.0))
    panel = ProfilePanel()
    panel.set_profile(text, 0.0)
    loaded = panel.view(0.0, True)['loaded']
    assert loaded['name'] == '' and loaded['kind'] == 'ramp' and loaded['warning'] == ''


@pytest.mark.parametrize('text', ['', 'not json', '{}', '{"profile": {"kind": "x"}}', '[1]'])
def test_a_malformed_description_is_refused_naming_it(text):
    with pytest.raises(ValueError, match='reference_profile/profile'):
        ProfilePanel().set_profile(text, 0.0)


@pytest.mark.parametrize('values', [{}, {'state': 9.0, 'elapsed_s': 0.0, 'duration_s': 1.0},
                                    {'state': 1.0}])
def test_a_malformed_progress_is_refused_naming_it(values):
    with pytest.raises(ValueError, match='reference_profile/progress'):
        ProfilePanel().set_progress(values, 0.0)
