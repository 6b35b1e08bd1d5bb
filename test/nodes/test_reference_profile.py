# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The reference_profile node as a process: play, preview, progress, pause, stop, bad profiles.

The test process listens to ``wrist/reference``, ``wrist/reference_preview`` and the
progress topic, publishes ``stim/armed`` and calls the services and ``set_parameters``.
"""

from collections.abc import Callable
import json
import time

import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.node import Node
from std_msgs.msg import Bool, Float64, Float64MultiArray, String
from std_srvs.srv import Trigger

from wrist_fes.nodes.conversions import preview_from_msg
from wrist_fes.storage.subject import paper_subject, write_subject

S1 = paper_subject('S1')
LIMIT = S1['safety.angle_max_deg']
RAMP = {'kind': 'ramp', 'start_deg': 0.0, 'end_deg': LIMIT + 20.0, 'duration_s': 2.0}


class Bench(Node):
    """Records what the node publishes; calls its services."""

    def __init__(self) -> None:
        super().__init__('reference_profile_test_bench')
        self.references: list[tuple[float, float]] = []
        self.previews: list = []
        self.progress: list = []
        self.profiles: list[str] = []
        self.armed_pub = self.create_publisher(Bool, 'stim/armed', 10)
        self.create_subscription(Float64, 'wrist/reference', self._on_ref, 100)
        self.create_subscription(Float64MultiArray, 'wrist/reference_preview',
                                 lambda m: self.previews.append(m), 100)
        self.create_subscription(Float64MultiArray, 'reference_profile/progress',
                                 lambda m: self.progress.append(m), 100)
        self.create_subscription(String, 'reference_profile/profile',
                                 lambda m: self.profiles.append(m.data), 10)
        self.clients_ = {name: self.create_client(Trigger, f'reference_profile/{name}')
                         for name in ('start', 'pause', 'stop')}
        self.params = self.create_client(SetParameters, 'reference_profile/set_parameters')

    def _on_ref(self, msg: Float64) -> None:
        self.references.append((time.monotonic(), msg.data))

    def spin_until(self, done: Callable[[], bool], timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not done():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            rclpy.spin_once(self, timeout_sec=0.01)

    def call(self, name: str):
        client = self.clients_[name]
        assert client.wait_for_service(timeout_sec=10.0)
        future = client.call_async(Trigger.Request())
        self.spin_until(future.done, 10.0, f'reference_profile/{name}')
        return future.result()

    def set_profile(self, text: str):
        assert self.params.wait_for_service(timeout_sec=10.0)
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=text)
        future = self.params.call_async(SetParameters.Request(
            parameters=[Parameter(name='profile', value=value)]))
        self.spin_until(future.done, 10.0, 'set_parameters profile')
        return future.result().results[0]

    def since(self, t: float) -> list[float]:
        return [v for when, v in self.references if when > t]


@pytest.fixture
def bench(rclpy_nodes):
    rclpy_nodes.append(Bench())
    return rclpy_nodes[-1]


def _start(procs, tmp_path, profile=RAMP, extra=()):
    subject = write_subject(tmp_path / 'S1.yaml', S1)
    path = tmp_path / 'profile.json'
    path.write_text(json.dumps(profile))
    proc = procs.start('reference_profile', [
        'reference_profile', '--ros-args', '--params-file', str(subject), '-p',
        f'profile_file:={path}', *extra])
    proc.wait_for(r'reference_profile: angle_max')
    return proc


@pytest.mark.ros
def test_plays_clamped_at_the_control_rate_with_preview_and_ends_at_zero(procs, tmp_path,
                                                                         bench):
    proc = _start(procs, tmp_path)
    assert 'clamped to [0, safety.angle_max_deg' in proc.wait_for(r'clamped.*')[0]
    bench.spin_until(lambda: bench.profiles, 5.0, 'the profile topic')
    info = json.loads(bench.profiles[-1])
    assert info['profile'] == RAMP and info['peak_deg'] == LIMIT
    assert not bench.references, 'published before start'
    started = time.monotonic()
    answer = bench.call('start')
    assert answer.success and 'started ramp profile of 2.00 s' in answer.message
    bench.spin_until(lambda: any(v == 0.0 for v in bench.since(started + 1.5)), 10.0,
                     'the closing 0 deg')
    values = bench.since(started)
    assert max(values) == LIMIT and min(values) >= 0.0 and values[-1] == 0.0
    assert 80 <= len(values) <= 120, f'{len(values)} references in a 2 s profile at 50 Hz'
    preview = preview_from_msg(bench.previews[len(bench.previews) // 2], 0.0)
    assert preview is not None and len(preview.values_deg) == 26
    assert all(0.0 <= v <= LIMIT for v in preview.values_deg)
    labels = bench.progress[-1].layout.dim[0].label.split(',')
    assert labels[:3] == ['state', 'elapsed_s', 'duration_s']
    bench.spin_until(lambda: bench.progress[-1].data[0] == 3.0, 5.0, 'progress: done')


@pytest.mark.ros
def test_a_disarm_pauses_a_profile_started_before_any_armed_message(procs, tmp_path, bench):
    slow = {'kind': 'ramp', 'start_deg': 0.0, 'end_deg': 40.0, 'duration_s': 20.0}
    _start(procs, tmp_path, slow)
    bench.spin_until(lambda: bench.armed_pub.get_subscription_count() >= 1, 10.0, 'stim/armed')
    assert bench.call('start').success  # the node has not heard stim/armed yet
    bench.spin_until(lambda: len(bench.references) > 20, 5.0, 'references')
    bench.armed_pub.publish(Bool(data=False))  # the bridge's 2 Hz state: not armed
    bench.spin_until(lambda: bench.progress and bench.progress[-1].data[0] == 2.0, 5.0,
                     'paused on "not armed" (before: ran on, it had never seen armed true)')


@pytest.mark.ros
def test_pause_holds_stop_sends_zero_and_a_disarm_pauses(procs, tmp_path, bench):
    slow = {'kind': 'ramp', 'start_deg': 0.0, 'end_deg': 40.0, 'duration_s': 20.0}
    _start(procs, tmp_path, slow)
    bench.spin_until(lambda: bench.armed_pub.get_subscription_count() >= 1, 10.0, 'stim/armed')
    bench.armed_pub.publish(Bool(data=True))
    assert bench.call('start').success
    bench.spin_until(lambda: len(bench.references) > 20, 5.0, 'references')
    assert bench.call('pause').success
    paused = time.monotonic()
    bench.spin_until(lambda: len(bench.since(paused + 0.2)) >= 10, 5.0, 'held references')
    held = bench.since(paused + 0.2)
    assert max(held) - min(held) == 0.0 and held[0] > 0.0
    assert 'resumed' in bench.call('start').message
    bench.spin_until(lambda: len(bench.since(time.monotonic() - 0.3)) >= 10, 5.0, 'moving')
    bench.armed_pub.publish(Bool(data=False))
    bench.spin_until(lambda: bench.progress and bench.progress[-1].data[0] == 2.0, 5.0,
                     'paused on disarm')
    stopped = time.monotonic()
    assert 'reference 0 deg' in bench.call('stop').message
    bench.spin_until(lambda: 0.0 in bench.since(stopped), 5.0, 'the 0 deg after stop')
    time.sleep(0.2)
    rclpy.spin_once(bench, timeout_sec=0.1)
    assert bench.since(stopped)[-1] == 0.0
    assert not bench.call('pause').success


@pytest.mark.ros
def test_live_profile_changes_are_checked(procs, tmp_path, bench):
    _start(procs, tmp_path)
    bad = bench.set_profile('{"kind": "sine", "offset_deg": 30, "amplitude_deg": 5, '
                            '"frequency_hz": 9, "duration_s": 10}')
    assert not bad.successful and 'frequency_hz=9' in bad.reason
    assert not bench.set_profile('not json').successful
    good = bench.set_profile(json.dumps({'kind': 'step', 'angle_deg': 10.0, 'duration_s': 5.0}))
    assert good.successful, good.reason
    assert bench.call('start').success
    busy = bench.set_profile(json.dumps(RAMP))
    assert not busy.successful and 'stop it before' in busy.reason


@pytest.mark.ros
@pytest.mark.parametrize('profile, message', [
    ({'kind': 'repeat', 'task': {'kind': 'step', 'angle_deg': 5, 'duration_s': 1},
      'repetitions': 0}, 'repetitions'),
    ({'kind': 'csv', 'path': 'missing.csv'}, 'cannot be read'),
])
def test_a_bad_profile_at_start_exits_2_before_anything_moves(procs, tmp_path, profile,
                                                              message):
    subject = write_subject(tmp_path / 'S1.yaml', S1)
    path = tmp_path / 'profile.json'
    path.write_text(json.dumps(profile))
    proc = procs.start('reference_profile', [
        'reference_profile', '--ros-args', '--params-file', str(subject), '-p',
        f'profile_file:={path}'])
    assert proc.wait_exit(timeout=30) == 2
    assert message in proc.output() and 'not started, no stimulation sent' in proc.output()


@pytest.mark.ros
def test_the_subject_limit_is_required(procs, tmp_path):
    proc = procs.start('reference_profile', ['reference_profile'])
    assert proc.wait_exit(timeout=30) == 2
    assert 'required parameter safety.angle_max_deg is missing' in proc.output()
