# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Wire protocol v1 between the host and the stimulator (docs/protocol.md).

A frame on the wire is ``COBS(type | seq | payload | crc16_le) 0x00``. The
CRC is CRC-16/CCITT-FALSE over type, seq and payload. All fields are
little-endian. This module is pure: it turns bytes into typed messages and
back, and counts what it had to throw away.
"""

import binascii
from dataclasses import dataclass
import enum
import struct
from typing import Union

from cobs import cobs

from wrist_fes.errors import CrcError, FramingError, LengthError, UnknownTypeError
from wrist_fes.hardware import PW_HARD_MAX_US

PROTOCOL_VERSION = 1
DELIMITER = b'\x00'
PW_HARD_LIMIT_US = int(PW_HARD_MAX_US)
MAX_FRAME_BYTES = 64


class MsgType(enum.IntEnum):
    """Packet type byte."""

    SAMPLE = 0x01
    STATUS = 0x02
    ACK = 0x03
    SET_PULSE_WIDTH = 0x10
    ARM = 0x11
    CONFIGURE = 0x12
    STOP = 0x13


class State(enum.IntEnum):
    """Output stage state."""

    DISARMED = 0
    ARMED = 1


class Fault(enum.IntEnum):
    """Latched fault code."""

    NONE = 0
    WATCHDOG = 1
    ESTOP = 2
    IMU_ERROR = 3


class AckResult(enum.IntEnum):
    """Result byte of an ACK."""

    OK = 0
    OUT_OF_RANGE = 1
    WRONG_STATE = 2


@dataclass(frozen=True)
class Sample:
    """IMU sample (raw MPU6050 LSB) and last delivered pulse width (us)."""

    t_us: int
    ax: int
    ay: int
    az: int
    gx: int
    gy: int
    gz: int
    pw_us: int
    state: int


@dataclass(frozen=True)
class Status:
    """Device configuration and state."""

    state: int
    fault: int
    pw_limit_us: int
    amplitude_ua: int
    frequency_hz: int
    watchdog_ms: int
    accel_fs_g: int
    gyro_fs_dps: int
    protocol_version: int


@dataclass(frozen=True)
class Ack:
    """Acknowledge of an ARM, CONFIGURE or STOP."""

    acked_seq: int
    result: int


@dataclass(frozen=True)
class SetPulseWidth:
    """Pulse width (us) from the next pulse on."""

    pw_us: int


@dataclass(frozen=True)
class Arm:
    """Arm (True) or disarm (False) the output stage."""

    arm: bool


@dataclass(frozen=True)
class Configure:
    """Stimulation settings; accepted only while disarmed."""

    amplitude_ua: int
    frequency_hz: int
    pw_limit_us: int
    watchdog_ms: int


@dataclass(frozen=True)
class Stop:
    """Emergency stop: output 0, disarm, latch fault ESTOP."""


Message = Union[Sample, Status, Ack, SetPulseWidth, Arm, Configure, Stop]


@dataclass(frozen=True)
class Packet:
    """One decoded packet: its sequence number and message."""

    seq: int
    message: Message


_LAYOUTS: dict = {
    MsgType.SAMPLE: (Sample, struct.Struct('<IhhhhhhHB')),
    MsgType.STATUS: (Status, struct.Struct('<BBHHHHBHH')),
    MsgType.ACK: (Ack, struct.Struct('<BB')),
    MsgType.SET_PULSE_WIDTH: (SetPulseWidth, struct.Struct('<H')),
    MsgType.ARM: (Arm, struct.Struct('<B')),
    MsgType.CONFIGURE: (Configure, struct.Struct('<HHHH')),
    MsgType.STOP: (Stop, struct.Struct('<')),
}
_TYPE_OF = {cls: msg_type for msg_type, (cls, _) in _LAYOUTS.items()}
_HEADER = struct.Struct('<BB')
_CRC = struct.Struct('<H')


def crc16(data: bytes) -> int:
    """Return the CRC-16/CCITT-FALSE of ``data`` (poly 0x1021, init 0xFFFF)."""
    return binascii.crc_hqx(data, 0xFFFF)


def _fields(message: Message) -> tuple:
    if isinstance(message, Arm):
        return (1 if message.arm else 0,)
    return tuple(getattr(message, name) for name in message.__dataclass_fields__)


def encode_payload(message: Message) -> bytes:
    """
    Pack a message's fields into its payload bytes.

    :raises struct.error: if a field does not fit its wire type.
    """
    cls, layout = _LAYOUTS[_TYPE_OF[type(message)]]
    return layout.pack(*_fields(message))


def encode_frame(message: Message, seq: int) -> bytes:
    """
    Return the wire bytes of one frame, delimiter included.

    :param message: the message to send.
    :param seq: sequence number, taken modulo 256.
    """
    body = _HEADER.pack(int(_TYPE_OF[type(message)]), seq % 256) + encode_payload(message)
    return cobs.encode(body + _CRC.pack(crc16(body))) + DELIMITER


def decode_frame(frame: bytes) -> Packet:
    """
    Decode one frame (the bytes between two delimiters, delimiter excluded).

    :raises FramingError: if COBS decoding fails or the packet is too short.
    :raises CrcError: if the CRC does not match.
    :raises UnknownTypeError: if the type byte is not a v1 type.
    :raises LengthError: if the payload size does not fit the type.
    """
    try:
        packet = cobs.decode(frame)
    except cobs.DecodeError as err:
        raise FramingError(f'COBS decoding failed for frame {frame.hex()}: {err}') from err
    if len(packet) < 4:
        raise FramingError(f'packet of {len(packet)} bytes is shorter than the 4-byte minimum')
    body, (crc,) = packet[:-2], _CRC.unpack(packet[-2:])
    expected = crc16(body)
    if crc != expected:
        raise CrcError(f'CRC 0x{crc:04x} does not match computed 0x{expected:04x}')
    type_byte, seq = _HEADER.unpack(body[:2])
    try:
        msg_type = MsgType(type_byte)
    except ValueError as err:
        raise UnknownTypeError(f'unknown packet type 0x{type_byte:02x}') from err
    cls, layout = _LAYOUTS[msg_type]
    payload = body[2:]
    if len(payload) != layout.size:
        raise LengthError(
            f'{msg_type.name} payload is {len(payload)} bytes, expected {layout.size}')
    values = layout.unpack(payload)
    if cls is Arm:
        values = (bool(values[0]),)
    return Packet(seq=seq, message=cls(*values))


@dataclass(frozen=True)
class DecoderCounts:
    """What a stream decoder has seen so far."""

    ok: int
    bad: int
    lost: int
    overflow: int


class StreamDecoder:
    """
    Split a byte stream at 0x00 and decode each frame.

    Bad frames are counted and skipped; decoding resynchronises at the next
    delimiter. Sequence gaps between good frames are counted as lost frames.
    """

    def __init__(self, max_frame_bytes: int = MAX_FRAME_BYTES) -> None:
        self._buffer = bytearray()
        self._max = max_frame_bytes
        self._discarding = False
        self._last_seq: int | None = None
        self.ok = 0
        self.bad = 0
        self.lost = 0
        self.overflow = 0
        self.resynced = 0
        self.last_error: str | None = None

    def counts(self) -> DecoderCounts:
        """Return a snapshot of the counters."""
        return DecoderCounts(ok=self.ok, bad=self.bad, lost=self.lost, overflow=self.overflow)

    def reset_sequence(self) -> None:
        """Forget the last sequence number (after a reconnect)."""
        self._last_seq = None
        self._buffer.clear()
        self._discarding = False

    def feed(self, data: bytes) -> list:
        """Feed received bytes; return the good packets completed by them."""
        packets = []
        for chunk_end, chunk in _split_keep(data):
            if self._discarding:
                if chunk_end:
                    self._discarding = False
                continue
            self._buffer.extend(chunk)
            if len(self._buffer) > self._max:
                self._buffer.clear()
                self.overflow += 1
                self.bad += 1
                self.last_error = f'frame longer than {self._max} bytes without a delimiter'
                self._discarding = not chunk_end
                continue
            if chunk_end:
                frame = bytes(self._buffer)
                self._buffer.clear()
                if frame:
                    packet = self._decode(frame)
                    if packet is not None:
                        packets.append(packet)
        return packets

    def _decode(self, frame: bytes) -> Packet | None:
        packet: Packet | None
        try:
            packet = decode_frame(frame)
        except (FramingError, CrcError, UnknownTypeError, LengthError) as err:
            self.bad += 1
            self.last_error = str(err)
            packet = _decode_suffix(frame)
            if packet is None:
                return None
            self.resynced += 1
        if self._last_seq is not None:
            self.lost += (packet.seq - self._last_seq - 1) % 256
        self._last_seq = packet.seq
        self.ok += 1
        return packet


_FRAME_SIZES = {4 + layout.size + 1 + (4 + layout.size) // 254 for _, layout in
                _LAYOUTS.values()}


def _decode_suffix(frame: bytes) -> Packet | None:
    """
    Find a whole valid frame at the end of a bad one (line noise glued before it).

    Only suffixes of an exact v1 frame size are tried, and the result must pass
    COBS, CRC, type and length checks, so a false match needs a CRC collision
    on a well-formed packet.
    """
    for size in sorted(_FRAME_SIZES):
        if size < len(frame):
            try:
                return decode_frame(frame[-size:])
            except (FramingError, CrcError, UnknownTypeError, LengthError):
                continue
    return None


def _split_keep(data: bytes):
    """Yield (ends_with_delimiter, bytes) pieces of ``data``."""
    parts = bytes(data).split(DELIMITER)
    for part in parts[:-1]:
        yield True, part
    if parts[-1]:
        yield False, parts[-1]
