# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
rosbag2 reading and writing through the pure-Python ``rosbags`` library.

Reading works on any bag that rosbags reads (sqlite3 or MCAP, rosbag2
metadata versions up to 9, ``ros2 bag record`` or this module's writer);
several bags are merged in time order. Writing makes a *session bag*: one
rosbag2 directory whose metadata.yaml lists one MCAP file per closed part
(a split bag). A part (an identification trial, or a recorder chunk) is
written in ``.partial/<name>/`` and moved next to metadata.yaml only when
it is closed, and metadata.yaml is then replaced atomically. A process
killed with SIGKILL therefore leaves a bag that lists every closed part and
nothing half-written. No ROS installation is needed (never imports rclpy).
Times are integer nanoseconds (``t_ns``) or float seconds (``t_s``).
"""

from dataclasses import dataclass
from io import StringIO
import json
import os
from pathlib import Path
import shutil
import struct
from typing import Any, Dict, Iterator, List, Mapping, Optional, Sequence, Tuple, Union

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness
from rosbags.interfaces import QosReliability, QosTime
from rosbags.rosbag2 import ReaderError, StoragePlugin, Writer, WriterError
from rosbags.typesys import get_typestore, Stores
from ruamel.yaml import YAML
from ruamel.yaml.error import YAMLError

from wrist_fes.core.errors import BagError, ConfigError

FLOAT64 = 'std_msgs/msg/Float64'
BOOL = 'std_msgs/msg/Bool'
IMU = 'sensor_msgs/msg/Imu'
JOINT_STATE = 'sensor_msgs/msg/JointState'
FLOAT64_MULTI_ARRAY = 'std_msgs/msg/Float64MultiArray'
DIAGNOSTIC_ARRAY = 'diagnostic_msgs/msg/DiagnosticArray'

BAG_VERSION = 8  # rosbag2 metadata v8: v9's QoS list does not parse on Humble
PARTS_KEY = 'wrist_fes.parts'  # custom_data key: JSON list of PartInfo fields
PARTIAL_DIR = '.partial'
TIME_BASES = ('receive', 'relative')

TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)

# A std_msgs/Float64 in CDR: 4-byte encapsulation header, then the float64 at
# offset 4 (CDR aligns relative to the end of the header).
_F64_LE = struct.Struct('<d')
_F64_BE = struct.Struct('>d')
_F64_CDR_SIZE = 12
_F64_OFFSET = 4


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
class Series:
    """One scalar topic: times (s) and values (the topic's unit), both 1-D, same length."""

    t_s: np.ndarray
    values: np.ndarray

    def __len__(self) -> int:
        """Return the number of samples."""
        return int(self.t_s.size)


@dataclass(frozen=True)
class PartInfo:
    """
    One closed file (part) of a bag: an identification trial or a recorder chunk.

    ``start_ns``/``end_ns`` are the first and last message times (ns since the
    epoch, receive time); ``excluded`` marks a part that analyses must skip
    (e.g. a trial whose angle never rose: electrode off), ``reason`` says why.
    """

    bag: Path
    file: str
    index: int
    label: str
    start_ns: int
    end_ns: int
    message_count: int
    excluded: bool = False
    reason: str = ''

    @property
    def start_s(self) -> float:
        """Return the first message time (s since the epoch)."""
        return self.start_ns * 1e-9

    @property
    def end_s(self) -> float:
        """Return the last message time (s since the epoch)."""
        return self.end_ns * 1e-9


# --------------------------------------------------------------------------- reading

def _paths(bag_paths: Union[Sequence[Path], Path, str]) -> List[Path]:
    """Return ``bag_paths`` as a non-empty list of Paths."""
    if isinstance(bag_paths, (str, os.PathLike)):
        bag_paths = [bag_paths]
    paths = [Path(p) for p in bag_paths]
    if not paths:
        raise BagError('no bag given: need at least one bag path')
    return paths


def _unreadable(paths: Sequence[Path]) -> List[str]:
    """Return one 'path: why' line per bag that rosbags cannot open."""
    problems = []
    for path in paths:
        try:
            with AnyReader([path], default_typestore=TYPESTORE):
                pass
        except (AnyReaderError, ReaderError, OSError, ValueError, KeyError) as err:
            problems.append(f'{path}: {err}')
    return problems


def _open(paths: Sequence[Path]) -> AnyReader:
    """
    Open ``paths`` as one time-ordered reader.

    :raises BagError: naming every bag that cannot be read and why.
    """
    reader = AnyReader(list(paths), default_typestore=TYPESTORE) if all(
        p.exists() for p in paths) else None
    if reader is not None:
        try:
            reader.open()
            return reader
        except (AnyReaderError, ReaderError, OSError, ValueError, KeyError):
            pass
    problems = _unreadable(paths) or [f'{", ".join(map(str, paths))}: cannot be read together']
    raise BagError('unreadable bag(s): ' + '; '.join(problems))


def bag_topics(bag_paths: Sequence[Path]) -> Dict[str, str]:
    """
    Return ``{topic: msgtype}`` over all ``bag_paths``; names are absolute ('/wrist/angle').

    :raises BagError: if a bag cannot be read, or a topic has two types.
    """
    paths = _paths(bag_paths)
    reader = _open(paths)
    try:
        topics: Dict[str, str] = {}
        for conn in reader.connections:
            name = absolute(conn.topic)
            if topics.setdefault(name, conn.msgtype) != conn.msgtype:
                raise BagError(f'topic {name} has two types in {paths}: '
                               f'{topics[name]} and {conn.msgtype}')
        return topics
    finally:
        reader.close()


def absolute(topic: str) -> str:
    """Return ``topic`` with a leading '/' (how rosbag2 stores topic names)."""
    return topic if topic.startswith('/') else '/' + topic


def _require(reader: AnyReader, paths: Sequence[Path],
             topics: Sequence[str]) -> Dict[str, list]:
    """
    Return ``{requested topic: its connections}``; 'a/b' and '/a/b' are the same topic.

    :raises BagError: naming the bags and every missing topic.
    """
    found: Dict[str, list] = {t: [] for t in topics}
    by_name = {absolute(t): t for t in topics}
    for conn in reader.connections:
        requested = by_name.get(absolute(conn.topic))
        if requested is not None:
            found[requested].append(conn)
    missing = [t for t, conns in found.items() if not conns]
    if missing:
        present = sorted({absolute(c.topic) for c in reader.connections})
        raise BagError(f'bag(s) {", ".join(map(str, paths))} lack topic(s) '
                       f'{", ".join(missing)} (present: {", ".join(present) or "none"})')
    return found


def _by_connection(found: Mapping[str, list]) -> Dict[int, str]:
    """Return ``{id(connection): requested topic}``."""
    return {id(conn): topic for topic, conns in found.items() for conn in conns}


def read_messages(bag_paths: Sequence[Path],
                  topics: Sequence[str]) -> Iterator[Tuple[str, int, Any]]:
    """
    Yield ``(topic, t_ns, message)`` of ``topics`` from all bags, in receive-time order.

    ``topic`` is spelled as requested ('wrist/angle' also finds '/wrist/angle');
    ``message`` is a rosbags typestore object (fields as in the .msg file:
    ``msg.data``, ``msg.header.stamp.sec``, ``msg.linear_acceleration.x``...).

    :raises BagError: if a bag cannot be read or lacks one of ``topics``
        (raised before the first message is yielded).
    """
    paths = _paths(bag_paths)
    reader = _open(paths)
    try:
        found = _require(reader, paths, topics)
    except BagError:
        reader.close()
        raise
    return _iterate(reader, found)


def _iterate(reader: AnyReader, found: Mapping[str, list]) -> Iterator[Tuple[str, int, Any]]:
    """Yield deserialized messages, closing the reader at the end."""
    names = _by_connection(found)
    connections = [conn for conns in found.values() for conn in conns]
    try:
        for conn, t_ns, raw in reader.messages(connections=connections):
            yield names[id(conn)], int(t_ns), reader.deserialize(raw, conn.msgtype)
    finally:
        reader.close()


def float64_from_cdr(raw: bytes) -> Optional[float]:
    """Return the value of a CDR-serialized std_msgs/Float64, or None if not that layout."""
    if len(raw) != _F64_CDR_SIZE:
        return None
    if raw[1] == 1:  # CDR_LE
        return _F64_LE.unpack_from(raw, _F64_OFFSET)[0]
    if raw[1] == 0:  # CDR_BE
        return _F64_BE.unpack_from(raw, _F64_OFFSET)[0]
    return None


def read_series(bag_paths: Sequence[Path], topics: Sequence[str],
                time: str = 'receive') -> Dict[str, Series]:
    """
    Read std_msgs/Float64 ``topics`` from all bags into :class:`Series`.

    :param bag_paths: rosbag2 bags (directories, or .mcap / .db3 files); their
        messages are merged in receive-time order.
    :param topics: Float64 topic names (e.g. ``wrist/angle`` in deg).
    :param time: ``'receive'``: t_s is the bag's receive time in s since the
        epoch; ``'relative'``: s since the earliest message of the returned
        series.
    :returns: ``{topic: Series}`` for every requested topic (possibly empty).
    :raises BagError: naming the bags and every missing topic, unreadable
        bags, or a topic that is not std_msgs/msg/Float64.
    :raises ConfigError: if ``time`` is not one of 'receive', 'relative'.
    """
    if time not in TIME_BASES:
        raise ConfigError(f'time base {time!r} is not allowed: one of {", ".join(TIME_BASES)}')
    paths = _paths(bag_paths)
    reader = _open(paths)
    try:
        found = _require(reader, paths, topics)
        names = _by_connection(found)
        connections = [conn for conns in found.values() for conn in conns]
        wrong = sorted({f'{c.topic} ({c.msgtype})' for c in connections if c.msgtype != FLOAT64})
        if wrong:
            raise BagError(f'read_series reads only {FLOAT64}; in {", ".join(map(str, paths))} '
                           f'these are not: {", ".join(wrong)}')
        times: Dict[str, List[int]] = {t: [] for t in topics}
        values: Dict[str, List[float]] = {t: [] for t in topics}
        for conn, t_ns, raw in reader.messages(connections=connections):
            value = float64_from_cdr(raw)
            if value is None:
                value = float(reader.deserialize(raw, FLOAT64).data)
            times[names[id(conn)]].append(t_ns)
            values[names[id(conn)]].append(value)
    finally:
        reader.close()
    starts = [ts[0] for ts in times.values() if ts]
    origin = min(starts) if (time == 'relative' and starts) else 0
    return {t: Series(t_s=(np.asarray(times[t], dtype=np.int64) - origin) * 1e-9,
                      values=np.asarray(values[t], dtype=float)) for t in topics}


def _load_metadata(bag: Path) -> Optional[dict]:
    """Return a bag directory's rosbag2_bagfile_information, or None for a single file."""
    meta = bag / 'metadata.yaml'
    if not bag.is_dir():
        return None
    try:
        return YAML(typ='safe').load(meta.read_text(encoding='utf-8'))[
            'rosbag2_bagfile_information']
    except (OSError, KeyError, TypeError, YAMLError) as err:
        raise BagError(f'bag {bag}: cannot read {meta}: {err}') from err


def bag_parts(bag_paths: Sequence[Path]) -> Tuple[PartInfo, ...]:
    """
    Return every closed file (part) of ``bag_paths``, in time order.

    Session bags written by :class:`BagWriter` carry each part's label and
    exclusion flag in metadata custom_data; other bags (``ros2 bag record``)
    give one part per listed file, labelled ``''``, not excluded.

    :raises BagError: if a bag or its metadata.yaml cannot be read.
    """
    parts: List[PartInfo] = []
    for bag in _paths(bag_paths):
        info = _load_metadata(bag)
        if info is None or not info.get('files'):  # a single file, or metadata before v5
            if info is not None and not info.get('relative_file_paths'):
                continue  # a bag with no closed file yet
            reader = _open([bag])
            try:
                if reader.message_count:
                    parts.append(PartInfo(bag, bag.name, 0, '', reader.start_time,
                                          reader.end_time - 1, reader.message_count))
            finally:
                reader.close()
            continue
        try:
            notes = {n['file']: n for n in json.loads((info.get('custom_data') or {}).get(
                PARTS_KEY, '[]'))}
            for index, entry in enumerate(info['files']):
                name = Path(entry['path']).name
                note = notes.get(name, {})
                start = int(entry['starting_time']['nanoseconds_since_epoch'])
                parts.append(PartInfo(bag, name, index, note.get('label', ''), start,
                                      start + int(entry['duration']['nanoseconds']),
                                      int(entry['message_count']),
                                      bool(note.get('excluded', False)), note.get('reason', '')))
        except (KeyError, TypeError, ValueError) as err:
            raise BagError(f'bag {bag}: malformed metadata.yaml: {err!r}') from err
    return tuple(sorted(parts, key=lambda p: (p.start_ns, str(p.bag), p.index)))


# --------------------------------------------------------------------------- messages

def _time(t_ns: int) -> Any:
    """Return a builtin_interfaces/Time for ``t_ns`` (ns >= 0)."""
    cls = TYPESTORE.types['builtin_interfaces/msg/Time']
    return cls(sec=int(t_ns) // 1_000_000_000, nanosec=int(t_ns) % 1_000_000_000)


def float64(value: float) -> Any:
    """Return a typestore std_msgs/Float64 holding ``value``."""
    return TYPESTORE.types[FLOAT64](data=float(value))


def bool_msg(value: bool) -> Any:
    """Return a typestore std_msgs/Bool holding ``value``."""
    return TYPESTORE.types[BOOL](data=bool(value))


def imu(stamp_ns: int, accel: Sequence[float], gyro: Sequence[float],
        frame_id: str = 'imu') -> Any:
    """
    Return a typestore sensor_msgs/Imu without orientation (covariance[0] = -1).

    :param stamp_ns: header stamp (ns since the epoch).
    :param accel: linear acceleration x, y, z (m/s^2).
    :param gyro: angular velocity x, y, z (rad/s).
    """
    types = TYPESTORE.types
    vec = types['geometry_msgs/msg/Vector3']
    header = types['std_msgs/msg/Header'](stamp=_time(stamp_ns), frame_id=frame_id)
    orientation_cov = np.zeros(9)
    orientation_cov[0] = -1.0
    return types[IMU](header=header,
                      orientation=types['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0,
                                                                        w=1.0),
                      orientation_covariance=orientation_cov,
                      angular_velocity=vec(x=float(gyro[0]), y=float(gyro[1]),
                                           z=float(gyro[2])),
                      angular_velocity_covariance=np.zeros(9),
                      linear_acceleration=vec(x=float(accel[0]), y=float(accel[1]),
                                              z=float(accel[2])),
                      linear_acceleration_covariance=np.zeros(9))


def serialize(message: Any) -> bytes:
    """Return the CDR bytes of a typestore message (what rosbag2 stores)."""
    return bytes(TYPESTORE.serialize_cdr(message, message.__msgtype__))


# --------------------------------------------------------------------------- writing

def check_writable(directory: Path, min_free_bytes: int) -> None:
    """
    Make sure a bag can be written in ``directory`` (created if missing).

    :param directory: the output folder.
    :param min_free_bytes: free space required on its file system (bytes).
    :raises BagError: naming the folder if it cannot be created or written,
        or if it has less than ``min_free_bytes`` free (both in MB).
    """
    directory = Path(directory)
    try:
        directory.mkdir(parents=True, exist_ok=True)
        probe = directory / f'.write_probe_{os.getpid()}'
        with open(probe, 'wb') as handle:
            handle.write(b'wrist_fes')
            handle.flush()
            os.fsync(handle.fileno())
        probe.unlink()
    except OSError as err:
        raise BagError(f'output folder {directory} is not writable: '
                       f'{err.strerror or err}') from err
    stat = os.statvfs(directory)
    free = stat.f_bavail * stat.f_frsize
    if free < min_free_bytes:
        raise BagError(f'output folder {directory} has {free / 1e6:.1f} MB free, '
                       f'less than the {min_free_bytes / 1e6:.1f} MB required')


def _fsync_dir(directory: Path) -> None:
    """Flush a directory entry to disk (best effort)."""
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def _write_atomic(path: Path, text: str) -> None:
    """Replace ``path`` by ``text`` atomically (temp file, fsync, os.replace)."""
    tmp = path.with_name(path.name + '.tmp')
    with open(tmp, 'w', encoding='utf-8') as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)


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

    def __init__(self, path: Path, custom_data: Optional[Mapping[str, str]] = None) -> None:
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
        self._topics: Dict[str, _Topic] = {}
        self._files: List[dict] = []
        self._notes: List[dict] = []
        self._closed_topics: Dict[Tuple[str, str], dict] = {}
        self._writer: Optional[Writer] = None
        self._connections: Dict[str, Any] = {}
        self._part_dir: Optional[Path] = None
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
            writer = Writer(part_dir, version=BAG_VERSION, storage_plugin=StoragePlugin.MCAP)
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
        data = message if isinstance(message, (bytes, bytearray, memoryview)) \
            else serialize(message)
        try:
            self._writer.write(self._connections[topic], int(t_ns), data)
        except WriterError as err:
            raise BagError(f'bag {self.path}: cannot write {topic}: {err}') from err

    def close_part(self, label: str = '', excluded: bool = False,
                   reason: str = '') -> Optional[PartInfo]:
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

    def abort_part(self) -> None:
        """Drop the open part (its data are discarded; metadata.yaml is unchanged)."""
        writer, part_dir = self._writer, self._part_dir
        self._writer, self._part_dir = None, None
        if writer is not None:
            writer.abort()
        if part_dir is not None:
            shutil.rmtree(part_dir, ignore_errors=True)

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
        _write_atomic(self.path / 'metadata.yaml', stream.getvalue())
