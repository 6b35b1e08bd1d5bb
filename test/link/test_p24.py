# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The P24 backend against the emulator (``wrist-fes virtual-device --device p24``).

The emulator runs as its own process on a pty, the backend (science-mode-4 in its
own I/O thread) in this process; the emulator's event log (device clock) is the
ground truth for what reached the arm. The last tests run without science-mode-4.
"""

import signal
import sys
import time

import pytest
from wrist_fes.errors import ConfigError
from wrist_fes.link.backend import BackendSettings, NO_WRITER, open_backend
from wrist_fes.sim import realtime

needs_library = pytest.mark.skipif(
    sys.version_info < (3, 11) or __import__('importlib.util').util.find_spec(
        'science_mode_4') is None, reason='science-mode-4 (Python >= 3.11) is not installed')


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
        self.device = procs.start('vp24', ['wrist-fes', 'virtual-device', '--device', 'p24',
                                           '--link', str(self.link), '--events',
                                           str(self.events_path), *device_args])
        self.device.wait_for('virtual device ready')
        self.samples = []
        self.log = []
        settings = BackendSettings(device='p24', port=str(self.link),
                                   imu_port=f'{self.link}_imu' if imu else '')
        self.stim = open_backend(settings, self.samples.append,
                                 lambda level, text: self.log.append((level, text)))
        self.stim.start()
        wait(lambda: self.stim.connected, 5, 'the P24 to answer')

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


@needs_library
def test_connect_arm_stream_and_imu(session):
    s = session()
    assert any('P24 VIRTUALP24 connected' in text for _, text in s.log)
    ok, text = s.arm()
    assert ok, text
    s.stream(200, 1.0)
    last = s.samples[-1]
    assert len(s.samples) > 80 and last.pw_us == 200 and last.armed
    events = s.events()
    charged = [e for e in events['pulse'] if e['current_ma'] > 0]
    assert len(charged) > 30 and {e['width_us'] for e in charged} == {200}
    assert {e['current_ma'] for e in charged} == {25.0}
    assert max(e['true_angle_deg'] for e in events['sample']) > 2.0
    diag = s.stim.diagnostics()
    assert diag.level == 'OK' and diag.values['device_id'] == 'VIRTUALP24'
    assert diag.values['status_polls'] >= 5  # Ml_get_current_data while armed


@needs_library
def test_zero_us_is_no_current_and_under_10_us_is_reported_as_10(session):
    """'0 us' must never become the P24's 10 us floor at 25 mA."""
    s = session()
    assert s.arm()[0]
    s.stream(0, 0.4)  # armed, commanded 0 us from the start
    s.stream(180, 0.4)
    s.stream(4, 0.3)
    assert s.samples[-1].pw_us == 10  # what the device delivers for 4 us
    s.stream(0, 0.6)
    events = s.events()
    updates = [e for e in events['command'] if e.get('msg') == 'APPLIED']
    zero_updates = [e for e in updates if e['value'] == 0]
    assert zero_updates and all(e['current_ma'] == 0 for e in zero_updates)
    last_nonzero = max(e['t_us'] for e in updates if e['value'] != 0)
    after = [e for e in events['pulse'] if e['t_us'] > last_nonzero + 25000]
    assert len(after) > 20 and all(e['current_ma'] == 0 and e['pw_us'] == 0 for e in after)
    assert {e['width_us'] for e in events['pulse'] if e['current_ma'] > 0} == {180, 10}
    before = [e for e in events['pulse'] if e['t_us'] < updates[0]['t_us'] + 300000
              and e['armed']]
    assert before and all(e['current_ma'] == 0 for e in before)


@needs_library
def test_command_timeout_ends_current_within_150_ms(session):
    s = session()
    assert s.arm()[0]
    s.stream(220, 0.6)
    wait(lambda: not s.stim.armed, 1.0, 'the backend to disarm on its own timeout')
    events = s.events()
    last_cmd = max(e['t_us'] for e in events['command']
                   if e.get('msg') == 'ML_UPDATE' and e.get('value') == 220)
    zero = realtime.time_to_zero_us(*realtime.delivered_pulses(events), last_cmd + 1)
    assert zero is not None and zero <= 150000, zero
    assert any(e['state'] == 'DISARMED' for e in events['state'])
    assert [e for e in events['command'] if e.get('msg') == 'ML_STOP']
    assert any('no pulse-width command' in text for _, text in s.log)


@needs_library
def test_stop_ends_current_at_once_and_latches(session):
    s = session()
    assert s.arm()[0]
    s.stream(250, 0.5)
    t0 = time.monotonic()
    ok, text = s.stim.stop()
    took = time.monotonic() - t0
    assert ok, text
    assert took < 0.15
    s.stream(250, 0.3)  # ignored: stop latched until arm
    events = s.events()
    stop_t = max(e['t_us'] for e in events['command'] if e.get('msg') == 'ML_STOP')
    assert not [e for e in events['pulse'] if e['t_us'] > stop_t and e['current_ma'] > 0]
    assert s.stim.diagnostics().values['fault'] == 'ESTOP' and not s.stim.armed


@needs_library
def test_electrode_error_disarms_logs_and_never_rearms(session):
    s = session()
    assert s.arm()[0]
    s.stream(200, 0.4)
    s.device.popen.send_signal(signal.SIGUSR2)
    wait(lambda: not s.stim.armed, 1.0, 'disarm on the electrode error')
    assert any('ELECTRODE_ERROR' in text for text in s.errors())
    s.stream(200, 1.0)  # the controller keeps publishing: nothing re-arms
    assert not s.stim.armed
    diag = s.stim.diagnostics()
    assert diag.level == 'ERROR' and diag.values['fault'] == 'ELECTRODE_ERROR'
    events = s.events()
    err_t = max(e['t_us'] for e in events['state'] if e['fault'] == 'ELECTRODE_ERROR')
    assert not [e for e in events['pulse'] if e['t_us'] > err_t and e['current_ma'] > 0]
    assert s.arm()[0]  # only an explicit arm clears it
    assert s.stim.diagnostics().values['fault'] == 'NONE'


@needs_library
def test_arm_without_a_writer_is_refused(session):
    s = session(imu=False)
    ok, text = s.stim.arm(True)
    assert not ok and text.startswith(NO_WRITER)


@needs_library
def test_keepalive_watches_the_link_while_disarmed_and_a_silent_port_is_an_error(session,
                                                                                 tmp_path):
    s = session(imu=False)
    time.sleep(1.2)
    events = s.events()
    pings = [e for e in events['command'] if e.get('msg') == 'GET_STIM_STATUS']
    assert len(pings) >= 3  # one at connect, then every 0.5 s
    s.device.popen.send_signal(signal.SIGSTOP)  # the device stops answering
    try:
        wait(lambda: not s.stim.connected, 3.0, 'the silent P24 to count as not connected')
        assert s.stim.diagnostics().level == 'ERROR'
        ok, text = s.arm()
        assert not ok and 'has not answered' in text
    finally:
        s.device.popen.send_signal(signal.SIGCONT)
    wait(lambda: s.stim.connected, 5.0, 'the reconnect')


@needs_library
def test_a_library_failure_mid_stimulation_stops_with_our_own_codec_and_reconnects(session):
    """science-mode-4 raising something unexpected must not leave the P24 stimulating."""
    s = session()
    assert s.arm()[0]
    s.stream(200, 0.4)

    def broken(pw_us):
        raise KeyError('a packet science-mode-4 does not know')
    s.stim._channels = broken  # the next update fails inside the I/O thread
    s.stim.set_pulse_width(200)
    wait(lambda: not s.stim.armed, 1.0, 'disarm on the library failure')
    assert any('science-mode-4 failed (KeyError' in t and 'own codec' in t for t in s.errors())
    assert s.stim.diagnostics().values['fault'] == 'LIBRARY_ERROR'
    events = s.events()
    stop_t = max(e['t_us'] for e in events['command'] if e.get('msg') == 'ML_STOP')
    last = max(e['t_us'] for e in events['command'] if e.get('msg') == 'ML_UPDATE')
    assert stop_t - last < 150_000  # Ml_stop came at once, not after the 2 s timeout
    assert not [e for e in events['pulse'] if e['t_us'] > stop_t and e['current_ma'] > 0]
    wait(lambda: s.stim.connected, 5.0, 'the reconnect')  # and it connects again


def test_without_science_mode_4_p24_fails_clearly_and_the_others_still_work(monkeypatch):
    monkeypatch.setitem(sys.modules, 'science_mode_4', None)  # import raises ImportError
    with pytest.raises(ConfigError, match='science-mode-4') as err:
        open_backend(BackendSettings(device='p24', port='/dev/null'), print, print)
    assert 'pip install science-mode-4' in str(err.value) or 'Python 3.11' in str(err.value)
    for device in ('protocol_v1', 'rehastim2'):
        backend = open_backend(BackendSettings(device=device, port='/nonexistent/tty'),
                               print, print)
        assert type(backend).__name__ in ('Stimulator', 'Rehastim2Stimulator')


def test_p24_settings_are_checked_before_anything_opens():
    from wrist_fes.link.p24 import P24Config
    assert P24Config().period_ms == 20
    for bad, match in (({'frequency_hz': 30.0}, 'whole ms'), ({'current_ma': 25.25}, '0.5 mA'),
                       ({'channel': 0}, 'channel'), ({'status_period_s': 2.0}, '2 s'),
                       ({'pw_limit_us': 400.0}, 'limit')):
        with pytest.raises(ConfigError, match=match):
            P24Config(**bad)
