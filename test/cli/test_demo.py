# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""``wrist-fes demo``: the plan and its options; a STOP on the console ends the demo."""

import argparse
from pathlib import Path
import tempfile
import types

import pytest

from wrist_fes.cli import demo
from wrist_fes.cli.demo import add_arguments, demo_profiles, plan_from_args
from wrist_fes.cli.graph import GraphError
from wrist_fes.control.profiles import check_profile, Repeat


def _parse(argv):
    parser = argparse.ArgumentParser()
    demo.add_arguments(parser)
    return parser.parse_args(argv)


def test_any_family_member_can_be_the_virtual_subject():
    plan = demo.plan_from_args(_parse(['--subject', 'F07', '--quick']))
    assert plan.subject == 'F07' and plan.id_trials == 5
    assert plan.excitation_trials == 2 and plan.excitation_s == 6.0
    no_excitation = demo.Plan(**{**plan.__dict__, 'excitation_trials': 0})
    assert plan.estimate_s() - no_excitation.estimate_s() == pytest.approx(
        2 * (6.0 + 2.0 + plan.id_rest_s))


def test_an_unknown_subject_is_refused(capsys):
    with pytest.raises(SystemExit):
        _parse(['--subject', 'F99'])
    assert "invalid choice: 'F99'" in capsys.readouterr().err


def _plan(*argv):
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return plan_from_args(parser.parse_args(list(argv)))


@pytest.mark.parametrize('quick', [False, True])
def test_the_demo_profiles_pass_the_check_of_a_typical_subject(quick):
    profiles = dict(demo_profiles(quick))
    assert set(profiles) == {'trajectory', 'repeated task'}
    for profile in profiles.values():
        checked = check_profile(profile, angle_max_deg=60.0)
        assert checked.warning == '' and checked.peak_deg <= 40.0
    repeated = profiles['repeated task']
    assert isinstance(repeated, Repeat) and repeated.repetitions == (3 if quick else 5)
    assert profiles['trajectory'].duration_s == pytest.approx(13.0 if quick else 21.0)


def test_the_plan_plays_profiles_unless_told_not_to_and_passes_the_fatigue_on():
    full, quick = _plan(), _plan('--quick')
    assert len(full.profiles) == 2 and full.fatigue == 'mild'
    assert full.estimate_s() > quick.estimate_s()
    bare = _plan('--no-profiles', '--fatigue', 'session')
    assert bare.profiles == () and bare.fatigue == 'session'
    assert bare.estimate_s() < full.estimate_s()


def test_console_options():
    assert _parse([]).console is False
    args = _parse(['--console', '--console-port', '0'])
    assert args.console and args.console_port == 0
    assert _parse(['--console']).console_port == 8765
    assert demo.STOP_ORDER.index('console') < demo.STOP_ORDER.index('stim_bridge'), \
        'the console may still call stim/stop while it stops'


class _Member:

    def __init__(self, text: str) -> None:
        self.text = text

    def output(self) -> str:
        return self.text


class _Graph:

    def __init__(self, console_log: str | None) -> None:
        self.members = {} if console_log is None else {'console': _Member(console_log)}


def _session(console_log):
    plan = demo.plan_from_args(_parse(['--quick']))
    # its own folder: the session writes the virtual subject's stimulation file there
    # (Path('.') left a stimulation.yaml in the repository, committed once by mistake)
    out = Path(tempfile.mkdtemp(prefix='wrist_fes_demo_test_'))
    return demo.DemoSession(plan, out, _Graph(console_log), demo.Progress(1.0), None,
                            console_port=0)


def test_a_stop_on_the_console_ends_the_demo_before_it_re_arms():
    _session(None).check_console_stop()
    _session('[INFO] console: open http://127.0.0.1:1/?token=x\n').check_console_stop()
    session = _session('[WARN] [console]: STOP from the console: stopped\n')
    with pytest.raises(GraphError, match='STOP was pressed on the operator console'):
        session.check_console_stop()


def test_a_disarm_from_the_console_ends_the_demo_too():
    session = _session('[INFO] [console]: stim/arm False from the console: disarmed\n')
    with pytest.raises(GraphError, match='disarmed from the operator console'):
        session.check_console_stop()
    _session('[INFO] [console]: stim/arm True from the console: armed\n').check_console_stop()


def test_the_console_s_last_profile_action_tells_whether_the_page_paused_it():
    pause = '[INFO] [console]: reference_profile/pause from the console: paused at 3.00 s\n'
    start = '[INFO] [console]: reference_profile/start from the console: resumed\n'
    assert not _session(None).console_paused_profile()
    assert not _session(start).console_paused_profile()
    assert _session(start + pause).console_paused_profile()
    assert not _session(pause + start).console_paused_profile()


class _FollowSession:
    """What DemoSession._follow_profile uses: a node whose progress a script moves on."""

    RUNNING, PAUSED, DONE, STOPPED = 1.0, 2.0, 3.0, 4.0

    def __init__(self, script, console_log=None):
        self.operator = types.SimpleNamespace(node=types.SimpleNamespace(
            profile_state=None, armed=True, profile_elapsed_s=0.0))
        self.graph = _Graph(console_log)
        self.script = list(script)  # (progress state, armed) after each hold
        self.rearmed = []
        self.details = []

    def _hold(self, seconds, detail, extra=None):
        self.details.append(detail)
        node = self.operator.node
        node.profile_state, node.armed = self.script.pop(0)

    def console_paused_profile(self):
        return demo.DemoSession.console_paused_profile(self)

    def _rearm_profile(self, name, rearms):
        self.rearmed.append(rearms)
        return rearms + 1


def test_following_a_profile_re_arms_after_a_trip_and_ends_when_done():
    s = _FollowSession
    session = s([(s.RUNNING, True), (s.PAUSED, False), (s.RUNNING, True), (s.DONE, True)])
    demo.DemoSession._follow_profile(session, 'sine', 10.0)
    assert session.rearmed == [0] and session.script == []


def test_a_pause_from_the_console_is_waited_out_never_resumed_by_the_demo():
    s = _FollowSession
    pause = '[INFO] [console]: reference_profile/pause from the console: paused\n'
    session = s([(s.PAUSED, False), (s.PAUSED, False), (s.PAUSED, True), (s.DONE, True)],
                console_log=pause)
    session.operator.node.profile_state = s.RUNNING
    demo.DemoSession._follow_profile(session, 'sine', 10.0)
    assert session.rearmed == [], 'the demo re-armed a profile the operator paused'
    assert any('paused from the console' in d for d in session.details)


def test_a_profile_stopped_from_outside_ends_the_demo():
    s = _FollowSession
    session = s([(s.RUNNING, True), (s.STOPPED, True)])
    with pytest.raises(GraphError, match='the reach profile was stopped'):
        demo.DemoSession._follow_profile(session, 'reach', 10.0)


class _RearmNode:
    """The operator node as the re-arm policy sees it: arm and profile calls recorded."""

    def __init__(self, arm_answer=(True, 'arm: ok')):
        self.calls = []
        self.arm_answer = arm_answer

    def arm_when_connected(self):
        self.calls.append('arm')
        return self.arm_answer

    def profile(self, action):
        self.calls.append(action)
        return True, 'started'


class _RearmSession:
    """The few DemoSession members the re-arm policy uses."""

    def __init__(self, node):
        self.operator = types.SimpleNamespace(node=node)
        self.port = None  # the virtual device
        self.trips = []
        self.held = []

    def _hold(self, seconds, detail, extra=None):
        self.held.append(seconds)


def test_a_trip_mid_profile_is_re_armed_and_resumed_a_bounded_number_of_times(capsys):
    node = _RearmNode()
    session = _RearmSession(node)
    rearms = 0
    for _ in range(demo.MAX_PROFILE_REARMS):
        rearms = demo.DemoSession._rearm_profile(session, 'trajectory', rearms)
    assert node.calls == ['arm', 'start'] * demo.MAX_PROFILE_REARMS
    assert session.trips == ['trajectory'] * demo.MAX_PROFILE_REARMS
    assert session.held == [demo.PROFILE_REARM_PAUSE_S] * demo.MAX_PROFILE_REARMS
    assert 're-arming and resuming (1 of at most' in capsys.readouterr().out
    with pytest.raises(GraphError, match='disarmed during the trajectory profile again'):
        demo.DemoSession._rearm_profile(session, 'trajectory', rearms)
    assert node.calls.count('arm') == demo.MAX_PROFILE_REARMS  # no arm past the limit


def test_a_refused_re_arm_stops_the_demo_naming_the_refusal():
    session = _RearmSession(_RearmNode(arm_answer=(False, 'arm refused: no live writer')))
    with pytest.raises(GraphError, match='refused to re-arm for the sine: arm refused'):
        demo.DemoSession._rearm_profile(session, 'sine', 0)


def test_on_a_real_stimulator_a_trip_mid_profile_is_never_re_armed():
    node = _RearmNode()
    session = _RearmSession(node)
    session.port = '/dev/ttyACM0'
    with pytest.raises(GraphError, match='does not re-arm by itself'):
        demo.DemoSession._rearm_profile(session, 'trajectory', 0)
    assert node.calls == [] and session.trips == []


def test_demo_on_a_p24_without_science_mode_4_stops_before_starting_anything(
        monkeypatch, capsys, tmp_path):
    import sys
    monkeypatch.setitem(sys.modules, 'science_mode_4', None)  # import raises ImportError
    assert demo.run(_parse(['--device', 'p24', '--out', str(tmp_path / 'run')])) == 2
    assert 'needs the science-mode-4 package' in capsys.readouterr().err
    assert not (tmp_path / 'run').exists()  # nothing started, no report folder
