# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The identification node as a process, against a fake stim_bridge in the test.

The fake offers ``stim/arm`` and ``stim/stop``, records every command it gets,
and publishes ``wrist/angle`` (0.5 deg per us of pulse width while armed),
``stim/applied_pulse_width``, ``imu/data_raw`` and ``stim/armed`` at 100 Hz.
"""

import threading
import time

from harness.waiting import wait_until
import numpy as np
import pytest
from rcl_interfaces.msg import ParameterType
from rcl_interfaces.srv import DescribeParameters
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from sensor_msgs.msg import Imu
from std_msgs.msg import Bool, Float64
from std_srvs.srv import SetBool, Trigger

from wrist_fes.identification.ramp import ramp_profile
from wrist_fes.storage import bag_format, bag_reader

PEAK_US = 30.0
FAST = ['-p', 'rest_s:=0.5', '-p', f'peak_us:={PEAK_US}', '-p', 'step_us:=1.0',
        '-p', 'baseline_s:=0.3', '-p', 'min_free_mb:=1', '-p', 'fit:=false',
        '-p', 'wait_timeout_s:=30.0', '-p', 'feedback_timeout_s:=2.0',  # 2 s: a loaded CI
        '-p', 'stimulation.amplitude_ma:=25.0', '-p', 'stimulation.frequency_hz:=50.0',
        '-p', 'excitation_trials:=0']


class FakeBridge(Node):
    """Stands in for stim_bridge + angle_filter; records what the node sends."""

    def __init__(self, context, flat_trials=(), silent_above_us=None,
                 disarm_above_us=None) -> None:
        super().__init__('stim_bridge', context=context)
        self.lock = threading.Lock()
        self.armed = False
        self.pw = 0.0
        self.arms = 0
        self.flat_trials = set(flat_trials)
        self.silent_above_us = silent_above_us
        self.silent = False
        self.disarm_above_us = disarm_above_us
        self.commands: list[tuple[float, float, bool]] = []  # (t, us, armed when received)
        self.arm_requests: list[tuple[float, bool]] = []
        self.stops = 0
        self.create_subscription(Float64, 'stim/pulse_width', self._on_command, 10)
        self.create_service(SetBool, 'stim/arm', self._on_arm)
        self.create_service(Trigger, 'stim/stop', self._on_stop)
        self.angle_pub = self.create_publisher(Float64, 'wrist/angle', 10)
        self.applied_pub = self.create_publisher(Float64, 'stim/applied_pulse_width', 10)
        self.imu_pub = self.create_publisher(Imu, 'imu/data_raw', 10)
        self.armed_pub = self.create_publisher(Bool, 'stim/armed', 10)
        self.create_timer(0.01, self._publish)

    def _on_command(self, msg: Float64) -> None:
        with self.lock:
            self.pw = msg.data if self.armed else 0.0
            self.commands.append((time.monotonic(), msg.data, self.armed))
            if self.silent_above_us is not None and msg.data >= self.silent_above_us:
                self.silent = True
            disarm = self.armed and self.disarm_above_us is not None \
                and msg.data >= self.disarm_above_us
            if disarm:  # as the real bridge does on its own timeout or a device fault
                self.armed, self.pw, self.disarm_above_us = False, 0.0, None
        if disarm:
            self.armed_pub.publish(Bool(data=False))

    def _on_arm(self, request, response):
        with self.lock:
            self.arm_requests.append((time.monotonic(), bool(request.data)))
            self.armed = bool(request.data)
            self.arms += int(self.armed)
            if not self.armed:
                self.pw = 0.0
        self.armed_pub.publish(Bool(data=self.armed))
        response.success, response.message = True, 'ok'
        return response

    def _on_stop(self, request, response):
        with self.lock:
            self.stops += 1
            self.armed, self.pw = False, 0.0
        response.success, response.message = True, 'stopped'
        return response

    def _publish(self) -> None:
        with self.lock:
            pw = self.pw if self.armed else 0.0
            flat = self.arms in self.flat_trials
            silent = self.silent
        if not silent:
            self.angle_pub.publish(Float64(data=1.0 + (0.0 if flat else 0.5 * pw)))
        self.applied_pub.publish(Float64(data=pw))
        imu = Imu()
        imu.linear_acceleration.z = 9.81
        self.imu_pub.publish(imu)
        self.armed_pub.publish(Bool(data=self.armed))

    def snapshot(self):
        """Return copies of the commands and arm requests so far."""
        with self.lock:
            return list(self.commands), list(self.arm_requests)


@pytest.fixture
def bridge_factory(ros_env):
    """Start fake bridges in this process (after ros_env isolated the domain)."""
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    thread = threading.Thread(target=executor.spin, daemon=True)
    started = []

    def start(**kwargs) -> FakeBridge:
        bridge = FakeBridge(context, **kwargs)
        executor.add_node(bridge)
        if not started:
            thread.start()
        started.append(bridge)
        return bridge

    try:
        yield start
    finally:
        executor.shutdown(timeout_sec=2.0)
        for bridge in started:
            bridge.destroy_node()
        rclpy.try_shutdown(context=context)
        thread.join(timeout=5.0)


def _session_bag(tmp_path):
    bags = sorted((tmp_path / 'out').glob('*/bag'))
    assert len(bags) == 1, f'expected one session bag, found {bags}'
    return bags[0]


def _armed_ramp(commands, trial_windows):
    """Return, per arm window, the commands received while armed, zeros trimmed."""
    runs = []
    for t0, t1 in trial_windows:
        values = np.array([us for t, us, armed in commands if armed and t0 <= t <= t1])
        nonzero = np.flatnonzero(values)
        runs.append(values[nonzero[0]:nonzero[-1] + 1] if nonzero.size else values[:0])
    return runs


def _windows(arm_requests):
    starts = [t for t, on in arm_requests if on]
    ends = [t for t, on in arm_requests if not on]
    return list(zip(starts, ends))


@pytest.mark.ros
def test_session_records_two_trials_follows_the_ramp_and_disarms_between(
        procs, bridge_factory, tmp_path):
    bridge = bridge_factory(flat_trials={2})
    node = procs.start('identification', ['identification', '--ros-args', *FAST,
                                          '-p', 'trials:=2', '-p', f'output_dir:={tmp_path}/out',
                                          '-p', 'subject_id:=T1'])
    assert node.wait_exit(timeout=60) == 0, node.output()[-3000:]
    commands, arm_requests = bridge.snapshot()
    assert [on for _, on in arm_requests] == [True, False, True, False]
    assert all(us == 0.0 for _, us, armed in commands if not armed), \
        'a non-zero pulse width was sent while disarmed'
    profile = ramp_profile(PEAK_US, 1.0)
    runs = _armed_ramp(commands, _windows(arm_requests))
    for run in runs:
        np.testing.assert_array_equal(run, profile[1:-1])
    bag = _session_bag(tmp_path)
    parts = bag_reader.bag_parts([bag])
    assert [p.label for p in parts] == ['trial 1', 'trial 2']
    assert [p.excluded for p in parts] == [False, True]
    assert 'electrode off' in parts[1].reason
    series = bag_reader.read_series([bag], ['stim/pulse_width', 'wrist/angle',
                                            'stim/applied_pulse_width'])
    sent = series['stim/pulse_width']
    in_trial_1 = sent.values[(sent.t_s >= parts[0].start_s) & (sent.t_s <= parts[0].end_s)]
    nonzero = np.flatnonzero(in_trial_1)
    np.testing.assert_array_equal(in_trial_1[nonzero[0]:nonzero[-1] + 1], profile[1:-1])
    ticks = np.diff(sent.t_s[(sent.t_s >= parts[0].start_s) & (sent.t_s <= parts[0].end_s)])
    assert 0.015 < np.median(ticks) < 0.025, 'one ramp step per 20 ms tick at 50 Hz'
    angle = series['wrist/angle'].values
    assert angle.max() == pytest.approx(1.0 + 0.5 * PEAK_US, abs=1.0)
    assert len(series['stim/applied_pulse_width']) > 0
    imu = list(bag_reader.read_messages([bag], ['imu/data_raw']))
    assert imu and imu[0][2].linear_acceleration.z == pytest.approx(9.81)
    assert 'trial 2/2 ramp' in node.output()
    assert 'FLAGGED' in node.output()


@pytest.mark.ros
def test_sigkill_during_trial_2_keeps_trial_1_readable(procs, bridge_factory, tmp_path):
    bridge = bridge_factory()
    node = procs.start('identification', ['identification', '--ros-args', *FAST,
                                          '-p', 'trials:=2', '-p', f'output_dir:={tmp_path}/out'])

    def in_trial_2_ramp() -> bool:
        commands, arms = bridge.snapshot()
        return bridge.arms == 2 and any(armed and us >= 5 for t, us, armed in commands
                                        if t > arms[-1][0])

    wait_until(in_trial_2_ramp, 40, 'the ramp of trial 2')
    node.kill9()
    bag = _session_bag(tmp_path)
    parts = bag_reader.bag_parts([bag])
    assert [p.label for p in parts] == ['trial 1']
    angle = bag_reader.read_series([bag], ['wrist/angle'])['wrist/angle']
    assert angle.t_s[-1] <= parts[0].end_s
    assert angle.values.max() > 10.0
    assert any((bag / bag_format.PARTIAL_DIR).iterdir()), 'trial 2 was in progress'


@pytest.mark.ros
def test_unwritable_output_dir_fails_before_any_arm_request(procs, bridge_factory, tmp_path):
    bridge = bridge_factory()
    blocker = tmp_path / 'a_file'
    blocker.write_text('not a folder')
    node = procs.start('identification', ['identification', '--ros-args', *FAST,
                                          '-p', f'output_dir:={blocker}/out'])
    code = node.wait_exit(timeout=30)
    assert code != 0
    assert f'{blocker}/out is not writable' in node.output()
    assert bridge.snapshot()[1] == [], 'no stim/arm request may be sent'


@pytest.mark.ros
def test_lost_feedback_sends_zero_and_disarms_then_fails(procs, bridge_factory, tmp_path):
    bridge = bridge_factory(silent_above_us=10.0)
    node = procs.start('identification', ['identification', '--ros-args', *FAST,
                                          '-p', 'trials:=2', '-p', f'output_dir:={tmp_path}/out',
                                          '-p', 'feedback_timeout_s:=0.3'])
    code = node.wait_exit(timeout=40)
    assert code != 0
    commands, arm_requests = bridge.snapshot()
    assert [on for _, on in arm_requests] == [True, False]
    last_nonzero = max(t for t, us, _ in commands if us > 0)
    assert any(us == 0.0 for t, us, _ in commands if last_nonzero < t <= arm_requests[1][0]), \
        '0 us must be sent before the disarm request'
    assert max(us for _, us, _ in commands) < PEAK_US
    assert 'lost feedback' in node.output() and 'limit 0.3 s' in node.output()
    parts = bag_reader.bag_parts([_session_bag(tmp_path)])
    assert len(parts) == 1 and parts[0].excluded and 'aborted' in parts[0].reason


@pytest.mark.ros
def test_start_service_then_sigint_mid_ramp_stops_safely(procs, bridge_factory, tmp_path):
    bridge = bridge_factory()
    node = procs.start('identification', ['identification', '--ros-args', *FAST,
                                          '-p', 'autostart:=false', '-p', 'trials:=2',
                                          '-p', f'output_dir:={tmp_path}/out'])
    node.wait_for('call identification/start', timeout=30)
    assert bridge.snapshot()[1] == [], 'autostart:=false must wait for the start service'
    client = bridge.create_client(Trigger, 'identification/start')
    assert client.wait_for_service(timeout_sec=10)
    answer = client.call_async(Trigger.Request())
    wait_until(answer.done, 10, 'the start service answer')
    assert answer.result().success
    wait_until(lambda: any(us >= 5 for _, us, _ in bridge.snapshot()[0]), 20, 'the ramp')
    node.interrupt()
    assert node.wait_exit(timeout=20) != 0
    commands, arm_requests = bridge.snapshot()
    assert [on for _, on in arm_requests] == [True, False]
    assert commands[-1][1] == 0.0
    assert 'ABORTED' in node.output() and 'SIGINT' in node.output()


@pytest.mark.ros
def test_publisher_is_released_when_the_session_ends(procs, bridge_factory, tmp_path):
    bridge = bridge_factory()
    node = procs.start('identification', ['identification', '--ros-args', *FAST,
                                          '-p', 'trials:=1', '-p', 'exit_when_done:=false',
                                          '-p', f'output_dir:={tmp_path}/out'])
    wait_until(lambda: bridge.count_publishers('stim/pulse_width') == 1, 20, 'the publisher')
    node.wait_for('session done', timeout=30)
    wait_until(lambda: bridge.count_publishers('stim/pulse_width') == 0, 10,
               'the node to destroy its stim/pulse_width publisher')
    assert node.popen.poll() is None, 'exit_when_done:=false keeps the node running'
    node.interrupt()
    assert node.wait_exit(timeout=20) == 0


@pytest.mark.ros
def test_excitation_after_the_ramps_then_the_fit_writes_the_subject_file(
        procs, bridge_factory, tmp_path):
    bridge = bridge_factory()
    node = procs.start('identification', ['identification', '--ros-args', *FAST,
                                          '-p', 'trials:=2', '-p', 'fit:=true',
                                          '-p', 'excitation_trials:=1', '-p', 'excitation_s:=2.0',
                                          '-p', f'output_dir:={tmp_path}/out',
                                          '-p', 'subject_id:=T2'])
    assert node.wait_exit(timeout=90) == 0, node.output()[-3000:]
    bag = _session_bag(tmp_path)
    assert [p.label for p in bag_reader.bag_parts([bag])] == ['trial 1', 'trial 2',
                                                              'excitation 1']
    commands, arm_requests = bridge.snapshot()
    assert [on for _, on in arm_requests] == [True, False] * 3
    steps = _armed_ramp(commands, _windows(arm_requests))[2]
    assert steps.size >= 90 and 2 <= len(set(steps)) <= 3, 'steps among the levels'
    assert 0.0 < steps.min() and steps.max() < PEAK_US
    session = bag.parent
    subject_file = session / 'T2.yaml'
    assert subject_file.is_file()
    assert f'subject parameter file written: {subject_file}' in node.output()
    text = subject_file.read_text()
    assert 'T2' in text and 'delay_s:' in text and 'damping_ratio:' in text


@pytest.mark.ros
def test_bridge_disarming_by_itself_mid_ramp_aborts_the_session(procs, bridge_factory,
                                                                tmp_path):
    bridge = bridge_factory(disarm_above_us=12.0)
    node = procs.start('identification', ['identification', '--ros-args', *FAST,
                                          '-p', 'trials:=2', '-p', f'output_dir:={tmp_path}/out'])
    assert node.wait_exit(timeout=40) != 0
    assert 'stim/armed went false' in node.output()
    commands, arm_requests = bridge.snapshot()
    assert [on for _, on in arm_requests] == [True, False], 'no second trial, one disarm'
    assert commands[-1][1] == 0.0


@pytest.mark.ros
def test_parameters_show_their_ranges_and_a_bad_start_value_exits_2(
        procs, bridge_factory, tmp_path):
    bridge = bridge_factory()
    node = procs.start('identification', ['identification', '--ros-args', *FAST,
                                          '-p', 'autostart:=false',
                                          '-p', f'output_dir:={tmp_path}/out'])
    node.wait_for('call identification/start', timeout=30)
    client = bridge.create_client(DescribeParameters, 'identification/describe_parameters')
    assert client.wait_for_service(timeout_sec=10)
    answer = client.call_async(DescribeParameters.Request(
        names=['excitation_trials', 'excitation_high', 'peak_us']))
    wait_until(answer.done, 10, 'the describe_parameters answer')
    trials, high, peak = answer.result().descriptors
    assert trials.type == ParameterType.PARAMETER_INTEGER and trials.read_only
    assert (trials.integer_range[0].from_value, trials.integer_range[0].to_value) == (0, 10)
    assert 'allowed (0, 1]' in high.description
    assert (peak.floating_point_range[0].from_value, peak.floating_point_range[0].to_value) \
        == (0.0, 350.0) and 'allowed (0, 350] us' in peak.description
    node.interrupt()
    assert node.wait_exit(timeout=20) == 0
    for args, text in ((['-p', 'trials:=0'], 'trials=0 is out of range: allowed 1 to 100'),
                       (['-p', 'peak_us:=20.0', '-p', 'step_us:=40.0'],
                        'step_us=40.0 is out of range: allowed above 0 up to peak_us=20.0'),
                       (['-p', 'excitation_low:=0.7', '-p', 'excitation_high:=0.5'],
                        'excitation_low=0.7 and excitation_high=0.5 are out of range')):
        bad = procs.start('identification', ['identification', '--ros-args', *FAST, *args,
                                             '-p', f'output_dir:={tmp_path}/out'])
        assert bad.wait_exit(timeout=30) == 2, bad.output()[-2000:]
        assert 'bad parameter: ' in bad.output() and text in bad.output()
        assert 'Traceback' not in bad.output()
    assert not any(on for _, on in bridge.snapshot()[1]), 'never armed'
