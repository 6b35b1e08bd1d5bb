# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The stim_bridge node against the virtual device, both as real processes."""

import importlib.util
import os
import signal
import sys
import threading
import time

from diagnostic_msgs.msg import DiagnosticArray
from harness.rig import GraphRig
from harness.waiting import wait_until
import pytest
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64

from wrist_fes.link.backend import NO_WRITER
from wrist_fes.nodes.operator import OperatorThread
from wrist_fes.sim import realtime
from wrist_fes.storage.subject import write_stimulation

STIMULATION = {'stimulation.amplitude_ma': 25.0, 'stimulation.frequency_hz': 50.0,
               'stimulation.pw_max_us': 350.0}

pytestmark = pytest.mark.ros


class Rig(GraphRig):
    """The harness's virtual device + bridge (a stimulation-only file) with a publisher here."""

    def __init__(self, procs, tmp_path, bridge_args=(), device_args=(), device='protocol_v1'):
        super().__init__(procs, tmp_path, None, device=device, device_args=tuple(device_args),
                         bridge_args=tuple(bridge_args), angle_filter=False, controller=False,
                         need_angle=False, operator='test_operator')
        self.applied = []
        self.imu = []
        self.node.create_subscription(Float64, 'stim/applied_pulse_width',
                                      lambda m: self.applied.append(m.data),
                                      qos_profile_sensor_data)
        self.node.create_subscription(Imu, 'imu/data_raw', self.imu.append,
                                      qos_profile_sensor_data)
        self.pub = self.node.create_publisher(Float64, 'stim/pulse_width', 10)
        self.wait(lambda: len(self.imu) > 5, 20, 'IMU samples')

    def arm(self):
        """Arm as a connected writer does: 0 us on stim/pulse_width every 20 ms meanwhile."""
        done = threading.Event()

        def zeros():
            while not done.is_set():
                self.pub.publish(Float64(data=0.0))
                time.sleep(0.02)
        writer = threading.Thread(target=zeros, daemon=True)
        writer.start()
        try:
            return self.node.arm_when_connected()
        finally:
            done.set()
            writer.join(timeout=2)

    def wait(self, predicate, timeout, what):
        wait_until(predicate, timeout, what)

    def stream(self, value, seconds, period=0.02):
        """Publish ``value`` on stim/pulse_width every ``period`` s for ``seconds`` (a writer)."""
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.pub.publish(Float64(data=float(value)))
            time.sleep(period)

    def events_now(self):
        """Return the device's event log once it holds everything up to this moment."""
        super().events_now()
        return realtime.read_event_log(self.log.path)


@pytest.fixture
def rig(procs, tmp_path):
    made = []

    def make(**kwargs):
        made.append(Rig(procs, tmp_path, **kwargs))
        return made[-1]
    yield make
    for r in made:
        r.close()


def _delivered(events):
    return realtime.delivered_pulses(events)


def test_imu_is_si_and_stamps_are_monotonic_at_100_hz(rig):
    r = rig()
    r.wait(lambda: len(r.imu) > 120, 10, '120 IMU samples')
    msgs = list(r.imu)
    stamps = [m.header.stamp.sec + m.header.stamp.nanosec * 1e-9 for m in msgs]
    steps = [b - a for a, b in zip(stamps, stamps[1:])]
    assert all(s > 0 for s in steps)
    assert abs(sorted(steps)[len(steps) // 2] - 0.01) < 1e-6
    norm = (msgs[-1].linear_acceleration.x ** 2 + msgs[-1].linear_acceleration.y ** 2
            + msgs[-1].linear_acceleration.z ** 2) ** 0.5
    assert 9.0 < norm < 10.6
    assert msgs[-1].orientation_covariance[0] == -1.0
    assert msgs[-1].angular_velocity_covariance[0] > 0


def test_commands_are_clamped_sanitised_and_delivered(rig):
    r = rig(bridge_args=['-p', 'stimulation.pw_max_us:=200.0'])
    assert r.arm()[0]
    r.stream(120.0, 0.3)
    r.stream(600.0, 0.3)
    r.stream(float('nan'), 0.2)
    r.stream(-5.0, 0.2)
    r.node.arm(False)
    t, pw = _delivered(r.events_now())
    assert max(pw) == 200
    assert 120 in set(pw)
    assert 'clamped' in r.bridge.output() and 'not finite' in r.bridge.output()
    assert 'negative' in r.bridge.output()


def test_bridge_timeout_sends_zero_and_disarms_before_the_device_watchdog(rig):
    r = rig(bridge_args=['-p', 'watchdog_ms:=400', '-p', 'command_timeout_s:=0.1'])
    assert r.arm()[0]
    r.stream(150.0, 0.5)
    r.wait(lambda: 'no pulse-width command' in r.bridge.output(), 5, 'bridge timeout')
    r.events_now()  # every command up to the timeout is in the log
    last_cmd = max(e['t_us'] for e in r.log.commands('SET_PULSE_WIDTH') if e['value'] > 0)
    r.log.wait_past(last_cmd + 100_000 + 20_000 + 20_000)  # the bound below, device clock
    events = realtime.read_event_log(r.log.path)
    t, pw = _delivered(events)
    reaction = realtime.time_to_zero_us(t, pw, last_cmd)
    assert reaction is not None and reaction <= 100_000 + 20_000 + 20_000, reaction
    faults = [e['fault'] for e in events.get('state', [])]
    assert 'WATCHDOG' not in faults, 'the device watchdog acted, not the bridge'


def test_stop_latches_until_explicit_arm(rig):
    r = rig()
    assert r.arm()[0]
    writer = threading.Thread(target=r.stream, args=(180.0, 1.0), daemon=True)
    writer.start()
    r.wait(lambda: 180 in set(r.log.pulses()[1]), 5, 'a delivered 180 us pulse')
    ok, text = r.node.stop()
    assert ok, text
    writer.join(timeout=5)  # the writer goes on commanding 180 us after the stop, then ends
    events = r.events_now()
    stop_t = [e['t_us'] for e in events['command'] if e['msg'] == 'STOP'][0]
    t, pw = _delivered(events)
    assert realtime.time_to_zero_us(t, pw, stop_t) <= 20_000
    assert all(p == 0 for tt, p in zip(t, pw) if tt > stop_t)
    assert r.node.armed is False
    assert r.arm()[0]
    r.stream(90.0, 0.2)
    t, pw = _delivered(r.events_now())
    assert 90 in set(pw[t > stop_t])
    r.node.arm(False)


def test_second_writer_stops_stimulation_and_is_reported(rig):
    r = rig()
    assert r.arm()[0]
    second = r.node.create_publisher(Float64, 'stim/pulse_width', 10)
    try:
        r.stream(100.0, 0.6)
        r.wait(lambda: 'only one writer' in r.bridge.output(), 5, 'single-writer report')
        assert r.node.arm(True)[0] is False  # refused: two writers
    finally:
        r.node.destroy_publisher(second)
    assert 'publishers on stim/pulse_width' in r.bridge.output()


def test_port_vanishing_recovers_disarmed_and_never_rearms(rig):
    r = rig()
    assert r.arm()[0]
    r.stream(100.0, 0.3)
    r.device.popen.send_signal(signal.SIGUSR1)
    r.bridge.wait_for('link down', 10)
    r.device.wait_for(r'virtual device ready(.|\n)*virtual device ready', 10)
    r.bridge.wait_for(r'configure: ok(.|\n)*configure: ok', 15)
    count = len(r.applied)
    r.wait(lambda: len(r.applied) > count + 50, 10, 'samples after reconnect')
    r.stream(120.0, 0.3)
    assert r.node.armed is False
    assert all(v == 0 for v in r.applied[count:])


def test_device_watchdog_when_the_bridge_is_killed(rig):
    r = rig()
    assert r.arm()[0]
    r.stream(160.0, 0.4)
    killed_us = r.kill(r.bridge)
    r.log.wait_past(killed_us + 400_000)  # past the watchdog (100 ms) and a pulse
    events = r.events_now()
    last_cmd = max(e['t_us'] for e in events['command'] if e['msg'] == 'SET_PULSE_WIDTH')
    t, pw = _delivered(events)
    reaction = realtime.time_to_zero_us(t, pw, last_cmd)
    assert reaction is not None and reaction <= 100_000 + 20_000, reaction
    assert events['state'][-1]['fault'] == 'WATCHDOG'
    r.start('stim_bridge')
    r.log.wait_past(r.clock.latest(time.monotonic()) + 1_000_000)  # 1 s with the new bridge
    t2, pw2 = _delivered(r.events_now())
    assert all(p == 0 for p in pw2[t2 > last_cmd + 200_000])


def test_sigint_while_armed_sends_zero_then_disarms_and_logs_on_a_valid_context(rig):
    r = rig()
    assert r.arm()[0]
    r.stream(140.0, 0.3)
    r.bridge.interrupt()
    assert r.bridge.wait_exit(15) == 0
    out = r.bridge.output()
    assert 'stimulation off: bridge shutting down' in out
    assert 'context is invalid' not in out and 'Failed to publish' not in out, out
    assert 'Traceback' not in out
    assert '[ERROR]' not in out, 'a requested shutdown is not an error'
    commands = r.events_now()['command']
    last_on = max(k for k, e in enumerate(commands)
                  if e['msg'] == 'SET_PULSE_WIDTH' and e['value'] > 0)
    after = [(e['msg'], e['value']) for e in commands[last_on + 1:]]
    assert after[:2] == [('SET_PULSE_WIDTH', 0), ('ARM', 0)], after


# ------------------------------------------------- stimulation settings: the subject file only

def _subject_file(tmp_path, **changes):
    """Write paper S1's subject file with ``changes`` to its stimulation lines."""
    from wrist_fes.storage.subject import paper_subject, subject_yaml_text
    values = {**paper_subject('S1'), **{f'stimulation.{k}': v for k, v in changes.items()}}
    path = tmp_path / 'subject.yaml'
    path.write_text(subject_yaml_text(values), encoding='utf-8')
    return path


def _device(procs, tmp_path):
    link, events = tmp_path / 'tty', tmp_path / 'events.jsonl'
    device = procs.start('vdev', ['wrist-fes', 'virtual-device', '--link', str(link),
                                  '--events', str(events)])
    device.wait_for('virtual device ready')
    return link, events


def _configures(events_path):
    time.sleep(0.15)  # the device flushes its log every 50 ms
    log = realtime.read_event_log(events_path)
    return [e['value'] for e in log.get('command', []) if e['msg'] == 'CONFIGURE'], log


def test_the_device_is_configured_with_the_subject_files_current_and_rate(procs, tmp_path):
    link, events = _device(procs, tmp_path)
    subject = _subject_file(tmp_path, amplitude_ma=15.0, frequency_hz=30.0, pw_max_us=277.0)
    bridge = procs.start('bridge', ['stim_bridge', '--ros-args', '--params-file', str(subject),
                                    '-p', f'port:={link}'])
    bridge.wait_for('configure: ok; the device acknowledged 15 mA, 30 Hz, pulse-width limit '
                    '277 us, watchdog 100 ms', 30)
    configures, _ = _configures(events)
    assert configures and all(c['amplitude_ua'] == 15000 and c['frequency_hz'] == 30
                              and c['pw_limit_us'] == 277 for c in configures), configures
    op = OperatorThread('stimulation_settings_operator')
    try:
        node = op.node
        diagnostics = []
        node.create_subscription(DiagnosticArray, 'diagnostics', diagnostics.append, 10)
        pub = node.create_publisher(Float64, 'stim/pulse_width', 10)
        assert node.wait_for_bridge(20)
        deadline = time.monotonic() + 10
        while not any(s.name == 'stim_bridge: link' for m in diagnostics for s in m.status):
            assert time.monotonic() < deadline, 'no stim_bridge diagnostics'
            time.sleep(0.05)
        assert node.arm_when_connected(before=lambda: pub.publish(Float64(data=0.0)))[0]
        end = time.monotonic() + 0.6
        while time.monotonic() < end:
            pub.publish(Float64(data=100.0))
            time.sleep(0.02)
        node.arm(False)
    finally:
        op.close()
    status = next(s for m in diagnostics for s in m.status if s.name == 'stim_bridge: link')
    values = {kv.key: kv.value for kv in status.values}
    assert (values['device_amplitude_ma'], values['device_frequency_hz'],
            values['device_pw_limit_us']) == ('15', '30', '277'), values
    _, log = _configures(events)
    t_us, pw = realtime.delivered_pulses(log)
    on = t_us[pw > 0]
    assert len(on) > 5
    assert sorted(int(d) for d in on[1:] - on[:-1])[len(on) // 2 - 1] == 33333  # 30 Hz


@pytest.mark.parametrize('given,key', [('amplitude_ma:=25.0', 'stimulation.amplitude_ma'),
                                       ('frequency_hz:=50.0', 'stimulation.frequency_hz'),
                                       ('pw_limit_us:=350.0', 'stimulation.pw_max_us')])
def test_a_second_source_for_a_stimulation_setting_refuses_to_start(
        procs, tmp_path, given, key):
    link, events = _device(procs, tmp_path)
    subject = _subject_file(tmp_path, amplitude_ma=15.0, frequency_hz=30.0)
    bridge = procs.start('bridge', ['stim_bridge', '--ros-args', '--params-file', str(subject),
                                    '-p', f'port:={link}', '-p', given])
    assert bridge.wait_exit(30) == 2
    name = given.split(':=')[0]
    bridge.wait_for(f'{name}=.* was given, but this setting comes from {key} only', 1)
    assert _configures(events)[0] == [], 'the device must not be configured at all'


def test_a_file_without_the_current_refuses_to_start(procs, tmp_path):
    link, events = _device(procs, tmp_path)
    text = _subject_file(tmp_path).read_text(encoding='utf-8')
    path = tmp_path / 'no_current.yaml'
    path.write_text('\n'.join(line for line in text.splitlines()
                              if 'amplitude_ma' not in line) + '\n', encoding='utf-8')
    bridge = procs.start('bridge', ['stim_bridge', '--ros-args', '--params-file', str(path),
                                    '-p', f'port:={link}'])
    assert bridge.wait_exit(30) == 2
    bridge.wait_for(r'required parameter stimulation\.amplitude_ma is missing', 1)
    assert _configures(events)[0] == []


def test_imu_stamps_are_never_after_their_reception_on_a_delayed_line(procs, tmp_path):
    # 5 ms transport delay plus up to 20 ms jitter per chunk: a sample that happened to
    # be held long (or sat in the pty at open) must not drag the later stamps forward.
    link = tmp_path / 'tty'
    device = procs.start('vdev', ['wrist-fes', 'virtual-device', '--link', str(link),
                                  '--latency-ms', '5', '--jitter-ms', '20', '--seed', '3'])
    device.wait_for('virtual device ready')
    stimulation = write_stimulation(tmp_path / 'stimulation.yaml', STIMULATION)
    bridge = procs.start('bridge', ['stim_bridge', '--ros-args', '--params-file',
                                    str(stimulation), '-p', f'port:={link}'])
    bridge.wait_for('configure: ok', 30)
    op = OperatorThread('stamp_operator')
    received = []
    try:
        op.node.create_subscription(Imu, 'imu/data_raw', lambda m: received.append(
            (m.header.stamp.sec + m.header.stamp.nanosec * 1e-9, time.time())),
            qos_profile_sensor_data)
        deadline = time.monotonic() + 30
        while len(received) < 600:
            assert time.monotonic() < deadline, f'only {len(received)} IMU samples'
            time.sleep(0.05)
    finally:
        op.close()
    stamps = [s for s, _ in received]
    lag_ms = [1e3 * (r - s) for s, r in received]
    assert all(b > a for a, b in zip(stamps, stamps[1:]))
    assert min(lag_ms) >= 0.0, f'a stamp {-min(lag_ms):.1f} ms after its reception'
    assert min(lag_ms[100:]) <= 5.0, 'the stamps lag their receptions: no convergence'


def test_rehastim2_through_the_bridge_zero_us_is_no_current(rig):
    r = rig(device='rehastim2')
    assert r.arm()[0]
    r.stream(200, 0.6)
    assert r.applied[-1] == 200.0
    r.stream(0, 0.4)
    assert r.applied[-1] == 0.0
    ok, text = r.node.stop()
    assert ok, text
    r.stream(200, 0.3)  # latched: ignored until stim/arm
    events = r.events_now()
    charged = [e for e in events['pulse'] if e['current_ma'] > 0]
    assert charged and {e['width_us'] for e in charged} == {200}
    applied = [e for e in events['command'] if e.get('msg') == 'APPLIED']
    last_200 = max(e['t_us'] for e in applied if e['value'] == 200)
    zero_t = min(e['t_us'] for e in applied if e['value'] == 0 and e['t_us'] > last_200)
    after = [e for e in events['pulse'] if e['t_us'] > zero_t + 25000]
    assert after and all(e['current_ma'] == 0 for e in after)  # 0 us: 0 mA, never 20 us
    assert 'stim/stop requested: stop: ok' in r.bridge.output()


def test_rehastim2_device_error_disarms_until_arm(rig):
    r = rig(device='rehastim2')
    assert r.arm()[0]
    r.stream(180, 0.4)
    r.device.popen.send_signal(signal.SIGUSR2)  # electrode error on the device
    r.bridge.wait_for(r'stimulation error ELECTRODE \(-2\): the device stopped', 5)
    r.stream(180, 1.0)  # the controller keeps publishing: nothing re-arms
    events = r.events_now()
    err_t = max(e['t_us'] for e in events['state'] if e['fault'] == 'ELECTRODE')
    assert not [e for e in events['pulse'] if e['t_us'] > err_t and e['current_ma'] > 0]
    assert r.applied[-1] == 0.0
    assert r.arm()[0]  # an explicit arm clears it


def test_rehastim2_through_the_bridge_refuses_to_arm_without_a_live_writer(rig):
    r = rig(device='rehastim2')
    ok, text = r.node.arm(True)  # nobody publishes stim/pulse_width
    assert not ok and text.startswith(NO_WRITER), text
    events = r.events_now()
    assert not [e for e in events.get('state', []) if e['state'] == 'ARMED']
    assert r.arm()[0]  # with a writer streaming 0 us: armed


needs_science_mode_4 = pytest.mark.skipif(
    sys.version_info < (3, 11) or importlib.util.find_spec('science_mode_4') is None,
    reason='science-mode-4 (Python >= 3.11) is not installed')
# These two tests are about 0 us, the stop latch and device errors, not the command
# timeout (test/link/test_p24.py measures that): a 0.3 s timeout keeps a stall of this
# test process's publisher on a loaded machine from disarming the bridge mid-test.
P24_TOLERANT = ('-p', 'command_timeout_s:=0.3')


@needs_science_mode_4
def test_p24_through_the_bridge_zero_us_is_no_current_and_stop_latches(rig):
    r = rig(device='p24', bridge_args=P24_TOLERANT)
    assert r.arm()[0]
    r.stream(200, 0.6)
    assert r.applied[-1] == 200.0
    r.stream(0, 0.4)
    assert r.applied[-1] == 0.0
    ok, text = r.node.stop()
    assert ok, text
    r.stream(200, 0.3)  # latched: ignored until stim/arm
    events = r.events_now()
    charged = [e for e in events['pulse'] if e['current_ma'] > 0]
    assert charged and {e['width_us'] for e in charged} == {200}
    applied = [e for e in events['command'] if e.get('msg') == 'APPLIED']
    last_200 = max(e['t_us'] for e in applied if e['value'] == 200)
    zero_t = min(e['t_us'] for e in applied if e['value'] == 0 and e['t_us'] > last_200)
    after = [e for e in events['pulse'] if e['t_us'] > zero_t + 25000]
    assert after and all(e['current_ma'] == 0 for e in after)  # 0 us: 0 mA, never 10 us
    stop_t = max(e['t_us'] for e in events['command'] if e.get('msg') == 'ML_STOP')
    assert not [e for e in events['command'] if e.get('msg') == 'ML_UPDATE'
                and e['t_us'] > stop_t]  # the latched stop: no update reaches the device
    assert 'stim/stop requested: stop: ok' in r.bridge.output()


@needs_science_mode_4
def test_p24_device_error_disarms_until_arm(rig):
    r = rig(device='p24', bridge_args=P24_TOLERANT)
    assert r.arm()[0]
    r.stream(180, 0.4)
    r.device.popen.send_signal(signal.SIGUSR2)  # electrode error on the wrist channel
    r.bridge.wait_for(r'the P24 reports ELECTRODE_ERROR on channel 1: it stopped', 5)
    r.stream(180, 1.0)  # the controller keeps publishing: nothing re-arms
    events = r.events_now()
    err_t = max(e['t_us'] for e in events['state'] if e['fault'] == 'ELECTRODE_ERROR')
    assert not [e for e in events['pulse'] if e['t_us'] > err_t and e['current_ma'] > 0]
    assert r.applied[-1] == 0.0
    assert r.arm()[0]  # an explicit arm clears it


def test_p24_without_science_mode_4_refuses_to_start_naming_the_package(procs, tmp_path):
    hidden = tmp_path / 'hide'
    (hidden / 'science_mode_4').mkdir(parents=True)
    (hidden / 'science_mode_4' / '__init__.py').write_text(
        "raise ImportError('hidden for this test')\n", encoding='utf-8')
    path = os.pathsep.join([str(hidden), os.environ.get('PYTHONPATH', '')])
    bridge = procs.start('bridge', ['stim_bridge', '--ros-args', '--params-file',
                                    str(_subject_file(tmp_path)), '-p', 'device:=p24',
                                    '-p', f'port:={tmp_path / "tty"}'],
                         env={'PYTHONPATH': path})
    assert bridge.wait_exit(30) == 2
    bridge.wait_for(r'device:=p24 needs the science-mode-4 package', 1)
    assert 'pip install science-mode-4' in bridge.output() or 'Python 3.11' in bridge.output()
