# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Reading rosbag2 bags (sqlite3 or MCAP, metadata v1-v9) through ``rosbags``.

Several bags are merged in time order; scalar topics come back as :class:`Series`
(times in s, values in the topic's unit). ``std_msgs/Float64`` has a direct CDR fast
path. :func:`bag_parts` lists the closed parts of a session bag written by
:class:`wrist_fes.storage.bag_writer.BagWriter`.
"""

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
import json
import os
from pathlib import Path
import struct
from typing import Any

import numpy as np
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag2 import ReaderError
from ruamel.yaml import YAML
from ruamel.yaml.error import YAMLError

from wrist_fes.errors import BagError, ConfigError
from wrist_fes.storage.bag_format import FLOAT64, PartInfo, PARTS_KEY, TIME_BASES, TYPESTORE


# A std_msgs/Float64 in CDR: 4-byte encapsulation header, then the float64 at
# offset 4 (CDR aligns relative to the end of the header).
_F64_LE = struct.Struct('<d')
_F64_BE = struct.Struct('>d')
_F64_CDR_SIZE = 12
_F64_OFFSET = 4


@dataclass(frozen=True)
class Series:
    """One scalar topic: times (s) and values (the topic's unit), both 1-D, same length."""

    t_s: np.ndarray
    values: np.ndarray

    def __len__(self) -> int:
        """Return the number of samples."""
        return int(self.t_s.size)


def _paths(bag_paths: Sequence[Path] | Path | str) -> list[Path]:
    """Return ``bag_paths`` as a non-empty list of Paths."""
    if isinstance(bag_paths, (str, os.PathLike)):
        paths = [Path(bag_paths)]
    else:
        paths = [Path(p) for p in bag_paths]
    if not paths:
        raise BagError('no bag given: need at least one bag path')
    return paths


def _unreadable(paths: Sequence[Path]) -> list[str]:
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


def bag_topics(bag_paths: Sequence[Path]) -> dict[str, str]:
    """
    Return ``{topic: msgtype}`` over all ``bag_paths``; names are absolute ('/wrist/angle').

    :raises BagError: if a bag cannot be read, or a topic has two types.
    """
    paths = _paths(bag_paths)
    reader = _open(paths)
    try:
        topics: dict[str, str] = {}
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
             topics: Sequence[str]) -> dict[str, list]:
    """
    Return ``{requested topic: its connections}``; 'a/b' and '/a/b' are the same topic.

    :raises BagError: naming the bags and every missing topic.
    """
    found: dict[str, list] = {t: [] for t in topics}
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


def _by_connection(found: Mapping[str, list]) -> dict[int, str]:
    """Return ``{id(connection): requested topic}``."""
    return {id(conn): topic for topic, conns in found.items() for conn in conns}


def read_messages(bag_paths: Sequence[Path],
                  topics: Sequence[str]) -> Iterator[tuple[str, int, Any]]:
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


def _iterate(reader: AnyReader, found: Mapping[str, list]) -> Iterator[tuple[str, int, Any]]:
    """Yield deserialized messages, closing the reader at the end."""
    names = _by_connection(found)
    connections = [conn for conns in found.values() for conn in conns]
    try:
        for conn, t_ns, raw in reader.messages(connections=connections):
            yield names[id(conn)], int(t_ns), reader.deserialize(raw, conn.msgtype)
    finally:
        reader.close()


def float64_from_cdr(raw: bytes) -> float | None:
    """Return the value of a CDR-serialized std_msgs/Float64, or None if not that layout."""
    if len(raw) != _F64_CDR_SIZE:
        return None
    if raw[1] == 1:  # CDR_LE
        return _F64_LE.unpack_from(raw, _F64_OFFSET)[0]
    if raw[1] == 0:  # CDR_BE
        return _F64_BE.unpack_from(raw, _F64_OFFSET)[0]
    return None


def read_series(bag_paths: Sequence[Path], topics: Sequence[str],
                time: str = 'receive') -> dict[str, Series]:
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
        times: dict[str, list[int]] = {t: [] for t in topics}
        values: dict[str, list[float]] = {t: [] for t in topics}
        for conn, t_ns, raw in reader.messages(connections=connections):
            value = float64_from_cdr(raw)
            if value is None:
                value = float(reader.deserialize(raw, FLOAT64).data)  # type: ignore[attr-defined]
            times[names[id(conn)]].append(t_ns)
            values[names[id(conn)]].append(value)
    finally:
        reader.close()
    starts = [ts[0] for ts in times.values() if ts]
    origin = min(starts) if (time == 'relative' and starts) else 0
    return {t: Series(t_s=(np.asarray(times[t], dtype=np.int64) - origin) * 1e-9,
                      values=np.asarray(values[t], dtype=float)) for t in topics}


def _load_metadata(bag: Path) -> dict | None:
    """Return a bag directory's rosbag2_bagfile_information, or None for a single file."""
    meta = bag / 'metadata.yaml'
    if not bag.is_dir():
        return None
    try:
        return YAML(typ='safe').load(meta.read_text(encoding='utf-8'))[
            'rosbag2_bagfile_information']
    except (OSError, KeyError, TypeError, YAMLError) as err:
        raise BagError(f'bag {bag}: cannot read {meta}: {err}') from err


def custom_data(bag: Path) -> dict[str, str]:
    """
    Return the custom data of a bag's metadata (empty for a single file or none recorded).

    :raises BagError: if its metadata.yaml cannot be read.
    """
    info = _load_metadata(Path(bag))
    data = (info or {}).get('custom_data') or {}
    return {str(k): str(v) for k, v in data.items()} if isinstance(data, dict) else {}


def bag_parts(bag_paths: Sequence[Path]) -> tuple[PartInfo, ...]:
    """
    Return every closed file (part) of ``bag_paths``, in time order.

    Session bags written by :class:`BagWriter` carry each part's label and
    exclusion flag in metadata custom_data; other bags (``ros2 bag record``)
    give one part per listed file, labelled ``''``, not excluded.

    :raises BagError: if a bag or its metadata.yaml cannot be read.
    """
    parts: list[PartInfo] = []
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
