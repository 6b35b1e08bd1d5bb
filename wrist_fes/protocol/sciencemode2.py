# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
ScienceMode2, the serial protocol of the Hasomed RehaStim2 stimulator (pure codec).

Written from the protocol description (ScienceMode2 Description and Protocol,
version 1.24, 2012-12-12); docs/rehastim2.md restates what this module relies on.
The serial line runs at 460800 baud, 8 data bits, even parity, 1 stop bit.

Frame on the wire (every field after the start byte is byte-stuffed)::

    0xF0 | 0x81 crc^0x55 | 0x81 len^0x55 | stuffed(number, command, data) | 0x0F

* Stuffing: a byte equal to 0xF0 (start), 0x0F (stop) or 0x81 (stuffing byte) is
  sent as 0x81 followed by the byte XOR 0x55 (the stuffing key). The checksum and
  the length are always sent stuffed, so each takes two bytes.
* ``crc`` is CRC-8 (polynomial x^8 + x^2 + x + 1 = 0x07, initial value 0, no
  reflection, no final XOR) over the stuffed packet number, command and data;
  ``len`` is the number of those stuffed bytes.
* Multi-byte fields that the description lists as MSB then LSB are big-endian.

A decoder accepts any escaped byte (0x81 x -> x ^ 0x55), so a sender that escapes
more bytes than required is still understood.
"""

from dataclasses import dataclass
import enum
import struct

from wrist_fes.errors import (ConfigError, CrcError, FramingError, LengthError, ProtocolError,
                              UnknownTypeError)

BAUD = 460800
START = 0xF0
STOP = 0x0F
STUFFING = 0x81
KEY = 0x55
ESCAPED = frozenset((START, STOP, STUFFING))
MAX_STUFFED_PAYLOAD = 64  # number + command + data < 61 bytes, stuffed at most ~2x: bound
CHANNELS = 8
PULSE_WIDTH_FLOOR_US = 20  # "if (pw < 20) then pw = 20" (description, StartChannelListMode)
PULSE_WIDTH_MAX_US = 500
CURRENT_MAX_MA = 130
MAIN_INTERVAL_MIN_MS = 8.0  # "in the current software version the minimum ... is 8 ms"
MAIN_INTERVAL_MAX_MS = 1025.0
INTER_PULSE_MIN_MS = 8.0
INTER_PULSE_MAX_MS = 129.0

INIT_REPETITION_MS = 500
WATCHDOG_TIMEOUT_MS = 1200
MAX_RESPONSE_MS = 100


class Command(enum.IntEnum):
    """Command numbers (description section 3) that wrist_fes uses or answers."""

    INIT = 1
    INIT_ACK = 2
    UNKNOWN_COMMAND = 3
    WATCHDOG = 4
    GET_STIMULATION_MODE = 10
    GET_STIMULATION_MODE_ACK = 11
    INIT_CHANNEL_LIST_MODE = 30
    INIT_CHANNEL_LIST_MODE_ACK = 31
    START_CHANNEL_LIST_MODE = 32
    START_CHANNEL_LIST_MODE_ACK = 33
    STOP_CHANNEL_LIST_MODE = 34
    STOP_CHANNEL_LIST_MODE_ACK = 35
    SINGLE_PULSE = 36
    SINGLE_PULSE_ACK = 37
    STIMULATION_ERROR = 38


class Result(enum.IntEnum):
    """Result codes of the response commands (description section 5.1)."""

    OK = 0
    TRANSFER_ERROR = -1
    PARAMETER_ERROR = -2
    WRONG_MODE = -3
    INCOMPATIBLE_VERSION = -5
    BUSY = -8


class StimulationError(enum.IntEnum):
    """Errors the device reports on its own while stimulating (it stops at once)."""

    EMERGENCY_SWITCH = -1
    ELECTRODE = -2
    MODULE = -3


class StimulationMode(enum.IntEnum):
    """Stimulation mode reported by GetStimulationModeAck."""

    START = 0
    INITIALIZED = 1
    STARTED = 2


class PulseGroup(enum.IntEnum):
    """Pulse group of one channel in StartChannelListMode."""

    SINGLE = 0
    DOUBLET = 1
    TRIPLET = 2


_U8 = struct.Struct('>B')
_I8 = struct.Struct('>b')
_INIT_CLM = struct.Struct('>BBBBHB')  # lff, active, low-freq channels, t2 coded, t1 coded, exec
_CHANNEL = struct.Struct('>BHB')  # pulse group, pulse width us, current mA
_GET_MODE_ACK = struct.Struct('>bB')
_SINGLE_PULSE = struct.Struct('>BHB')  # channel 0-7, pulse width us, current mA
RESPONSES = {Command.INIT_ACK, Command.GET_STIMULATION_MODE_ACK,
             Command.INIT_CHANNEL_LIST_MODE_ACK, Command.START_CHANNEL_LIST_MODE_ACK,
             Command.STOP_CHANNEL_LIST_MODE_ACK, Command.SINGLE_PULSE_ACK}


@dataclass(frozen=True)
class Packet:
    """One decoded packet: packet number, command number and command data."""

    number: int
    command: int
    data: bytes = b''


@dataclass(frozen=True)
class ChannelSetting:
    """One channel's entry of StartChannelListMode: pulse width (us), current (mA), group."""

    pulse_width_us: int
    current_ma: int
    group: PulseGroup = PulseGroup.SINGLE


@dataclass(frozen=True)
class ChannelListConfig:
    """
    InitChannelListMode parameters.

    :param channels: active channel numbers, 1 to 8 (the wire carries a bit mask).
    :param main_interval_ms: main stimulation interval t1 (ms, 8 to 1025, in 0.5 ms
        steps from 1 ms); 20 ms is 50 Hz.
    :param inter_pulse_ms: inter pulse interval t2 for doublets/triplets (ms, 8 to 129).
    :param low_frequency_channels: channels stimulated only every (factor + 1) periods.
    :param low_frequency_factor: 0 to 7.
    """

    channels: tuple[int, ...]
    main_interval_ms: float
    inter_pulse_ms: float = 8.0
    low_frequency_channels: tuple[int, ...] = ()
    low_frequency_factor: int = 0

    def __post_init__(self) -> None:
        """Check every field against the description's ranges (ConfigError names it)."""
        for name in ('channels', 'low_frequency_channels'):
            for ch in getattr(self, name):
                if not (isinstance(ch, int) and 1 <= ch <= CHANNELS):
                    raise ConfigError(f'{name} holds {ch!r}: allowed channel numbers 1 to 8')
        if not self.channels:
            raise ConfigError('channels=() is empty: allowed one to eight of channels 1 to 8')
        _check_interval('main_interval_ms', self.main_interval_ms, MAIN_INTERVAL_MIN_MS,
                        MAIN_INTERVAL_MAX_MS, 1.0)
        _check_interval('inter_pulse_ms', self.inter_pulse_ms, INTER_PULSE_MIN_MS,
                        INTER_PULSE_MAX_MS, 1.5)
        lff = self.low_frequency_factor
        if not (isinstance(lff, int) and 0 <= lff <= 7):
            raise ConfigError(f'low_frequency_factor={self.low_frequency_factor!r} is out of '
                              'range: allowed 0 to 7')


def _check_interval(name: str, value: float, low: float, high: float, base: float) -> None:
    steps = (value - base) * 2.0
    if not (low <= value <= high) or abs(steps - round(steps)) > 1e-9:
        raise ConfigError(f'{name}={value!r} is out of range: allowed {low:g} to {high:g} ms '
                          f'in 0.5 ms steps from {base:g} ms')


def channel_mask(channels: tuple[int, ...]) -> int:
    """Return the bit mask of channel numbers 1-8 (bit 0 = channel 1)."""
    mask = 0
    for ch in channels:
        mask |= 1 << (ch - 1)
    return mask


def channels_of(mask: int) -> tuple[int, ...]:
    """Return the channel numbers (1-8, increasing) set in ``mask``."""
    return tuple(ch for ch in range(1, CHANNELS + 1) if mask & (1 << (ch - 1)))


def crc8(data: bytes) -> int:
    """Return CRC-8 (poly 0x07, init 0, no reflection, no final XOR); check 0xF4 on '123456789'."""
    crc = 0
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x07) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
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
        raise FramingError('ScienceMode2 packet ends with a lone stuffing byte 0x81')
    return bytes(out)


def encode(number: int, command: int, data: bytes = b'') -> bytes:
    """
    Return the wire bytes of one packet.

    :param number: packet number, 0 to 255.
    :param command: command number, 0 to 255.
    :param data: command data, fewer than 61 bytes before stuffing.
    :raises ConfigError: for a number, command or data size out of range.
    """
    for name, value in (('number', number), ('command', command)):
        if not (isinstance(value, int) and 0 <= value <= 255):
            raise ConfigError(f'{name}={value!r} is out of range: allowed 0 to 255')
    if len(data) >= 61:
        raise ConfigError(f'command data of {len(data)} bytes is too long: allowed < 61')
    body = stuff(bytes((number, command)) + bytes(data))
    return bytes((START, STUFFING, crc8(body) ^ KEY, STUFFING, len(body) ^ KEY)) + body \
        + bytes((STOP,))


def decode(frame: bytes) -> Packet:
    """
    Decode one frame from its start byte to its stop byte (both included).

    :raises FramingError: for a missing start/stop byte or a header not stuffed.
    :raises LengthError: if the length field does not match the stuffed body.
    :raises CrcError: if the checksum does not match.
    """
    if len(frame) < 8 or frame[0] != START or frame[-1] != STOP:
        raise FramingError(f'ScienceMode2 frame {frame.hex(" ")!r} lacks a start byte, a stop '
                           'byte or the 7-byte minimum')
    if frame[1] != STUFFING or frame[3] != STUFFING:
        raise FramingError(f'ScienceMode2 header {frame[:5].hex(" ")} is not stuffed '
                           '(bytes 1 and 3 must be 0x81)')
    crc, length, body = frame[2] ^ KEY, frame[4] ^ KEY, frame[5:-1]
    if length != len(body):
        raise LengthError(f'ScienceMode2 length field {length} does not match the '
                          f'{len(body)} bytes sent')
    if crc8(body) != crc:
        raise CrcError(f'ScienceMode2 checksum 0x{crc:02x} does not match the computed '
                       f'0x{crc8(body):02x}')
    plain = unstuff(body)
    if len(plain) < 2:
        raise LengthError('ScienceMode2 packet has no packet number and command')
    return Packet(number=plain[0], command=plain[1], data=plain[2:])


@dataclass(frozen=True)
class Decoded:
    """One frame out of :class:`StreamDecoder`: a packet, or the error that rejected it."""

    packet: Packet | None
    error: ProtocolError | None = None


@dataclass(frozen=True)
class DecoderCounts:
    """What a ScienceMode2 stream decoder has seen (same fields as protocol v1's)."""

    ok: int
    bad: int
    lost: int
    overflow: int


class StreamDecoder:
    """
    Split a byte stream into frames (start 0xF0 to stop 0x0F) and decode each.

    A second start byte before a stop byte drops what came before it (the
    description's packet frame error); bytes outside a frame are counted as bad
    once per run. Rejected frames come out as :class:`Decoded` with ``error`` set,
    so a device can answer them with a transfer error.
    """

    def __init__(self) -> None:
        self._buf = bytearray()
        self._in_frame = False
        self._junk = False
        self.ok = 0
        self.bad = 0
        self.overflow = 0
        self.last_error: str | None = None

    def counts(self) -> DecoderCounts:
        """Return the counters (``lost`` is always 0: the protocol has no sequence)."""
        return DecoderCounts(ok=self.ok, bad=self.bad, lost=0, overflow=self.overflow)

    def reset_sequence(self) -> None:
        """Forget a partial frame (after a reconnect)."""
        self._buf.clear()
        self._in_frame = False
        self._junk = False

    def feed(self, data: bytes) -> list[Decoded]:
        """Consume ``data``; return every frame completed in it, in order."""
        out: list[Decoded] = []
        for byte in data:
            if self._in_frame and len(self._buf) in (2, 4):
                # The stuffed checksum and length values are data whatever they are:
                # 0x0F or 0xF0 there is a checksum of 0x5A or 0xA5, not a frame edge.
                self._append(out, byte)
            elif byte == START:
                if self._in_frame and self._buf:
                    self._reject(out, FramingError('ScienceMode2 frame cut by a second '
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
                self._append(out, byte)
        return out

    def _append(self, out: list[Decoded], byte: int) -> None:
        self._buf.append(byte)
        if len(self._buf) > 5 + MAX_STUFFED_PAYLOAD * 2:
            self.overflow += 1
            self._reject(out, LengthError('ScienceMode2 frame longer than any packet'))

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
        self.bad += 1
        self.last_error = str(err)
        out.append(Decoded(None, err))

    def _flush_junk(self) -> None:
        if self._junk:
            self.bad += 1
            self.last_error = 'bytes outside a ScienceMode2 frame'
            self._junk = False


# --- command data -------------------------------------------------------------------
def init_data(version: int) -> bytes:
    """Return the data of Init (device -> PC): the protocol version number."""
    return _U8.pack(version)


def result_data(result: int) -> bytes:
    """Return the data of a response with only a result code (signed byte)."""
    return _I8.pack(int(result))


def init_channel_list_data(config: ChannelListConfig) -> bytes:
    """Return the data of InitChannelListMode (7 bytes)."""
    t1 = int(round((config.main_interval_ms - 1.0) * 2))
    t2 = int(round((config.inter_pulse_ms - 1.5) * 2))
    return _INIT_CLM.pack(config.low_frequency_factor, channel_mask(config.channels),
                          channel_mask(config.low_frequency_channels), t2, t1, 0)


def parse_init_channel_list(data: bytes) -> ChannelListConfig:
    """
    Parse InitChannelListMode data as the device reads it.

    Intervals below the 8 ms minimum "of the current software version" are read
    as 8 ms (the coded range itself allows 1.5 ms and 1 ms): common clients send
    an inter pulse interval of 2 ms for single pulses, where it plays no part.

    :raises LengthError: for a data size other than 7 bytes.
    :raises ConfigError: for a main interval coded 0 (one shot channel list mode,
        which wrist_fes does not use), above 2048, no active channel, or a low
        frequency factor above 7.
    """
    if len(data) != _INIT_CLM.size:
        raise LengthError(f'InitChannelListMode carries {len(data)} data bytes: allowed 7')
    lff, active, low, t2, t1, _execution = _INIT_CLM.unpack(data)
    if not 1 <= t1 <= 2048:
        raise ConfigError(f'main stimulation interval coded {t1} is out of range: allowed 1 to '
                          '2048 (0, one shot channel list mode, is not supported here)')
    return ChannelListConfig(channels=channels_of(active),
                             main_interval_ms=max(t1 * 0.5 + 1.0, MAIN_INTERVAL_MIN_MS),
                             inter_pulse_ms=max(t2 * 0.5 + 1.5, INTER_PULSE_MIN_MS),
                             low_frequency_channels=channels_of(low),
                             low_frequency_factor=lff)


def start_channel_list_data(settings: list[ChannelSetting]) -> bytes:
    """
    Return the data of StartChannelListMode (4 bytes per active channel, in order).

    :raises ConfigError: for a pulse width outside 0-500 us or a current outside 0-130 mA.
    """
    out = bytearray()
    for s in settings:
        _check_setting(s)
        out += _CHANNEL.pack(int(s.group), s.pulse_width_us, s.current_ma)
    return bytes(out)


def parse_start_channel_list(data: bytes) -> list[ChannelSetting]:
    """
    Parse StartChannelListMode data into one setting per channel.

    :raises LengthError: if the data are not a whole number of 4-byte entries.
    :raises ConfigError: for a value out of range.
    """
    if not data or len(data) % _CHANNEL.size:
        raise LengthError(f'StartChannelListMode carries {len(data)} data bytes: allowed a '
                          'multiple of 4, at least 4')
    settings = []
    for offset in range(0, len(data), _CHANNEL.size):
        group, width, current = _CHANNEL.unpack_from(data, offset)
        if group not in PulseGroup._value2member_map_:
            raise ConfigError(f'pulse group {group} is out of range: allowed 0 to 2')
        setting = ChannelSetting(width, current, PulseGroup(group))
        _check_setting(setting)
        settings.append(setting)
    return settings


def _check_setting(s: ChannelSetting) -> None:
    if not (isinstance(s.pulse_width_us, int) and 0 <= s.pulse_width_us <= PULSE_WIDTH_MAX_US):
        raise ConfigError(f'pulse_width_us={s.pulse_width_us!r} is out of range: allowed '
                          f'0 to {PULSE_WIDTH_MAX_US} us')
    if not (isinstance(s.current_ma, int) and 0 <= s.current_ma <= CURRENT_MAX_MA):
        raise ConfigError(f'current_ma={s.current_ma!r} is out of range: allowed 0 to '
                          f'{CURRENT_MAX_MA} mA')


def delivered_width_us(pulse_width_us: int) -> int:
    """Return the width the device delivers for a commanded one (under 20 us becomes 20)."""
    return max(int(pulse_width_us), PULSE_WIDTH_FLOOR_US)


def parse_result(packet: Packet) -> int:
    """
    Return the signed result byte of a response or StimulationError packet.

    :raises LengthError: if the packet carries no result byte.
    """
    if not packet.data:
        raise LengthError(f'command {packet.command} carries no result byte')
    return _I8.unpack_from(packet.data)[0]


def parse_get_mode_ack(packet: Packet) -> tuple[int, StimulationMode | None]:
    """Return (result, mode) of GetStimulationModeAck (mode None unless result is 0)."""
    result = parse_result(packet)
    if result != 0 or len(packet.data) < _GET_MODE_ACK.size:
        return result, None
    return result, StimulationMode(_GET_MODE_ACK.unpack_from(packet.data)[1])


def get_mode_ack_data(mode: StimulationMode) -> bytes:
    """Return the data of a successful GetStimulationModeAck."""
    return _GET_MODE_ACK.pack(0, int(mode))


def parse_single_pulse(data: bytes) -> tuple[int, ChannelSetting]:
    """
    Parse SinglePulse data into (channel number 1-8, setting).

    :raises LengthError: for a data size other than 4.
    :raises ConfigError: for a channel or value out of range.
    """
    if len(data) != _SINGLE_PULSE.size:
        raise LengthError(f'SinglePulse carries {len(data)} data bytes: allowed 4')
    channel, width, current = _SINGLE_PULSE.unpack(data)
    if channel >= CHANNELS:
        raise ConfigError(f'SinglePulse channel {channel} is out of range: allowed 0 to 7')
    setting = ChannelSetting(width, current)
    _check_setting(setting)
    return channel + 1, setting


def command_name(command: int) -> str:
    """Return the description's name of a command number (or the number)."""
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
        raise UnknownTypeError(f'ScienceMode2 command {command} is unknown') from None
