# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The recorder node as a process: topics published here end up in an MCAP bag."""

import threading

from harness.waiting import wait_until
import pytest
import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rosbags.highlevel import AnyReader
from ruamel.yaml import YAML
from sensor_msgs.msg import Imu
from std_msgs.msg import Bool, Float64, String

from wrist_fes.storage import bag_format, bag_reader

TOPICS = 'topics:=[stim/pulse_width, wrist/angle, imu/data_raw, stim/armed, ' \
    '"test/text:std_msgs/msg/String"]'


class Source(Node):
    """Publishes numbered messages on the recorded topics at 100 Hz."""

    def __init__(self, context) -> None:
        super().__init__('source', context=context)
        self.pubs = {
            'stim/pulse_width': self.create_publisher(Float64, 'stim/pulse_width', 10),
            'wrist/angle': self.create_publisher(Float64, 'wrist/angle', 10),
            'imu/data_raw': self.create_publisher(Imu, 'imu/data_raw', 10),
            'stim/armed': self.create_publisher(Bool, 'stim/armed', 10),
            'test/text': self.create_publisher(String, 'test/text', 10),
        }
        self.n = 0
        self.running = False
        self.create_timer(0.01, self._publish)

    def _publish(self) -> None:
        if not self.running:
            return
        self.pubs['stim/pulse_width'].publish(Float64(data=float(self.n)))
        self.pubs['wrist/angle'].publish(Float64(data=0.5 * self.n))
        imu = Imu()
        imu.header.stamp.sec = self.n
        self.pubs['imu/data_raw'].publish(imu)
        self.pubs['stim/armed'].publish(Bool(data=self.n % 2 == 0))
        self.pubs['test/text'].publish(String(data=f'n={self.n}'))
        self.n += 1


@pytest.fixture
def source(ros_env):
    """Yield a publishing node spun in a thread of this process."""
    context = rclpy.Context()
    rclpy.init(context=context)
    executor = SingleThreadedExecutor(context=context)
    node = Source(context)
    executor.add_node(node)
    thread = threading.Thread(target=executor.spin, daemon=True)
    thread.start()
    try:
        yield node
    finally:
        executor.shutdown(timeout_sec=2.0)
        node.destroy_node()
        rclpy.try_shutdown(context=context)
        thread.join(timeout=5.0)


def _listed_messages(bag) -> int:
    meta = bag / 'metadata.yaml'
    if not meta.exists():
        return 0
    info = YAML(typ='safe').load(meta.read_text())['rosbag2_bagfile_information']
    return int(info['message_count'])


def _start(procs, source, bag):
    proc = procs.start('recorder', ['recorder', '--ros-args', '-p', f'output:={bag}',
                                    '-p', TOPICS, '-p', 'split_s:=1.0'])
    proc.wait_for('recording 5 topics', timeout=30)
    wait_until(lambda: all(source.count_subscribers(t) >= 1 for t in source.pubs), 20,
               'the recorder to subscribe')
    source.running = True
    return proc


@pytest.mark.ros
def test_recorded_topics_read_back_with_rosbags_after_sigint(procs, source, tmp_path):
    bag = tmp_path / 'rec'
    proc = _start(procs, source, bag)
    proc.wait_for('command topics .* drive the stimulator', timeout=5)
    wait_until(lambda: _listed_messages(bag) >= 250, 20, 'a closed file in metadata.yaml')
    proc.interrupt()
    assert proc.wait_exit(timeout=20) == 0, proc.output()[-2000:]
    assert 'Traceback' not in proc.output()
    with AnyReader([bag]) as reader:
        types = {c.topic: c.msgtype for c in reader.connections}
        assert types == {'/stim/pulse_width': bag_format.FLOAT64,
                         '/wrist/angle': bag_format.FLOAT64,
                         '/imu/data_raw': bag_format.IMU, '/stim/armed': bag_format.BOOL,
                         '/test/text': 'std_msgs/msg/String'}
        texts = [reader.deserialize(raw, c.msgtype).data
                 for c, _, raw in reader.messages() if c.topic == '/test/text']
        assert texts and all(t.startswith('n=') for t in texts)
    series = bag_reader.read_series([bag], ['stim/pulse_width', 'wrist/angle'])
    pw = series['stim/pulse_width'].values
    assert len(pw) >= 40
    first = int(pw[0])
    assert pw.tolist() == [float(v) for v in range(first, first + len(pw))], \
        'reliable command topic: every message, in order'
    assert (series['wrist/angle'].t_s[1:] >= series['wrist/angle'].t_s[:-1]).all()
    stamps = [m.header.stamp.sec for _, _, m in bag_reader.read_messages([bag], ['imu/data_raw'])]
    assert stamps == sorted(stamps) and len(stamps) >= 10
    assert len(bag_reader.bag_parts([bag])) >= 1


@pytest.mark.ros
def test_sigkill_keeps_every_closed_file_readable(procs, source, tmp_path):
    bag = tmp_path / 'rec'
    proc = _start(procs, source, bag)
    wait_until(lambda: _listed_messages(bag) >= 250, 20, 'a closed file in metadata.yaml')
    proc.kill9()
    listed = _listed_messages(bag)
    with AnyReader([bag]) as reader:
        assert reader.message_count == listed
        assert sum(1 for _ in reader.messages()) == listed


@pytest.mark.ros
def test_unknown_topic_without_a_type_is_refused(procs, tmp_path):
    proc = procs.start('recorder', ['recorder', '--ros-args', '-p', f'output:={tmp_path}/x',
                                    '-p', 'topics:=[wrist/angle, mystery]'])
    assert proc.wait_exit(timeout=30) == 2
    assert "'mystery' is not a known topic" in proc.output()
    assert not (tmp_path / 'x').exists()
