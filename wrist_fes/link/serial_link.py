# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The serial link to the stimulator: a reader thread, a locked writer, reconnects.

The reader decodes the byte stream with :class:`~wrist_fes.protocol.v1.StreamDecoder`
and hands each good packet to a callback. If the port vanishes or errors, the
link reports it, closes the port and retries with exponential backoff. The
link never sends anything by itself: no keep-alive, no re-sent command.
"""

from collections.abc import Callable
from dataclasses import dataclass
import os
import termios
import threading
from typing import Any, Protocol

import serial

from wrist_fes.errors import LinkError
from wrist_fes.protocol.v1 import DecoderCounts, encode_frame, Message, StreamDecoder

PacketCallback = Callable[[Any], None]
StateCallback = Callable[[bool, str], None]


class Decoder(Protocol):
    """What the link needs of a stream decoder (protocol v1's or ScienceMode2's)."""

    last_error: str | None

    def feed(self, data: bytes) -> list:
        """Return the frames completed by ``data``."""

    def counts(self) -> Any:
        """Return the decoder's counters (ok, bad, lost, overflow)."""

    def reset_sequence(self) -> None:
        """Forget the stream's state after a reconnect."""


def open_serial(port: str, baud: int, parity: str = serial.PARITY_NONE) -> serial.SerialBase:
    """
    Open ``port`` (a device path, a pty link or a pyserial URL), 8 data bits, 1 stop bit.

    A pseudo-terminal (the virtual devices) has no parity bit: Linux accepts
    PARENB on a pty's first configuration and then refuses it with EINVAL once
    nothing else changes, so on a pty the port is opened without parity.

    :param parity: pyserial parity, 'N' (protocol v1) or 'E' (ScienceMode2).
    :raises LinkError: naming the port and the cause.
    """
    if parity != serial.PARITY_NONE and is_pty(port):
        parity = serial.PARITY_NONE
    try:
        if '://' in port:
            return serial.serial_for_url(port, baudrate=baud, parity=parity, timeout=0.05)
        return serial.Serial(port, baudrate=baud, parity=parity, timeout=0.05, exclusive=True)
    except (serial.SerialException, OSError, ValueError, termios.error) as err:
        raise LinkError(f'cannot open serial port {port!r}: {err}') from err


def is_pty(port: str) -> bool:
    """Return True if ``port`` resolves to a pseudo-terminal slave (/dev/pts/N)."""
    return '://' not in port and os.path.realpath(port).startswith('/dev/pts/')


@dataclass(frozen=True)
class LinkStats:
    """Link counters: decoder counts plus reconnects and tx frames."""

    decoder: DecoderCounts
    connected: bool
    connects: int
    disconnects: int
    tx_frames: int
    tx_errors: int
    last_error: str


class SerialLink:
    """
    Own one serial port: read, decode, write, reconnect.

    :param port: device path or pyserial URL.
    :param baud: baud rate (USB CDC ignores it).
    :param on_packet: called from the reader thread with each good packet.
    :param on_state: called with (connected, reason) on every link change.
    :param opener: injectable port factory (tests).
    :param decoder: the stream decoder (default: protocol v1's); ``on_packet`` gets
        whatever its ``feed`` returns, item by item.
    """

    def __init__(self, port: str, baud: int, on_packet: PacketCallback,
                 on_state: StateCallback,
                 opener: Callable[[str, int], serial.SerialBase] = open_serial,
                 backoff_s: float = 0.1, backoff_max_s: float = 2.0,
                 decoder: Decoder | None = None) -> None:
        self.port = port
        self.baud = baud
        self._on_packet = on_packet
        self._on_state = on_state
        self._opener = opener
        self._backoff_min = backoff_s
        self._backoff_max = backoff_max_s
        self._decoder: Decoder = decoder if decoder is not None else StreamDecoder()
        self._serial: serial.SerialBase | None = None
        self._write_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._tx_seq = 0
        self.connects = 0
        self.disconnects = 0
        self.tx_frames = 0
        self.tx_errors = 0
        self.last_error = ''

    @property
    def connected(self) -> bool:
        """Return True while the port is open."""
        return self._serial is not None

    def start(self) -> None:
        """Start the reader thread (it opens the port)."""
        self._thread = threading.Thread(target=self._run, name='serial-reader', daemon=True)
        self._thread.start()

    def stop(self) -> None:
        """Stop the reader thread and close the port."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        self._close('link stopped')

    def stats(self) -> LinkStats:
        """Return a snapshot of the counters."""
        return LinkStats(decoder=self._decoder.counts(), connected=self.connected,
                         connects=self.connects, disconnects=self.disconnects,
                         tx_frames=self.tx_frames, tx_errors=self.tx_errors,
                         last_error=self.last_error or (self._decoder.last_error or ''))

    def send(self, message: Message) -> int | None:
        """
        Encode and write one message; return its sequence number, or None if not sent.

        A failed write closes the port (the reader then reconnects).
        """
        with self._write_lock:
            seq = self._tx_seq
            ok = self._write_locked(encode_frame(message, seq))
            if ok:
                self._tx_seq = (seq + 1) % 256
        if not ok:
            if self.connected:
                self._close(self.last_error)
            return None
        return seq

    def send_bytes(self, data: bytes) -> bool:
        """
        Write one already encoded frame; return True if it went out.

        A failed write closes the port (the reader then reconnects).
        """
        with self._write_lock:
            ok = self._write_locked(data)
        if not ok and self.connected:
            self._close(self.last_error)
        return ok

    def _write_locked(self, data: bytes) -> bool:
        port = self._serial
        if port is None:
            self.tx_errors += 1
            return False
        try:
            port.write(data)
            port.flush()
        except (serial.SerialException, OSError, termios.error) as err:
            self.tx_errors += 1
            self.last_error = f'write failed on {self.port}: {err}'
            return False
        self.tx_frames += 1
        return True

    def _run(self) -> None:
        backoff = self._backoff_min
        while not self._stop.is_set():
            if self._serial is None:
                if self._try_open():
                    backoff = self._backoff_min
                else:
                    self._stop.wait(backoff)
                    backoff = min(backoff * 2.0, self._backoff_max)
                continue
            self._read_once()

    def _try_open(self) -> bool:
        try:
            port = self._opener(self.port, self.baud)
        except LinkError as err:
            if str(err) != self.last_error:
                self.last_error = str(err)
                self._on_state(False, self.last_error)
            return False
        port.reset_input_buffer()
        self._decoder.reset_sequence()
        with self._write_lock:
            self._serial = port
        self.connects += 1
        self.last_error = ''
        self._on_state(True, f'opened {self.port}')
        return True

    def _read_once(self) -> None:
        port = self._serial
        if port is None:
            return
        try:
            data = port.read(port.in_waiting or 1)
        except (serial.SerialException, OSError, TypeError, termios.error) as err:
            self._close(f'read failed on {self.port}: {err}')
            return
        if not data:
            return
        for packet in self._decoder.feed(data):
            try:
                self._on_packet(packet)
            except Exception as err:  # a consumer bug must not kill the link
                self.last_error = f'packet handler failed: {err!r}'

    def _close(self, reason: str) -> None:
        with self._write_lock:
            port, self._serial = self._serial, None
        if port is None:
            return
        try:
            port.close()
        except (serial.SerialException, OSError, termios.error):
            pass
        self.disconnects += 1
        self.last_error = reason
        self._on_state(False, reason)
