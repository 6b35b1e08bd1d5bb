# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The console's logic between page and graph, with a fake backend and a fake clock."""

import pytest

from wrist_fes.console.app import ConsoleApp
from wrist_fes.console.session import NodeStatus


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
