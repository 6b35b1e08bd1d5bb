# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The crash-safe session bag writer: one rosbag2 directory, one MCAP file per closed part.

A part (an identification trial, a recorder chunk) is written in ``.partial/<name>/``
and moved beside ``metadata.yaml`` only when it is closed; ``metadata.yaml`` is then
replaced atomically. A process killed with SIGKILL leaves a bag that lists every closed
part and nothing half-written.
"""

from collections.abc import Mapping
from dataclasses import dataclass
from io import StringIO
import json
import os
from pathlib import Path
import shutil
from typing import Any

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability
from rosbags.interfaces import QosTime
from rosbags.rosbag2 import StoragePlugin, Writer, WriterError
from ruamel.yaml import YAML

from wrist_fes.errors import BagError
from wrist_fes.storage.bag_format import BAG_VERSION, PARTIAL_DIR, PartInfo, PARTS_KEY, TYPESTORE
from wrist_fes.storage.bag_messages import serialize
from wrist_fes.storage.bag_reader import absolute
from wrist_fes.storage.files import write_atomic


def _qos(reliability: QosReliability) -> Qos:
    """Return a keep-last-10, volatile QoS profile with the given reliability."""
    infinite = QosTime(sec=0, nsec=0)
    return Qos(history=QosHistory.KEEP_LAST, depth=10, reliability=reliability,
               durability=QosDurability.VOLATILE, deadline=infinite, lifespan=infinite,
               liveliness=QosLiveliness.AUTOMATIC, liveliness_lease_duration=infinite,
               avoid_ros_namespace_conventions=False)


RELIABLE_QOS = _qos(QosReliability.RELIABLE)
BEST_EFFORT_QOS = _qos(QosReliability.BEST_EFFORT)


@dataclass(frozen=True)
class _Topic:
    """A topic registered with the writer."""

    name: str
    msgtype: str
    qos: Qos


class BagWriter:
    """
    A crash-safe rosbag2 MCAP session bag: one closed MCAP file per part.

    Usage: ``add_topic`` for every topic, then ``write`` messages; a part is
    opened by the first write (or :meth:`open_part`) and closed by
    :meth:`close_part`, which moves its file into the bag and atomically
    rewrites metadata.yaml. :meth:`close` closes the open part (if any).
    metadata.yaml exists from the start, so the bag is readable (possibly
    empty) at any moment; a part in progress lives in ``.partial/`` and is
    not listed until closed.
    """

    def __init__(self, path: Path, custom_data: Mapping[str, str] | None = None) -> None:
        """
        Create the bag directory ``path`` and write its (empty) metadata.yaml.

        :raises BagError: if ``path`` exists already or cannot be created.
        """
        self.path = Path(path)
        try:
            self.path.mkdir(parents=True, exist_ok=False)
        except FileExistsError as err:
            raise BagError(f'bag {self.path} exists already: choose a new output path') from err
        except OSError as err:
            raise BagError(f'bag {self.path} cannot be created: {err.strerror or err}') from err
        self._custom = {str(k): str(v) for k, v in (custom_data or {}).items()}
        self._topics: dict[str, _Topic] = {}
        self._files: list[dict] = []
        self._notes: list[dict] = []
        self._closed_topics: dict[tuple[str, str], dict] = {}
        self._writer: Writer | None = None
        self._connections: dict[str, Any] = {}
        self._part_dir: Path | None = None
        self._closed = False
        self._write_metadata()

    # ---- topics and parts

    @property
    def part_open(self) -> bool:
        """Return True while a part is being written."""
        return self._writer is not None

    @property
    def parts_closed(self) -> int:
        """Return the number of closed parts listed in metadata.yaml."""
        return len(self._files)

    def add_topic(self, topic: str, msgtype: str, reliable: bool = True) -> None:
        """
        Register ``topic`` of ``msgtype`` (e.g. 'std_msgs/msg/Float64').

        The bag stores the absolute name ('/wrist/angle'), as rosbag2 does;
        :meth:`write` accepts either spelling. ``reliable`` sets the offered
        QoS recorded for ``ros2 bag play``.

        :raises BagError: if the type is unknown or the topic has another type.
        """
        if msgtype not in TYPESTORE.types:
            raise BagError(f'message type {msgtype!r} of topic {topic} is not in the '
                           'ROS 2 Humble typestore')
        topic = absolute(topic)
        known = self._topics.get(topic)
        if known is not None:
            if known.msgtype != msgtype:
                raise BagError(f'topic {topic} is registered as {known.msgtype}, not {msgtype}')
            return
        self._topics[topic] = _Topic(topic, msgtype, RELIABLE_QOS if reliable else BEST_EFFORT_QOS)
        if self._writer is not None:
            self._connect(self._topics[topic])

    def _connect(self, topic: _Topic) -> None:
        """Add ``topic`` to the open part."""
        assert self._writer is not None
        self._connections[topic.name] = self._writer.add_connection(
            topic.name, topic.msgtype, typestore=TYPESTORE, offered_qos_profiles=[topic.qos])

    def _part_name(self) -> str:
        """Return the stem of the next part's file (rosbag2 split naming)."""
        return f'{self.path.name}_{len(self._files)}'

    def open_part(self) -> None:
        """
        Start a new part (no-op if one is open).

        :raises BagError: if the writer is closed or the part cannot be created.
        """
        if self._closed:
            raise BagError(f'bag {self.path} is closed')
        if self._writer is not None:
            return
        part_dir = self.path / PARTIAL_DIR / self._part_name()
        if part_dir.exists():
            shutil.rmtree(part_dir)
        part_dir.parent.mkdir(exist_ok=True)
        try:
            writer = Writer(part_dir, version=BAG_VERSION,  # type: ignore[arg-type]
                            storage_plugin=StoragePlugin.MCAP)
            writer.open()
        except (WriterError, OSError) as err:
            raise BagError(f'bag {self.path}: cannot open part {part_dir}: {err}') from err
        self._writer, self._part_dir = writer, part_dir
        self._connections = {}
        for topic in self._topics.values():
            self._connect(topic)

    def write(self, topic: str, t_ns: int, message: Any) -> None:
        """
        Write one message (receive time ``t_ns``, ns since the epoch) to the open part.

        :param message: raw CDR bytes (e.g. rclpy.serialization.serialize_message
            output or a raw subscription's payload) or a typestore message.
        :raises BagError: if the topic was not added or the writer is closed.
        """
        topic = absolute(topic)
        if topic not in self._topics:
            raise BagError(f'topic {topic} was not added to bag {self.path} '
                           f'(added: {", ".join(sorted(self._topics)) or "none"})')
        if self._writer is None:
            self.open_part()
        assert self._writer is not None
        data = bytes(message) if isinstance(message, (bytes, bytearray, memoryview)) \
            else serialize(message)
        try:
            self._writer.write(self._connections[topic], int(t_ns), data)
        except WriterError as err:
            raise BagError(f'bag {self.path}: cannot write {topic}: {err}') from err

    def close_part(self, label: str = '', excluded: bool = False,
                   reason: str = '') -> PartInfo | None:
        """
        Close the open part, move its MCAP into the bag, rewrite metadata.yaml.

        :param label: e.g. 'trial 3'.
        :param excluded: True if analyses must skip this part (e.g. electrode off).
        :param reason: why it is excluded.
        :returns: the closed part, or None if no part was open.
        :raises BagError: if the part cannot be closed or moved.
        """
        writer, part_dir = self._writer, self._part_dir
        if writer is None or part_dir is None:
            return None
        self._writer, self._part_dir = None, None
        try:
            writer.close()
            part_meta = YAML(typ='safe').load(
                (part_dir / 'metadata.yaml').read_text(encoding='utf-8'))[
                'rosbag2_bagfile_information']
            source = part_dir / part_meta['relative_file_paths'][0]
            with open(source, 'rb') as handle:
                os.fsync(handle.fileno())
            target = self.path / source.name
            os.replace(source, target)
        except (WriterError, OSError, KeyError, IndexError, TypeError) as err:
            raise BagError(f'bag {self.path}: cannot close part {part_dir}: {err}') from err
        shutil.rmtree(part_dir, ignore_errors=True)
        entry = dict(part_meta['files'][0])
        entry['path'] = target.name
        self._files.append(entry)
        for item in part_meta['topics_with_message_count']:
            meta = item['topic_metadata']
            known = self._closed_topics.setdefault(
                (meta['name'], meta['type']), {'topic_metadata': meta, 'message_count': 0})
            known['message_count'] += int(item['message_count'])
        note = {'file': target.name, 'label': str(label), 'excluded': bool(excluded),
                'reason': str(reason)}
        self._notes.append(note)
        self._write_metadata()
        start = int(entry['starting_time']['nanoseconds_since_epoch'])
        if not entry['message_count']:
            start = 0
        return PartInfo(self.path, target.name, len(self._files) - 1, note['label'], start,
                        start + int(entry['duration']['nanoseconds']),
                        int(entry['message_count']), note['excluded'], note['reason'])

    def close(self) -> None:
        """Close the open part (if any) and the bag; idempotent."""
        if self._closed:
            return
        try:
            self.close_part()
        finally:
            self._closed = True
            partial = self.path / PARTIAL_DIR
            if partial.is_dir() and not any(partial.iterdir()):
                partial.rmdir()

    def __enter__(self) -> 'BagWriter':
        """Return self (the bag is already created)."""
        return self

    def __exit__(self, *exc: object) -> None:
        """Close the bag (also on an exception)."""
        self.close()

    # ---- metadata

    def _write_metadata(self) -> None:
        """Rewrite metadata.yaml (rosbag2 v8) listing every closed part."""
        files = self._files
        nonempty = [f for f in files if f['message_count']]
        start = min((int(f['starting_time']['nanoseconds_since_epoch']) for f in nonempty),
                    default=0)
        end = max((int(f['starting_time']['nanoseconds_since_epoch'])
                   + int(f['duration']['nanoseconds']) for f in nonempty), default=0)
        custom = dict(self._custom)
        custom[PARTS_KEY] = json.dumps(self._notes)
        info = {
            'version': BAG_VERSION,
            'storage_identifier': 'mcap',
            'relative_file_paths': [f['path'] for f in files],
            'duration': {'nanoseconds': max(0, end - start)},
            'starting_time': {'nanoseconds_since_epoch': start},
            'message_count': sum(int(f['message_count']) for f in files),
            'topics_with_message_count': list(self._closed_topics.values()),
            'compression_format': '',
            'compression_mode': '',
            'files': files,
            'custom_data': custom,
            'ros_distro': 'rosbags',
        }
        yaml = YAML(typ='safe')
        yaml.default_flow_style = False
        stream = StringIO()
        yaml.dump({'rosbag2_bagfile_information': info}, stream)
        write_atomic(self.path / 'metadata.yaml', stream.getvalue())
