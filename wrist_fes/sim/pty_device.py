# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The virtual device's transport: a pseudo-terminal port, line noise, and the JSON event log.

:class:`PtyPort` serves the simulated stimulator on a pty whose slave a symlink names
(the host opens it as a serial port); :class:`LineNoise` injects garbage and bit flips;
:class:`EventLog` writes one JSON line per device event (pulses, state changes) for
the benchmarks and tests.
"""

import fcntl
import json
import os
from pathlib import Path
import struct
import termios
import time
import tty
from typing import IO

import numpy as np

from wrist_fes.errors import LinkError


DEFAULT_LINK = '/tmp/wrist_fes/ttyVFES0'
EVENT_FLUSH_S = 0.05
MAX_BACKLOG_BYTES = 512  # ~0.2 s of output unread by the host: discarded like UART bytes
_INT = struct.Struct('i')
READY = 'virtual device ready: {link} -> {slave}'


class EventLog:
    """JSON-lines writer of device events, flushed at least every 50 ms."""

    def __init__(self, handle: IO[str] | None) -> None:
        self._handle = handle
        self._last_flush = time.monotonic()
        self._dirty = False

    def __call__(self, kind: str, t_us: int, **fields) -> None:
        """Write one event as ``{"kind": ..., "t_us": ..., **fields}``."""
        if self._handle is None:
            return
        self._handle.write(json.dumps({'kind': kind, 't_us': t_us, **fields}) + '\n')
        self._dirty = True

    def maybe_flush(self, now: float, force: bool = False) -> None:
        """Flush if dirty and 50 ms have passed (or ``force``)."""
        if self._handle is not None and self._dirty and (
                force or now - self._last_flush >= EVENT_FLUSH_S):
            self._handle.flush()
            self._dirty = False
            self._last_flush = now


class LineNoise:
    """
    Corrupt the outgoing stream, seeded.

    Bit flips hit the frames themselves (each bit flips with probability
    ``bitflip_rate``). Garbage bytes go into the stream between frames: random
    bursts, each closed by the frame delimiter (0x00 in protocol v1, the stop byte
    0x0F in ScienceMode2), placed at random frame boundaries, so they make up
    ``garbage_fraction`` of all bytes sent and show up at the host as bad frames
    without destroying the real ones.
    """

    def __init__(self, garbage_fraction: float, bitflip_rate: float, seed: int,
                 delimiter: int = 0) -> None:
        self._garbage = garbage_fraction
        self._flip = bitflip_rate
        self._delimiter = delimiter
        self._rng = np.random.default_rng([int(seed), 0xBAD, delimiter])

    def apply(self, data: bytes) -> bytes:
        """Return ``data`` (whole frames) with bits flipped and garbage inserted."""
        if not data or (self._garbage == 0.0 and self._flip == 0.0):
            return data
        out = bytearray(data)
        if self._flip > 0.0:
            flips = int(self._rng.binomial(8 * len(out), self._flip))
            for bit in self._rng.integers(0, 8 * len(out), flips):
                out[bit // 8] ^= 1 << int(bit % 8)
        if self._garbage > 0.0:
            count = int(self._rng.poisson(len(out) * self._garbage / (1.0 - self._garbage)))
            if count:
                out = self._insert_bursts(out, count)
        return bytes(out)

    def _insert_bursts(self, data: bytearray, count: int) -> bytearray:
        delimiter = bytes((self._delimiter,))
        frames = bytes(data).split(delimiter)
        tail = frames.pop()  # b'' when data ends with a delimiter
        bursts: dict = {}
        for slot in self._rng.integers(0, len(frames) + 1, count):
            bursts[int(slot)] = bursts.get(int(slot), 0) + 1
        out = bytearray()
        for slot in range(len(frames) + 1):
            size = bursts.get(slot, 0)
            if size:
                junk = bytearray(self._rng.integers(0, 256, size, dtype=np.uint8).tobytes())
                junk[-1] = self._delimiter
                out += junk
            if slot < len(frames):
                out += frames[slot] + delimiter
        return out + tail


class DelayLine:
    """
    Hold outgoing bytes for a transport delay: ``latency_s`` plus a seeded jitter.

    Each chunk is released ``latency_s + U(0, jitter_s)`` after it was pushed, and
    never before the chunk ahead of it (a serial line keeps the order). Time is
    passed in (s, any monotonic clock).
    """

    def __init__(self, latency_s: float, jitter_s: float, seed: int) -> None:
        self._latency = float(latency_s)
        self._jitter = float(jitter_s)
        self._rng = np.random.default_rng([int(seed), 0xDE1A])
        self._queue: list = []  # [release time s, bytes], release times non-decreasing

    @property
    def active(self) -> bool:
        """Return True if the line delays anything."""
        return self._latency > 0.0 or self._jitter > 0.0

    def push(self, data: bytes, now_s: float) -> None:
        """Queue ``data`` produced at ``now_s``."""
        if not data:
            return
        release = now_s + self._latency + float(self._rng.uniform(0.0, self._jitter))
        if self._queue:
            release = max(release, self._queue[-1][0])
        self._queue.append([release, data])

    def pop_due(self, now_s: float) -> bytes:
        """Return the bytes whose release time has come, in order."""
        out = bytearray()
        while self._queue and self._queue[0][0] <= now_s:
            out += self._queue.pop(0)[1]
        return bytes(out)

    def next_due_s(self) -> float | None:
        """Return the release time of the next chunk, if any."""
        return self._queue[0][0] if self._queue else None


class PtyPort:
    """A pty whose slave is published through a symlink; the slave fd stays open."""

    def __init__(self, link: Path) -> None:
        self.link = link
        self.master: int | None = None
        self._slave: int | None = None
        self.slave_name = ''

    def publish(self) -> str:
        """
        Open a new pty, point the link at it and return the slave's path.

        :raises LinkError: if the pty or the symlink cannot be made.
        """
        try:
            master, slave = os.openpty()
            tty.setraw(slave)
            os.set_blocking(master, False)
            self.master, self._slave = master, slave
            self.slave_name = os.ttyname(slave)
            self.link.parent.mkdir(parents=True, exist_ok=True)
            if self.link.exists() and not self.link.is_symlink():
                raise LinkError(f'--link {self.link} exists and is not a symlink: '
                                'refusing to replace it')
            tmp = self.link.with_name(f'.{self.link.name}.{os.getpid()}.tmp')
            if tmp.is_symlink():
                tmp.unlink()
            os.symlink(self.slave_name, tmp)
            os.replace(tmp, self.link)
        except OSError as err:
            self.close()
            raise LinkError(f'cannot publish a pty at {self.link}: {err}') from err
        return self.slave_name

    def close(self) -> None:
        """Close both sides (the host then sees the port vanish)."""
        for fd in (self.master, self._slave):
            if fd is not None:
                try:
                    os.close(fd)
                except OSError:
                    pass
        self.master = self._slave = None

    def read(self) -> bytes:
        """Return whatever the host has written (b'' if nothing)."""
        if self.master is None:
            return b''
        chunks = []
        while True:
            try:
                chunk = os.read(self.master, 4096)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if not chunk:
                break
            chunks.append(chunk)
        return b''.join(chunks)

    def write(self, data: bytes) -> int:
        """
        Write what fits; drop the rest like a UART nobody listens to.

        Bytes the host leaves unread beyond :data:`MAX_BACKLOG_BYTES` are discarded,
        so a host that opens the port late does not read stale samples.

        :returns: the number of bytes written.
        """
        if self.master is None or not data:
            return 0
        try:
            written = os.write(self.master, data)
        except OSError:
            written = 0
        self._trim_backlog()
        return written

    def _trim_backlog(self) -> None:
        if self._slave is None:
            return
        try:
            waiting = _INT.unpack(fcntl.ioctl(self._slave, termios.FIONREAD,
                                              _INT.pack(0)))[0]
            if waiting > MAX_BACKLOG_BYTES:
                termios.tcflush(self._slave, termios.TCIFLUSH)
        except (OSError, TypeError):
            pass

    def remove_link(self) -> None:
        """Remove the symlink if it still points at this pty."""
        try:
            if self.link.is_symlink() and os.readlink(self.link) == self.slave_name:
                self.link.unlink()
        except OSError:
            pass
