# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The RehaStim2 backend against the emulator (``wrist-fes virtual-device --device rehastim2``).

The emulator runs as its own process on a pty, the backend in this process; the
emulator's event log (device clock) is the ground truth for what reached the arm.
"""

import signal
import time

import pytest
from wrist_fes.link.backend import BackendSettings, NO_WRITER, open_backend
from wrist_fes.sim import realtime


def wait(predicate, timeout, what):
    deadline = time.monotonic() + timeout
    while not predicate():
        assert time.monotonic() < deadline, f'timed out waiting for {what}'
        time.sleep(0.005)


class Session:
    """One emulator process and one backend connected to it."""

    def __init__(self, procs, tmp_path, device_args=(), imu=True):
        self.link = tmp_path / 'tty'
        self.events_path = tmp_path / 'events.jsonl'
        self.device = procs.start('vrs2', ['wrist-fes', 'virtual-device', '--device', 'rehastim2',
                                           '--link', str(self.link), '--events',
                                           str(self.events_path), *device_args])
        self.device.wait_for('virtual device ready')
        self.samples = []
        self.log = []
        settings = BackendSettings(device='rehastim2', port=str(self.link),
                                   imu_port=f'{self.link}_imu' if imu else '')
        self.stim = open_backend(settings, self.samples.append,
                                 lambda level, text: self.log.append((level, text)))
        self.stim.start()

    def connect(self):
        wait(lambda: self.stim.connected, 5, 'Init/InitAck')

    def arm(self):
        """Arm as a controller does: its 0 us stream is live when the arm request comes."""
        self.stim.set_pulse_width(0)
        return self.stim.arm(True)

    def stream(self, value, seconds, period=0.02):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.stim.set_pulse_width(value)
            time.sleep(period)

    def events(self):
        time.sleep(0.15)  # the emulator flushes its log every 50 ms
        return realtime.read_event_log(self.events_path)

    def errors(self):
        return [text for level, text in self.log if level == 'ERROR']


@pytest.fixture
def session(procs, tmp_path):
    made = []

    def make(**kwargs):
        made.append(Session(procs, tmp_path, **kwargs))
        return made[-1]
    yield make
    for s in made:
        s.stim.close()


def test_arm_stream_and_imu(session):
    s = session()
    s.connect()
    ok, text = s.arm()
    assert ok, text
    s.stream(200, 1.0)
    last = s.samples[-1]
    assert len(s.samples) > 80 and last.pw_us == 200 and last.armed
    events = s.events()
    charged = [e for e in events['pulse'] if e['current_ma'] > 0]
    assert len(charged) > 30 and {e['width_us'] for e in charged} == {200}
    assert {e['current_ma'] for e in charged} == {25}
    assert max(e['true_angle_deg'] for e in events['sample']) > 2.0
    assert s.stim.diagnostics().level == 'OK'


def test_zero_us_is_no_current(session):
    """'0 us' must never become the device's 20 us floor at 25 mA."""
    s = session()
    s.connect()
    assert s.arm()[0]
    s.stream(0, 0.4)  # armed, commanded 0 us from the start
    s.stream(180, 0.4)
    s.stream(0, 0.6)
    events = s.events()
    updates = [e for e in events['command'] if e.get('msg') == 'APPLIED']
    zero_updates = [e for e in updates if e['value'] == 0]
    assert zero_updates and all(e['current_ma'] == 0 for e in zero_updates)
    last_nonzero = max(e['t_us'] for e in updates if e['value'] != 0)
    after = [e for e in events['pulse'] if e['t_us'] > last_nonzero + 60000]
    assert len(after) > 20
    assert all(e['current_ma'] == 0 and e['pw_us'] == 0 for e in after)
    before = [e for e in events['pulse'] if e['t_us'] < updates[0]['t_us'] + 300000
              and e['armed']]
    assert before and all(e['current_ma'] == 0 for e in before)


def test_command_timeout_ends_current_within_150_ms(session):
    s = session()
    s.connect()
    assert s.arm()[0]
    s.stream(220, 0.6)
    wait(lambda: not s.stim.armed, 1.0, 'the backend to disarm on its own timeout')
    events = s.events()
    last_cmd = max(e['t_us'] for e in events['command']
                   if e.get('msg') == 'START_CHANNEL_LIST_MODE' and e.get('value') == 220)
    zero = realtime.time_to_zero_us(*realtime.delivered_pulses(events), last_cmd + 1)
    assert zero is not None and zero <= 150000, zero
    assert any(e['state'] == 'DISARMED' for e in events['state'])
    assert any('no pulse-width command' in text for _, text in s.log)


def test_stop_latches_and_commands_are_then_ignored(session):
    s = session()
    s.connect()
    assert s.arm()[0]
    s.stream(250, 0.5)
    t0 = time.monotonic()
    ok, text = s.stim.stop()
    took = time.monotonic() - t0
    assert ok, text
    assert took < 0.15
    s.stream(250, 0.3)  # ignored: stop latched until arm
    events = s.events()
    stop_t = max(e['t_us'] for e in events['state'] if e['state'] == 'DISARMED')
    assert not [e for e in events['pulse'] if e['t_us'] > stop_t and e['current_ma'] > 0]
    assert s.stim.diagnostics().values['fault'] == 'ESTOP'


def test_device_error_disarms_logs_and_never_rearms(session):
    s = session(device_args=('--signal-error', 'EMERGENCY_SWITCH'))
    s.connect()
    assert s.arm()[0]
    s.stream(200, 0.4)
    s.device.popen.send_signal(signal.SIGUSR2)
    wait(lambda: not s.stim.armed, 1.0, 'disarm on the stimulation error')
    assert any('EMERGENCY_SWITCH' in text for text in s.errors())
    s.stream(200, 1.5)  # the controller keeps publishing: nothing re-arms
    assert not s.stim.armed
    diag = s.stim.diagnostics()
    assert diag.level == 'ERROR' and diag.values['fault'] == 'EMERGENCY_SWITCH'
    events = s.events()
    err_t = max(e['t_us'] for e in events['state'] if e['fault'] == 'EMERGENCY_SWITCH')
    assert not [e for e in events['pulse'] if e['t_us'] > err_t and e['current_ma'] > 0]
    assert s.arm()[0]  # only an explicit arm clears it
    assert s.stim.diagnostics().values['fault'] == 'NONE'


def test_no_init_is_an_error_and_arming_is_refused(session):
    s = session(device_args=('--no-init',), imu=False)
    wait(lambda: s.stim.diagnostics().level == 'ERROR' and 'no Init' in s.stim.diagnostics()
         .message, 4.0, 'the missing-Init ERROR')
    ok, text = s.stim.arm(True)
    assert not ok and 'no Init' in text
    wait(lambda: any('no Init from the RehaStim2' in text for text in s.errors()), 1.0,
         'the missing-Init log line')


def test_keepalive_keeps_the_connection_only_while_disarmed(session):
    s = session(imu=False)
    s.connect()
    time.sleep(2.0)  # longer than the device's 1200 ms watchdog, disarmed
    events = s.events()
    assert not [e for e in events.get('state', []) if e['fault'] == 'WATCHDOG']
    assert not [t for _, t in s.log if 'sent Init again' in t]
    assert s.arm()[0]
    s.stream(150, 0.3)
    assert s.stim.armed


def test_arming_without_a_live_writer_is_refused_and_says_why(session):
    """No command within the backend's timeout: the device would be left to its watchdog."""
    s = session(imu=False)
    s.connect()
    ok, text = s.stim.arm(True)
    assert not ok and text.startswith(NO_WRITER) and 'no pulse-width command' in text
    s.stim.set_pulse_width(0)
    time.sleep(0.15)  # older than the 0.094 s the backend allows
    ok, text = s.stim.arm(True)
    assert not ok and text.startswith(NO_WRITER) and 's old (allowed 0.094 s' in text
    assert not s.stim.armed
    events = s.events()
    assert not [e for e in events.get('state', []) if e['state'] == 'ARMED']
    assert s.arm()[0]  # a live writer: armed
    assert s.stim.arm(False)[0]  # disarming is always allowed, writer or not
