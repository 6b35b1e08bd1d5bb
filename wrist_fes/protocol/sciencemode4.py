# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
ScienceMode4, the serial protocol of the Hasomed P24 stimulator (pure codec).

Written from the P24 Instructions for Use v1.1 (2023-01-25, chapter "ScienceMode",
pp. 17-26) and checked against Hasomed's ScienceMode4 C library (docs/p24.md says
which fact comes from where). The P24 is a USB CDC device: no baud rate or parity
matters. Only what the emulator and the backend need is here: the general commands
a client sends on connecting, the mid level, and the responses.

Frame on the wire::

    0xF0 | 0x81 L1 0x81 L0 | 0x81 C1 0x81 C0 | stuffed(prefix, data) | 0x0F

* ``L1 L0`` is the packet length (big endian) counting every byte on the wire,
  start and stop bytes included; ``C1 C0`` is CRC-16/XMODEM (polynomial 0x1021,
  initial value 0, no reflection, no final XOR; "CRC-CCITT" in the IFU) over the
  stuffed prefix and data. Each of these four bytes is always sent stuffed.
* The prefix is two bytes, big endian: packet number (6 bits, 0-63) in the top
  bits, command number (10 bits) below.
* Stuffing: a byte equal to 0xF0, 0x0F or 0x81 is sent as 0x81 followed by the byte
  XOR 0x55.
* The longest packet, stuffing included, is 1200 bytes.
"""

from dataclasses import dataclass
import enum
import struct

from wrist_fes.errors import (ConfigError, CrcError, FramingError, LengthError, ProtocolError,
                              UnknownTypeError)

START = 0xF0
STOP = 0x0F
STUFFING = 0x81
KEY = 0x55
ESCAPED = frozenset((START, STOP, STUFFING))
HEADER_BYTES = 9  # start byte, stuffed length (4), stuffed checksum (4)
MIN_PACKET_BYTES = 12  # a command without data: header, prefix (2), stop byte
MAX_PACKET_BYTES = 1200
PACKET_NUMBERS = 64
CHANNELS = 8
POINTS_MAX = 16
POINT_TIME_MAX_US = 4095
POINT_TIME_FLOOR_US = 10  # "[0 .. 1 .. 4095] us duration. (Every value < 10 = 10 us)"
CURRENT_MAX_MA = 130.0  # the C library refuses points above 130 mA (the code spans 150)
PERIOD_MIN_MS = 0.5
PERIOD_MAX_MS = 16383.0
RAMP_MAX = 15
ML_TIMEOUT_MS = 2000  # "the stimulation has an automatic timeout of 2 s"
ML_INIT_EXECUTION_MS = 80  # "switches on the high voltage for both modules (2 x 40 ms)"
ML_STOP_EXECUTION_MS = 40  # "switches off the high voltage ... (execution duration 40 ms)"
DEVICE_ID_CHARS = 10


class Command(enum.IntEnum):
    """Command numbers (IFU tables 4 and 19; the C library's Smpt_Cmd)."""

    LL_INIT = 0
    LL_INIT_ACK = 1
    LL_CHANNEL_CONFIG = 2
    LL_CHANNEL_CONFIG_ACK = 3
    LL_STOP = 4
    LL_STOP_ACK = 5
    ML_INIT = 30
    ML_INIT_ACK = 31
    ML_UPDATE = 32
    ML_UPDATE_ACK = 33
    ML_STOP = 34
    ML_STOP_ACK = 35
    ML_GET_CURRENT_DATA = 36
    ML_GET_CURRENT_DATA_ACK = 37
    GET_DEVICE_ID = 52
    GET_DEVICE_ID_ACK = 53
    RESET = 58
    RESET_ACK = 59
    GET_STIM_STATUS = 62
    GET_STIM_STATUS_ACK = 63
    GENERAL_ERROR = 66
    UNKNOWN_CMD = 67
    GET_EXTENDED_VERSION = 68
    GET_EXTENDED_VERSION_ACK = 69


class Result(enum.IntEnum):
    """Result and error values (IFU table 27; the C library's Smpt_Result)."""

    SUCCESSFUL = 0
    TRANSFER_ERROR = 1
    PARAMETER_ERROR = 2
    PROTOCOL_ERROR = 3
    UC_STIM_TIMEOUT_ERROR = 4
    NOT_INITIALIZED = 7
    HV_ERROR = 8
    ELECTRODE_ERROR = 10
    INVALID_CMD_ERROR = 11
    PULSE_TIMEOUT_ERROR = 16
    BUSY = 21
    PULSE_LOW_CURRENT_ERROR = 28


class StimStatus(enum.IntEnum):
    """Get_stim_status_ack: which level is initialised or running."""

    NO_LEVEL_INITIALIZED = 0
    LOW_LEVEL_INITIALIZED = 1
    MID_LEVEL_INITIALIZED = 2
    MID_LEVEL_RUNNING = 3


class HighVoltage(enum.IntEnum):
    """Get_stim_status_ack: the high voltage source."""

    OFF = 1
    V150 = 6


class ChannelState(enum.IntEnum):
    """Ml_get_current_data_ack: one channel's error state (IFU table 26)."""

    OK = 0
    ELECTRODE_ERROR = 1
    PULSE_TIMEOUT_ERROR = 2
    PULSE_LOW_CURRENT_ERROR = 3


DATA_CHANNELS = 4  # Ml_get_current_data selection: "returns all errors from all channels"

_PREFIX = struct.Struct('>H')
_POINT = struct.Struct('>I')
_CHANNEL_HEAD = struct.Struct('>BH')  # points - 1 | ramp, period code << 1 | accuracy
_U8 = struct.Struct('>B')
_CURRENT_DATA_ACK = struct.Struct('>BBB4s')  # result, selection, active mask, states
_STIM_STATUS_ACK = struct.Struct('>BBB')
_DEVICE_ID_ACK = struct.Struct(f'>B{DEVICE_ID_CHARS}s')
_VERSION_ACK = struct.Struct('>B3s3sIBB')


@dataclass(frozen=True)
class Packet:
    """One decoded packet: packet number (0-63), command number (0-1023), command data."""

    number: int
    command: int
    data: bytes = b''


@dataclass(frozen=True)
class Point:
    """One point of a pulse pattern: duration (us, 0-4095) and current (mA, 0.5 mA steps)."""

    time_us: int
    current_ma: float
    interpolation: int = 0  # 0 = jump (the only mode the C library implements)

    def __post_init__(self) -> None:
        """Check the fields (ConfigError names the value and the range)."""
        check_point(self)


@dataclass(frozen=True)
class ChannelConfig:
    """
    One channel of Ml_update.

    :param period_ms: time between two pulse patterns (ms): 0.5 to 16383 in 0.5 ms
        steps (20 ms is 50 Hz); with ``fine_period`` 0.25 to 8191.5 ms in 0.25 ms steps.
    :param points: the pulse pattern, 1 to 16 points.
    :param ramp: number of linearly increasing lower-current patterns after the
        channel is enabled, 0 to 15.
    """

    period_ms: float
    points: tuple[Point, ...]
    ramp: int = 0
    fine_period: bool = False

    def __post_init__(self) -> None:
        """Check the fields against the IFU's ranges (ConfigError names the value)."""
        check_channel_config(self)

    @property
    def pattern_us(self) -> int:
        """Return the pattern's duration as the device makes it (us; points under 10 us are 10)."""
        return sum(delivered_time_us(p.time_us) for p in self.points)


def check_channel_config(config: ChannelConfig) -> None:
    """
    Check one channel's Ml_update values.

    :raises ConfigError: for a period, ramp, point count, duration or current out of range.
    """
    if not (isinstance(config.ramp, int) and 0 <= config.ramp <= RAMP_MAX):
        raise ConfigError(f'ramp={config.ramp!r} is out of range: allowed 0 to 15 pulses')
    if not 1 <= len(config.points) <= POINTS_MAX:
        raise ConfigError(f'{len(config.points)} points: allowed 1 to 16 per pulse pattern')
    step = 4.0 if config.fine_period else 2.0
    code = config.period_ms * step
    high = PERIOD_MAX_MS / 2.0 if config.fine_period else PERIOD_MAX_MS
    if not (1.0 / step <= config.period_ms <= high) or abs(code - round(code)) > 1e-9:
        raise ConfigError(f'period_ms={config.period_ms!r} is out of range: allowed '
                          f'{1.0 / step:g} to {high:g} ms in {1.0 / step:g} ms steps')


def check_point(point: Point) -> None:
    """
    Check one point.

    :raises ConfigError: for a duration outside 0-4095 us, a current outside
        -130 to 130 mA or off the 0.5 mA grid, or an interpolation mode other than 0-1.
    """
    if not (isinstance(point.time_us, int) and 0 <= point.time_us <= POINT_TIME_MAX_US):
        raise ConfigError(f'point time_us={point.time_us!r} is out of range: allowed 0 to '
                          '4095 us')
    code = point.current_ma * 2.0
    if not -CURRENT_MAX_MA <= point.current_ma <= CURRENT_MAX_MA or abs(code - round(code)) \
            > 1e-9:
        raise ConfigError(f'point current_ma={point.current_ma!r} is out of range: allowed '
                          '-130 to 130 mA in 0.5 mA steps')
    if point.interpolation not in (0, 1):
        raise ConfigError(f'point interpolation={point.interpolation!r} is out of range: '
                          'allowed 0 (jump) or 1 (linear)')


def delivered_time_us(time_us: int) -> int:
    """Return the duration a point gets (us): under 10 us becomes 10 us, 0 included."""
    return max(int(time_us), POINT_TIME_FLOOR_US)


def crc16(data: bytes) -> int:
    """Return CRC-16/XMODEM (poly 0x1021, init 0); check value 0x31C3 on b'123456789'."""
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) & 0xFFFF if crc & 0x8000 else (crc << 1) & 0xFFFF
    return crc


def stuff(data: bytes) -> bytes:
    """Escape the start, stop and stuffing bytes (0x81, byte ^ 0x55)."""
    out = bytearray()
    for byte in data:
        if byte in ESCAPED:
            out += bytes((STUFFING, byte ^ KEY))
        else:
            out.append(byte)
    return bytes(out)


def unstuff(data: bytes) -> bytes:
    """
    Undo :func:`stuff` (any escaped byte is accepted).

    :raises FramingError: if the data end with a lone stuffing byte.
    """
    out = bytearray()
    escape = False
    for byte in data:
        if escape:
            out.append(byte ^ KEY)
            escape = False
        elif byte == STUFFING:
            escape = True
        else:
            out.append(byte)
    if escape:
        raise FramingError('ScienceMode4 packet ends with a lone stuffing byte 0x81')
    return bytes(out)


def _stuffed_pair(value: int) -> bytes:
    return bytes((STUFFING, ((value >> 8) & 0xFF) ^ KEY, STUFFING, (value & 0xFF) ^ KEY))


def encode(number: int, command: int, data: bytes = b'') -> bytes:
    """
    Return the wire bytes of one packet.

    :param number: packet number, 0 to 63.
    :param command: command number, 0 to 1023.
    :param data: command data.
    :raises ConfigError: for a number or command out of range, or a packet over 1200 bytes.
    """
    if not (isinstance(number, int) and 0 <= number < PACKET_NUMBERS):
        raise ConfigError(f'packet number={number!r} is out of range: allowed 0 to 63')
    if not (isinstance(command, int) and 0 <= command <= 1023):
        raise ConfigError(f'command={command!r} is out of range: allowed 0 to 1023')
    body = stuff(_PREFIX.pack((number << 10) | command) + bytes(data))
    length = len(body) + HEADER_BYTES + 1
    if length > MAX_PACKET_BYTES:
        raise ConfigError(f'a packet of {length} bytes is too long: allowed at most 1200')
    return bytes((START,)) + _stuffed_pair(length) + _stuffed_pair(crc16(body)) + body \
        + bytes((STOP,))


def _header_value(frame: bytes, at: int, what: str) -> int:
    if frame[at] != STUFFING or frame[at + 2] != STUFFING:
        raise FramingError(f'ScienceMode4 {what} {frame[at:at + 4].hex(" ")} is not stuffed '
                           '(bytes 1, 3, 5 and 7 must be 0x81)')
    return ((frame[at + 1] ^ KEY) << 8) | (frame[at + 3] ^ KEY)


def decode(frame: bytes) -> Packet:
    """
    Decode one frame from its start byte to its stop byte (both included).

    :raises FramingError: for a missing start/stop byte or a header not stuffed.
    :raises LengthError: if the length field does not match the frame.
    :raises CrcError: if the checksum does not match.
    """
    if len(frame) < MIN_PACKET_BYTES or frame[0] != START or frame[-1] != STOP:
        raise FramingError(f'ScienceMode4 frame {frame[:16].hex(" ")!r} lacks a start byte, a '
                           'stop byte or the 12-byte minimum')
    length = _header_value(frame, 1, 'length')
    crc = _header_value(frame, 5, 'checksum')
    if length != len(frame):
        raise LengthError(f'ScienceMode4 length field {length} does not match the '
                          f'{len(frame)} bytes received')
    body = frame[HEADER_BYTES:-1]
    if crc16(body) != crc:
        raise CrcError(f'ScienceMode4 checksum 0x{crc:04x} does not match the computed '
                       f'0x{crc16(body):04x}')
    plain = unstuff(body)
    if len(plain) < _PREFIX.size:
        raise LengthError('ScienceMode4 packet has no packet number and command')
    prefix = _PREFIX.unpack_from(plain)[0]
    return Packet(number=prefix >> 10, command=prefix & 0x3FF, data=plain[_PREFIX.size:])


@dataclass(frozen=True)
class Decoded:
    """One frame out of :class:`StreamDecoder`: a packet, or the error that rejected it."""

    packet: Packet | None
    error: ProtocolError | None = None


@dataclass(frozen=True)
class DecoderCounts:
    """What a ScienceMode4 stream decoder has seen (same fields as protocol v1's)."""

    ok: int
    bad: int
    lost: int
    overflow: int


class StreamDecoder:
    """
    Split a byte stream into frames (start 0xF0 to stop 0x0F) and decode each.

    As in the C library's packet search, the byte after a stuffing byte is data
    whatever it is (the stuffed length and checksum can be 0x0F or 0xF0), and a
    start byte inside a frame starts a new one. Bytes outside a frame count as bad
    once per run; rejected frames come out with ``error`` set.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._in_frame = False
        self._escape = False
        self._junk = False
        self.ok = 0
        self.bad = 0
        self.overflow = 0
        self.last_error: str | None = None

    def counts(self) -> DecoderCounts:
        """Return the counters (``lost`` is always 0: packet numbers are not a sequence)."""
        return DecoderCounts(ok=self.ok, bad=self.bad, lost=0, overflow=self.overflow)

    def reset_sequence(self) -> None:
        """Forget a partial frame (after a reconnect)."""
        self._buf.clear()
        self._in_frame = False
        self._escape = False
        self._junk = False

    def feed(self, data: bytes) -> list[Decoded]:
        """Consume ``data``; return every frame completed in it, in order."""
        out: list[Decoded] = []
        for byte in data:
            if self._in_frame and self._escape:
                self._escape = False
                self._append(out, byte)
            elif byte == START:
                if self._in_frame and self._buf:
                    self._reject(out, FramingError('ScienceMode4 frame cut by a second '
                                                   'start byte'))
                self._flush_junk()
                self._buf = bytearray((START,))
                self._in_frame = True
            elif not self._in_frame:
                self._junk = True
            elif byte == STOP:
                self._buf.append(byte)
                self._finish(out)
            else:
                self._escape = byte == STUFFING
                self._append(out, byte)
        return out

    def _append(self, out: list[Decoded], byte: int) -> None:
        self._buf.append(byte)
        if len(self._buf) > MAX_PACKET_BYTES:
            self.overflow += 1
            self._reject(out, LengthError('ScienceMode4 frame longer than 1200 bytes'))

    def _finish(self, out: list[Decoded]) -> None:
        frame = bytes(self._buf)
        self._buf.clear()
        self._in_frame = False
        try:
            packet = decode(frame)
        except ProtocolError as err:
            self._reject(out, err)
            return
        self.ok += 1
        out.append(Decoded(packet))

    def _reject(self, out: list[Decoded], err: ProtocolError) -> None:
        self._buf.clear()
        self._in_frame = False
        self._escape = False
        self.bad += 1
        self.last_error = str(err)
        out.append(Decoded(None, err))

    def _flush_junk(self) -> None:
        if self._junk:
            self.bad += 1
            self.last_error = 'bytes outside a ScienceMode4 frame'
            self._junk = False


# --- command data -------------------------------------------------------------------
def result_data(result: int) -> bytes:
    """Return the data of a response that carries only a result byte."""
    return _U8.pack(int(result))


def parse_result(packet: Packet) -> int:
    """
    Return the result byte of a response.

    :raises LengthError: if the packet carries no result byte.
    """
    if not packet.data:
        raise LengthError(f'ScienceMode4 command {packet.command} carries no result byte')
    return packet.data[0]


def ml_init_data(stop_all_channels_on_error: bool) -> bytes:
    """Return the data of Ml_init: 1 stops every channel on an error, 0 only the faulty one."""
    return _U8.pack(1 if stop_all_channels_on_error else 0)


def parse_ml_init(data: bytes) -> bool:
    """
    Return Ml_init's stop-all-channels-on-error flag.

    :raises LengthError: for data other than one byte.
    """
    if len(data) != 1:
        raise LengthError(f'Ml_init carries {len(data)} data bytes: allowed 1')
    return bool(data[0] & 0x01)


def point_data(point: Point) -> bytes:
    """Return one point's 4 bytes: duration (12 bits), current code 2 I + 300 (10 bits), mode."""
    code = int(round(point.current_ma * 2.0 + 300.0))
    return _POINT.pack((point.time_us << 20) | (code << 10) | ((point.interpolation & 0x3) << 5))


def parse_point(data: bytes, offset: int = 0) -> Point:
    """
    Return the point at ``offset``.

    :raises ConfigError: for a current code above 600 or an interpolation mode above 1.
    """
    word = _POINT.unpack_from(data, offset)[0]
    code = (word >> 10) & 0x3FF
    if code > 600:
        raise ConfigError(f'point current code {code} is out of range: allowed 0 to 600 '
                          '(-150 to 150 mA)')
    return Point(time_us=word >> 20, current_ma=(code - 300) / 2.0,
                 interpolation=(word >> 5) & 0x3)


def ml_update_data(channels: dict[int, ChannelConfig]) -> bytes:
    """
    Return the data of Ml_update: the enabled channels (1-8) and their configurations.

    A channel missing from ``channels`` is disabled.

    :raises ConfigError: for a channel number outside 1-8.
    """
    mask = 0
    body = bytearray()
    for channel in sorted(channels):
        if not (isinstance(channel, int) and 1 <= channel <= CHANNELS):
            raise ConfigError(f'channel {channel!r} is out of range: allowed 1 to 8')
        mask |= 1 << (channel - 1)
        config = channels[channel]
        code = int(round(config.period_ms * (4.0 if config.fine_period else 2.0)))
        body += _CHANNEL_HEAD.pack(((len(config.points) - 1) << 4) | config.ramp,
                                   (code << 1) | int(config.fine_period))
        for point in config.points:
            body += point_data(point)
    return _U8.pack(mask) + bytes(body)


def parse_ml_update(data: bytes) -> dict[int, ChannelConfig]:
    """
    Return the enabled channels (1-8) of Ml_update data and their configurations.

    :raises LengthError: if the data are shorter or longer than the channels they announce.
    :raises ConfigError: for a value out of range.
    """
    if not data:
        raise LengthError('Ml_update carries no data: allowed 1 to 537 bytes')
    mask = data[0]
    offset = 1
    channels: dict[int, ChannelConfig] = {}
    for channel in range(1, CHANNELS + 1):
        if not mask & (1 << (channel - 1)):
            continue
        if len(data) < offset + _CHANNEL_HEAD.size:
            raise LengthError(f"Ml_update ends inside channel {channel}'s configuration")
        head, period = _CHANNEL_HEAD.unpack_from(data, offset)
        offset += _CHANNEL_HEAD.size
        count = (head >> 4) + 1
        if len(data) < offset + count * _POINT.size:
            raise LengthError(f'Ml_update announces {count} points for channel {channel} but '
                              'carries fewer')
        points = tuple(parse_point(data, offset + i * _POINT.size) for i in range(count))
        offset += count * _POINT.size
        fine = bool(period & 0x1)
        code = period >> 1
        if code == 0:
            raise ConfigError(f'channel {channel} period code 0 is out of range: allowed 1 to '
                              '32767')
        channels[channel] = ChannelConfig(period_ms=code / (4.0 if fine else 2.0),
                                          points=points, ramp=head & 0x0F, fine_period=fine)
    if offset != len(data):
        raise LengthError(f'Ml_update carries {len(data)} data bytes: its channels take '
                          f'{offset}')
    return channels


def ml_get_current_data_data(selection: int = DATA_CHANNELS) -> bytes:
    """Return the data of Ml_get_current_data (selection 4: every channel's error state)."""
    return _U8.pack(selection)


@dataclass(frozen=True)
class CurrentData:
    """Ml_get_current_data_ack with selection 4: result, channels stimulating, their states."""

    result: int
    active: tuple[bool, ...]  # channels 1-8: stimulation running
    states: tuple[ChannelState, ...]  # channels 1-8


def ml_get_current_data_ack_data(data: CurrentData) -> bytes:
    """Return the data of Ml_get_current_data_ack (selection 4; 7 bytes)."""
    mask = sum(1 << i for i, on in enumerate(data.active) if on)
    states = bytearray(CHANNELS // 2)
    for i, state in enumerate(data.states):
        states[i // 2] |= (int(state) & 0x0F) << (4 * (i % 2))
    return _CURRENT_DATA_ACK.pack(int(data.result), DATA_CHANNELS, mask, bytes(states))


def parse_ml_get_current_data_ack(data: bytes) -> CurrentData:
    """
    Parse Ml_get_current_data_ack data of selection 4.

    :raises LengthError: for a size other than 7 bytes.
    :raises ProtocolError: for another selection or an unknown channel state.
    """
    if len(data) != _CURRENT_DATA_ACK.size:
        raise LengthError(f'Ml_get_current_data_ack carries {len(data)} data bytes: allowed 7 '
                          '(selection 4)')
    result, selection, mask, states = _CURRENT_DATA_ACK.unpack(data)
    if selection != DATA_CHANNELS:
        raise ProtocolError(f'Ml_get_current_data_ack selection {selection}: only 4 is read')
    try:
        parsed = tuple(ChannelState((states[i // 2] >> (4 * (i % 2))) & 0x0F)
                       for i in range(CHANNELS))
    except ValueError as err:
        raise ProtocolError(f'Ml_get_current_data_ack channel state: {err}') from None
    return CurrentData(result=result, active=tuple(bool(mask & (1 << i)) for i in range(CHANNELS)),
                       states=parsed)


def stim_status_ack_data(status: StimStatus, high_voltage: HighVoltage) -> bytes:
    """Return the data of a successful Get_stim_status_ack (3 bytes)."""
    return _STIM_STATUS_ACK.pack(0, int(status), int(high_voltage))


def device_id_ack_data(device_id: str) -> bytes:
    """
    Return the data of a successful Get_device_id_ack: the id as 10 ASCII characters.

    :raises ConfigError: for an id that is not 10 ASCII characters.
    """
    raw = device_id.encode('ascii', errors='replace')
    if len(raw) != DEVICE_ID_CHARS:
        raise ConfigError(f'device_id={device_id!r} is not 10 ASCII characters')
    return _DEVICE_ID_ACK.pack(0, raw)


@dataclass(frozen=True)
class Version:
    """Get_extended_version_ack: firmware and ScienceMode versions and the firmware hash."""

    firmware: tuple[int, int, int]
    science_mode: tuple[int, int, int]
    firmware_hash: int
    hash_type: int = 1  # 1 git, 2 elf md5, 3 elf sha256
    hash_valid: bool = True


def extended_version_ack_data(version: Version) -> bytes:
    """Return the data of a successful Get_extended_version_ack (13 bytes)."""
    return _VERSION_ACK.pack(0, bytes(version.firmware), bytes(version.science_mode),
                             version.firmware_hash, version.hash_type, int(version.hash_valid))


def command_name(command: int) -> str:
    """Return the name of a command number (or the number)."""
    try:
        return Command(command).name
    except ValueError:
        return str(command)


def check_known(command: int) -> Command:
    """
    Return ``command`` as a :class:`Command`.

    :raises UnknownTypeError: for a number this module does not know.
    """
    try:
        return Command(command)
    except ValueError:
        raise UnknownTypeError(f'ScienceMode4 command {command} is unknown') from None
