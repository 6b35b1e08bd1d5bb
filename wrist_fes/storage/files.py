# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""File-system helpers: free-space and permission checks, atomic text writes with fsync."""

import os
from pathlib import Path

from wrist_fes.errors import BagError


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
