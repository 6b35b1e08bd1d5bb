# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
File-system helpers: the data folder, free-space and permission checks, atomic writes.

Session data (identification sessions, recorder bags) go to :func:`runs_dir` unless a
node is given a folder: ``$WRIST_FES_RUNS`` if set, else ``$ROS_HOME/wrist_fes/runs``,
else ``~/.ros/wrist_fes/runs`` (beside ROS's own ``~/.ros/log``), never the current
directory of whoever started the node.
"""

import os
from pathlib import Path

from wrist_fes.errors import BagError


RUNS_ENV = 'WRIST_FES_RUNS'


def runs_dir() -> Path:
    """Return the default folder of session data (see the module docstring), absolute."""
    chosen = os.environ.get(RUNS_ENV, '').strip()
    if chosen:
        return Path(chosen).expanduser().resolve()
    ros_home = os.environ.get('ROS_HOME', '').strip()
    base = Path(ros_home).expanduser() if ros_home else Path.home() / '.ros'
    return (base / 'wrist_fes' / 'runs').resolve()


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


def write_atomic(path: Path, text: str) -> None:
    """Replace ``path`` by ``text`` atomically (temp file, fsync, os.replace)."""
    tmp = path.with_name(path.name + '.tmp')
    with open(tmp, 'w', encoding='utf-8') as handle:
        handle.write(text)
        handle.flush()
        os.fsync(handle.fileno())
    os.replace(tmp, path)
    _fsync_dir(path.parent)
