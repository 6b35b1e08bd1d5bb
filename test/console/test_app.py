# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The console's logic between page and graph, with a fake backend and a fake clock."""

import json

import pytest

from wrist_fes.console.app import ConsoleApp
from wrist_fes.console.profile_panel import NOT_RUNNING, READY_PROFILES
from wrist_fes.console.session import ARM_RETRY_S, NodeStatus
from wrist_fes.control.profiles import check_profile, parse_profile
from wrist_fes.link.backend import NO_WRITER
from wrist_fes.nodes.conversions import profile_info_json


class FakeBackend:
    """Records every effect; answers like the bridge would."""

    def __init__(self) -> None:
        self.calls: list = []

    def stop(self):
        self.calls.append(('stop',))
        return True, 'stopped: 0 us, ESTOP latched'

    def arm(self, on):
        self.calls.append(('arm', on))
        return True, 'arm: ok' if on else 'disarm: ok'

    def reference(self, angle_deg):
        self.calls.append(('reference', angle_deg))

    def start_identification(self):
        self.calls.append(('identification',))
        return True, 'session started'

    def record(self, on):
        self.calls.append(('record', on))
        return True, 'recording to /bags/x' if on else 'recording stopped'

    def load_profile(self, text):
        self.calls.append(('load_profile', json.loads(text)['kind']))
        return self.load_answer

    def profile(self, action):
        self.calls.append(('profile', action))
        return True, f'profile {action}: ok'

    load_answer = (True, '')


@pytest.fixture
def app():
    made = ConsoleApp(FakeBackend())
    made.set_subject({'subject.id': 'S1', 'stimulation.pw_max_us': 277.0,
                      'stimulation.amplitude_ma': 25.0}, 72.32)
    return made


def test_stop_goes_straight_to_the_backend(app):
    reply = app.handle('page', {'type': 'stop'}, 0.0)
    assert reply.ok and app.backend.calls == [('stop',)]


def test_arm_takes_a_request_and_its_code(app):
    assert not app.handle('page', {'type': 'arm_confirm', 'code': 'guess'}, 0.0).ok
    request = app.handle('page', {'type': 'arm_request'}, 1.0)
    extra = dict(request.extra)
    assert 'S1' in request.message and '277' in request.message and '25' in request.message
    assert app.backend.calls == [], 'a request alone arms nothing'
    reply = app.handle('page', {'type': 'arm_confirm', 'code': extra['code']}, 2.0)
    assert reply.ok and app.backend.calls == [('arm', True)]
    assert app.watch.owner == 'page'
    assert app.handle('page', {'type': 'disarm'}, 3.0).ok
    assert app.backend.calls[-1] == ('arm', False)


def test_references_are_checked_before_they_are_sent(app):
    assert app.handle('page', {'type': 'reference', 'value': 30}, 0.0).ok
    refused = app.handle('page', {'type': 'reference', 'value': 80}, 0.0)
    assert not refused.ok and 'allowed 0 to 72.32 deg' in refused.message
    assert not app.handle('page', {'type': 'reference', 'value': 'NaN'}, 0.0).ok
    assert app.backend.calls == [('reference', 30.0)]


def test_there_is_no_message_that_commands_a_pulse_width(app):
    for kind in ('pulse_width', 'stim/pulse_width', 'set_pulse_width', None):
        reply = app.handle('page', {'type': kind, 'value': 200}, 0.0)
        assert not reply.ok and 'unknown message type' in reply.message
    assert app.backend.calls == []


def test_the_policy_stops_once_when_the_arming_page_is_gone(app):
    app.opened('page', 0.0)
    code = dict(app.handle('page', {'type': 'arm_request'}, 0.0).extra)['code']
    app.handle('page', {'type': 'arm_confirm', 'code': code}, 0.1)
    app.set_armed(True, 0.2)
    app.contact('page', 1.0)
    app.closed('page', 1.5)
    assert app.tick(2.5) is None
    assert 'lost its connection' in app.tick(2.6)
    assert app.tick(3.0) is None
    assert app.backend.calls == [('arm', True), ('stop',)] and app.stops_by_policy == 1


def test_the_policy_off_never_stops():
    app = ConsoleApp(FakeBackend(), stop_on_disconnect=False)
    app.opened('page', 0.0)
    app.watch.armed_by('page', 0.0)
    app.closed('page', 0.0)
    assert app.tick(100.0) is None and app.backend.calls == []


def test_update_sends_new_points_once_and_the_state(app):
    for i in range(10):
        app.add_sample('angle', 100.0 + i * 0.01, float(i))
    app.add_sample('pw', 100.0, 120.0)
    app.set_angle_stamp(99.99)
    app.set_armed(True, 0.0)
    app.set_status(NodeStatus('stim_bridge: link', 'OK', 'link up',
                              {'link': 'up', 'fault': 'NONE'}, 0.0))
    cursor: dict = {}
    first = app.update(cursor, 1.0, 101.0)
    assert len(first['series']['angle']) == 10 and first['series']['pw'] == [[100.0, 120.0]]
    assert first['summary']['state'] == 'armed' and first['summary']['link'] == 'up'
    assert first['angle_max_deg'] == 72.32 and first['presets'][-1] == 50
    assert first['angle_stamp'] == 99.99
    second = app.update(cursor, 1.1, 101.1)
    assert second['series'] == {'angle': [], 'reference': [], 'pw': []}
    app.add_sample('angle', 100.2, 3.0)
    assert app.update(cursor, 1.2, 101.2)['series']['angle'] == [[100.2, 3.0]]


def test_identification_progress_and_its_fit_figure_drawn_once():
    drawn = []
    app = ConsoleApp(FakeBackend(), draw_fit=lambda y, r: drawn.append((y, r)) or {'curve': []})
    app.set_status(NodeStatus('identification: session', 'OK', 'trial 2/3 ramp', {
        'phase': 'ramp', 'trial': '2', 'trials': '3', 'result_yaml': ''}, 1.0))
    view = app.update({}, 1.5, 0.0)['identification']
    assert view['trial'] == '2' and 'fit' not in view and drawn == []
    app.set_status(NodeStatus('identification: session', 'OK', 'done', {
        'phase': 'done', 'trial': '3', 'trials': '3', 'result_yaml': '/r/S1.yaml',
        'fit_report': '/r/S1.fit.json', 'result': 'kept wiener1'}, 5.0))
    for t in (6.0, 6.1, 6.2):
        view = app.update({}, t, 0.0)['identification']
    assert view['result'] == 'kept wiener1' and view['fit'] == {'curve': []}
    assert drawn == [('/r/S1.yaml', '/r/S1.fit.json')], 'the figure is computed once per fit'


def test_recording_shown_on_and_off(app):
    assert app.update({}, 0.0, 0.0)['recording']['on'] is False
    app.set_status(NodeStatus('recorder: bag', 'OK', 'recording to /x', {'path': '/x',
                                                                         'messages': '5'}, 1.0))
    assert app.update({}, 2.0, 0.0)['recording'] == {'on': True, 'message': 'recording to /x',
                                                     'path': '/x', 'messages': '5',
                                                     'console_recording': None}
    assert app.update({}, 10.0, 0.0)['recording']['on'] is False, 'a stale recorder is off'


def test_recording_on_and_off_through_the_backend(app):
    assert app.handle('page', {'type': 'record', 'on': True}, 0.0).ok
    assert app.handle('page', {'type': 'record', 'on': False}, 1.0).ok
    refused = app.handle('page', {'type': 'record', 'on': 'yes'}, 2.0)
    assert not refused.ok and 'not true or false' in refused.message
    assert app.backend.calls == [('record', True), ('record', False)]
    app.set_own_recording('/bags/x')
    assert app.update({}, 3.0, 0.0)['recording']['console_recording'] == '/bags/x'


REFUSED = (False, f'{NO_WRITER}: no pulse-width command has arrived yet (allowed 0.1 s)')


class FakeClock:
    """Monotonic time that moves only when the app sleeps (the arm retry)."""

    def __init__(self) -> None:
        self.t = 0.0

    def __call__(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.t += seconds


class RefusingBackend(FakeBackend):
    """stim/arm refuses with the given answers first, then arms."""

    def __init__(self, *refusals, during_arm=None) -> None:
        super().__init__()
        self.refusals = list(refusals)
        self.during_arm = during_arm  # called inside an arm call (a STOP arriving then)

    def arm(self, on):
        self.calls.append(('arm', on))
        if self.during_arm is not None:
            self.during_arm()
        return self.refusals.pop(0) if self.refusals else (True, 'armed')


def _retrying_app(backend) -> tuple[ConsoleApp, FakeClock]:
    clock = FakeClock()
    app = ConsoleApp(backend, no_writer=NO_WRITER, clock=clock, sleep=clock.sleep)
    app.set_subject({'subject.id': 'S1'}, 72.32)
    return app, clock


def _confirm(app, now=0.0):
    code = dict(app.handle('page', {'type': 'arm_request'}, now).extra)['code']
    return app.handle('page', {'type': 'arm_confirm', 'code': code}, now)


def test_arm_from_the_page_waits_out_the_no_writer_refusal():
    app, clock = _retrying_app(RefusingBackend(REFUSED, REFUSED))
    reply = _confirm(app)
    assert reply.ok and 'after 3 tries' in reply.message
    assert app.backend.calls == [('arm', True)] * 3 and app.watch.owner == 'page'
    assert clock.t == pytest.approx(0.2)


def test_arm_from_the_page_shows_the_no_writer_refusal_after_a_few_s():
    app, clock = _retrying_app(RefusingBackend(*[REFUSED] * 100))
    reply = _confirm(app)
    assert not reply.ok and reply.message.startswith(REFUSED[1]) and 'retried' in reply.message
    assert ARM_RETRY_S <= clock.t < ARM_RETRY_S + 0.2 and app.watch.owner is None


def test_arm_from_the_page_never_retries_another_refusal():
    other = (False, 'arm refused: the device has not acknowledged CONFIGURE since the link '
                    'came up')
    app, clock = _retrying_app(RefusingBackend(other))
    reply = _confirm(app)
    assert not reply.ok and reply.message == other[1]
    assert app.backend.calls == [('arm', True)] and clock.t == 0.0


def test_a_stop_while_the_arm_retries_ends_it_unarmed():
    backend = RefusingBackend(REFUSED, REFUSED, REFUSED)
    app, clock = _retrying_app(backend)
    stopped = []

    def stop_during_second_try():
        if len([c for c in backend.calls if c[0] == 'arm']) == 2 and not stopped:
            stopped.append(app.handle('page', {'type': 'stop'}, clock.t))
    backend.during_arm = stop_during_second_try
    reply = _confirm(app)
    assert stopped and not reply.ok and 'STOP was pressed while arming' in reply.message
    assert backend.calls == [('arm', True), ('arm', True), ('stop',)], 'an arm after the STOP'


def test_a_stop_during_the_arm_call_that_armed_stops_again():
    backend = RefusingBackend()
    app, clock = _retrying_app(backend)
    backend.during_arm = lambda: app.handle('page', {'type': 'stop'}, 0.0)
    reply = _confirm(app)
    assert not reply.ok and 'stopped again' in reply.message
    assert backend.calls == [('arm', True), ('stop',), ('stop',)]
    assert app.watch.owner is None


# ---------------------------------------------------------------------- reference profile

def _profile_node(app, state='idle', now=0.0, loaded='sine', limit=72.32):
    """Feed the app what the reference_profile node publishes, as the console node does."""
    app.set_status(NodeStatus('reference_profile: player', 'OK', f'profile {state}',
                              {'state': state}, now))
    if loaded:
        ready = {p.name: p for p in READY_PROFILES}[loaded]
        app.set_profile_info(profile_info_json(check_profile(parse_profile(ready.text()),
                                                             limit)), now)


def test_without_the_reference_profile_node_the_panel_says_so_and_sends_nothing(app):
    view = app.update({}, 0.0, 0.0)['profile']
    assert not view['present'] and view['message'] == NOT_RUNNING
    for kind in ('profile_load', 'profile_start', 'profile_pause', 'profile_stop'):
        reply = app.handle('page', {'type': kind, 'name': 'sine'}, 0.0)
        assert not reply.ok and 'reference_profile node is not running' in reply.message
    assert app.backend.calls == []


def test_the_page_lists_the_ready_profiles(app):
    listed = app.config()['profiles']
    assert [p['name'] for p in listed] == ['step', 'sine', 'reach']
    assert all(p['title'] and p['duration_s'] > 0 for p in listed)


def test_a_ready_profile_is_loaded_into_the_node_and_its_refusal_shown(app):
    _profile_node(app, loaded=None)
    assert app.handle('page', {'type': 'profile_load', 'name': 'reach'}, 0.5).ok
    assert app.backend.calls == [('load_profile', 'repeat')]
    refused = app.handle('page', {'type': 'profile_load', 'name': 'spiral'}, 0.5)
    assert not refused.ok and 'allowed step, sine, reach' in refused.message
    app.backend.load_answer = (False, 'a profile is running: stop it before loading another')
    refused = app.handle('page', {'type': 'profile_load', 'name': 'sine'}, 0.5)
    assert not refused.ok and 'reference_profile refused it: a profile is running' in \
        refused.message
    assert app.backend.calls[-1] == ('load_profile', 'sequence')


def test_start_needs_an_armed_stimulator_then_pause_and_stop_go_to_the_node(app):
    _profile_node(app)
    refused = app.handle('page', {'type': 'profile_start'}, 0.5)
    assert not refused.ok and 'arm first' in refused.message and app.backend.calls == []
    app.set_armed(True, 0.5)
    assert app.handle('page', {'type': 'profile_start'}, 0.6).ok
    app.set_profile_progress({'state': 1.0, 'elapsed_s': 0.1, 'duration_s': 37.0}, 0.7)
    assert not app.handle('page', {'type': 'profile_start'}, 0.8).ok, 'already running'
    assert app.handle('page', {'type': 'profile_pause'}, 0.8).ok
    app.set_profile_progress({'state': 2.0, 'elapsed_s': 0.2, 'duration_s': 37.0}, 0.9)
    assert app.handle('page', {'type': 'profile_stop'}, 1.0).ok
    assert app.backend.calls == [('profile', 'start'), ('profile', 'pause'),
                                 ('profile', 'stop')]


@pytest.mark.parametrize('state', [1.0, 2.0])
def test_the_typed_reference_is_refused_while_a_profile_runs_or_is_paused(app, state):
    _profile_node(app)
    app.set_profile_progress({'state': state, 'elapsed_s': 3.0, 'duration_s': 37.0}, 1.0)
    refused = app.handle('page', {'type': 'reference', 'value': 20}, 1.5)
    assert not refused.ok and 'would fight' in refused.message
    assert app.update({}, 1.5, 0.0)['profile']['reference_block'] in refused.message
    app.set_profile_progress({'state': 3.0, 'elapsed_s': 37.0, 'duration_s': 37.0}, 2.0)
    assert app.handle('page', {'type': 'reference', 'value': 20}, 2.5).ok, 'done: free again'
    assert app.backend.calls == [('reference', 20.0)]


def test_stop_stops_stimulation_first_and_then_the_profile(app):
    _profile_node(app)
    app.set_profile_progress({'state': 1.0, 'elapsed_s': 3.0, 'duration_s': 37.0}, 1.0)
    reply = app.handle('page', {'type': 'stop'}, 1.2)
    assert reply.ok and 'profile: profile stop: ok' in reply.message
    assert app.backend.calls == [('stop',), ('profile', 'stop')]


def test_stop_without_the_profile_node_is_stim_stop_alone(app):
    assert app.handle('page', {'type': 'stop'}, 0.0).ok
    assert app.backend.calls == [('stop',)]


def test_the_lost_page_stop_also_stops_the_profile(app):
    _profile_node(app, now=2.0)
    app.opened('page', 0.0)
    code = dict(app.handle('page', {'type': 'arm_request'}, 0.0).extra)['code']
    app.handle('page', {'type': 'arm_confirm', 'code': code}, 0.1)
    app.closed('page', 1.0)
    assert 'lost its connection' in app.tick(2.1)
    assert app.backend.calls == [('arm', True), ('stop',), ('profile', 'stop')]


def test_the_update_carries_progress_and_the_node_s_clamp_warning(app):
    _profile_node(app, limit=40.0)
    app.set_armed(True, 0.0)
    app.set_profile_progress({'state': 1.0, 'elapsed_s': 12.5, 'duration_s': 37.0,
                              'repetition': 0.0, 'repetitions': 0.0,
                              'reference_deg': 40.0}, 1.0)
    view = app.update({}, 1.2, 0.0)['profile']
    assert view['state'] == 'running' and view['elapsed_s'] == 12.5
    assert view['duration_s'] == 37.0 and view['reference_deg'] == 40.0
    assert 'clamped to [0, safety.angle_max_deg=40]' in view['loaded']['warning']
    assert view['actions'] == {'load': 'a profile is running: stop it before loading another',
                               'start': 'the profile is already running', 'pause': '',
                               'stop': ''}
