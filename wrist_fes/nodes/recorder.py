# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The ``recorder`` node: records topics to a rosbag2 MCAP bag without rosbag2.

For installs without ``ros2 bag`` (the pip wheels): each topic of ``topics``
is subscribed with its type (the system's topics are known; others are given
as ``name:pkg/msg/Type``) and written as raw CDR with its receive time
(ns) through :class:`wrist_fes.storage.bag_writer.BagWriter`. Every ``split_s`` the
open file is closed and metadata.yaml rewritten, so a SIGKILL loses at most
the last ``split_s``; SIGINT/SIGTERM close the bag cleanly. The bag is
readable by ``ros2 bag info/play`` and rosbags. Replaying a bag that holds
``stim/pulse_width`` would drive the stimulator: see docs/recording.md.
"""

from datetime import datetime
import importlib
from pathlib import Path
import sys

from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data, QoSProfile

from wrist_fes.errors import ConfigError
from wrist_fes.nodes import conversions, topics
from wrist_fes.nodes.params import declare, ParamSpec
from wrist_fes.nodes.runtime import run_node
from wrist_fes.storage import bag_writer, files

# topic -> (message class, sensor stream: best-effort subscription)
KNOWN_TOPICS: dict[str, tuple[type, bool]] = {
    t.name: (t.msg_type, t.sensor) for t in topics.TOPICS}
COMMAND_TOPICS = tuple(t.name for t in topics.COMMANDS)
RELIABLE = QoSProfile(depth=100)
PARAMETERS = (
    ParamSpec('output', 'str', doc="bag folder to create (must not exist); '' gives "
              'record_<date_time> in the data folder ($WRIST_FES_RUNS, else '
              '$ROS_HOME/wrist_fes/runs, else ~/.ros/wrist_fes/runs)', default='',
              pattern=r'.*'),
    ParamSpec('topics', 'str[]', doc="topics to record: 'name' (known types) or "
              "'name:pkg/msg/Type'", default=list(KNOWN_TOPICS)),
    ParamSpec('split_s', 'float', 0.0, 3600.0, 's', 'close a file and rewrite metadata.yaml '
              'this often (0: one file at the end; else at least 1)', default=60.0),
)


def msgtype_of(cls: type) -> str:
    """Return the rosbag2 type name of an rclpy message class ('std_msgs/msg/Float64')."""
    return f'{cls.__module__.split(".")[0]}/msg/{cls.__name__}'


def message_class(msgtype: str) -> type:
    """
    Import the rclpy class of ``pkg/msg/Type``.

    :raises ConfigError: if the type cannot be imported.
    """
    parts = msgtype.split('/')
    if len(parts) != 3 or parts[1] != 'msg':
        raise ConfigError(f'message type {msgtype!r} is not of the form pkg/msg/Type')
    try:
        return getattr(importlib.import_module(f'{parts[0]}.msg'), parts[2])
    except (ImportError, AttributeError) as err:
        raise ConfigError(f'message type {msgtype!r} cannot be imported: {err}') from err


def parse_topics(specs: list[str]) -> list[tuple[str, type, bool]]:
    """
    Return (topic, message class, sensor stream) per spec 'name' or 'name:pkg/msg/Type'.

    :raises ConfigError: naming an unknown topic without a type, and the known ones.
    """
    result = []
    for spec in specs:
        name, _, msgtype = spec.strip().partition(':')
        key = name.lstrip('/')
        if msgtype:
            result.append((name, message_class(msgtype), False))
        elif key in KNOWN_TOPICS:
            cls, sensor = KNOWN_TOPICS[key]
            result.append((name, cls, sensor))
        else:
            raise ConfigError(f'parameter topics: {spec!r} is not a known topic; give its '
                              f'type as name:pkg/msg/Type or use one of '
                              f'{", ".join(KNOWN_TOPICS)}')
    if not result:
        raise ConfigError('parameter topics is empty: allowed a list of one or more topics')
    return result


class _TopicSink:
    """A raw subscription's callback: hands the CDR bytes to the recorder."""

    def __init__(self, recorder: 'Recorder') -> None:
        self.recorder = recorder
        self.topic = ''

    def __call__(self, raw: bytes) -> None:
        self.recorder.record(self.topic, raw)


class Recorder(Node):
    """Subscribes to topics and writes them to an MCAP session bag."""

    def __init__(self) -> None:
        super().__init__('recorder')
        p = declare(self, PARAMETERS)
        output, split_s = p.text('output'), p.number('split_s')
        if 0.0 < split_s < 1.0:
            raise ConfigError(f'parameter split_s={split_s!r} is out of range: allowed 0 '
                              'or 1 to 3600 s')
        recorded = parse_topics(p.texts('topics'))
        path = Path(output).expanduser() if output else (
            files.runs_dir() / f'record_{datetime.now().strftime("%Y%m%d_%H%M%S")}')
        files.check_writable(path.parent, 0)
        self.writer = bag_writer.BagWriter(path, custom_data={'wrist_fes.recorder': 'v1'})
        self.count = 0
        names = []
        for name, cls, sensor in recorded:
            sink = _TopicSink(self)
            sub = self.create_subscription(cls, name, sink, qos_profile_sensor_data
                                           if sensor else RELIABLE, raw=True)
            sink.topic = sub.topic_name  # fully resolved: '/wrist/angle'
            self.writer.add_topic(sink.topic, msgtype_of(cls))
            names.append(sink.topic)
        if split_s:
            self.create_timer(split_s, self._split)
        self.path = path
        self._names = names
        self._diag_pub = topics.publisher(self, topics.DIAGNOSTICS)
        self.create_timer(1.0, self._publish_diagnostics)
        self.get_logger().info(f'recording {len(names)} topics to {path}: {", ".join(names)}')
        commands = [n for n in names if n.lstrip('/') in COMMAND_TOPICS]
        if commands:
            self.get_logger().warning(
                f'this bag holds command topics ({", ".join(commands)}): `ros2 bag play` '
                'would publish them and drive the stimulator. Play it with --topics '
                '(leaving them out) or --remap /stim/pulse_width:=/replay/stim/pulse_width; '
                'the bridge refuses commands while two publishers are on stim/pulse_width.')

    def record(self, topic: str, raw: bytes) -> None:
        """Write one serialized message with its receive time."""
        self.writer.write(topic, self.get_clock().now().nanoseconds, raw)
        self.count += 1

    def _publish_diagnostics(self) -> None:
        """Publish where the bag goes and how much it holds (``recorder: bag``)."""
        values = {'path': str(self.path.resolve()), 'messages': self.count,
                  'files_closed': self.writer.parts_closed, 'topics': len(self._names)}
        self._diag_pub.publish(conversions.diagnostic_array_msg(
            self.get_clock().now().to_msg(),
            [('recorder: bag', 'recorder', 'OK', f'recording to {values["path"]}', values)]))

    def _split(self) -> None:
        part = self.writer.close_part()
        if part is not None:
            self.get_logger().debug(f'closed {part.file} ({part.message_count} messages)')

    def close(self) -> None:
        """Close the open file and write metadata.yaml."""
        self.writer.close()
        self.get_logger().info(f'bag closed: {self.path} ({self.count} messages, '
                               f'{self.writer.parts_closed} file(s))')


def main(args=None) -> int:
    """Run the recorder node; return its exit code (wrist_fes.nodes.runtime)."""
    # The bag needs no ROS to be closed: safe_exit closes it, then the node goes.
    return run_node(Recorder, 'recorder', args, safe_exit=Recorder.close)


if __name__ == '__main__':
    sys.exit(main())
