# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The WebSocket wire format (RFC 6455), as much of it as the console needs.

Server side only: the opening handshake's accept key (section 4.2.2), frames
encoded unmasked (server to client) and decoded from a byte stream with the
client's mask required (section 5.1), text, close, ping and pong; fragmented
messages are reassembled. No extensions, no compression.
"""

import base64
from dataclasses import dataclass
import hashlib
import struct

from wrist_fes.errors import WristFesError

GUID = '258EAFA5-E914-47DA-95CA-C5AB0DC85B11'
OP_CONTINUATION, OP_TEXT, OP_BINARY, OP_CLOSE, OP_PING, OP_PONG = 0x0, 0x1, 0x2, 0x8, 0x9, 0xA
CONTROL_OPS = (OP_CLOSE, OP_PING, OP_PONG)
DATA_OPS = (OP_TEXT, OP_BINARY)
CLOSE_NORMAL, CLOSE_PROTOCOL, CLOSE_TOO_BIG, CLOSE_POLICY = 1000, 1002, 1009, 1008
MAX_MESSAGE_BYTES = 64 * 1024  # the console's messages are a few hundred bytes
_U16 = struct.Struct('!H')
_U64 = struct.Struct('!Q')


class WebSocketError(WristFesError):
    """A frame broke RFC 6455 or the console's size limit; ``code`` is the close code."""

    def __init__(self, message: str, code: int = CLOSE_PROTOCOL) -> None:
        super().__init__(message)
        self.code = code


@dataclass(frozen=True)
class Message:
    """One complete message: opcode (OP_TEXT, OP_BINARY, OP_CLOSE, OP_PING, OP_PONG), data."""

    opcode: int
    data: bytes

    @property
    def text(self) -> str:
        """Return the data decoded as UTF-8 (a text message is valid UTF-8)."""
        return self.data.decode('utf-8')


def accept_key(client_key: str) -> str:
    """Return Sec-WebSocket-Accept for a client's Sec-WebSocket-Key (RFC 6455 4.2.2)."""
    digest = hashlib.sha1((client_key.strip() + GUID).encode('ascii')).digest()
    return base64.b64encode(digest).decode('ascii')


def valid_client_key(client_key: str) -> bool:
    """Return True if the key is base64 of 16 bytes, as section 4.1 requires."""
    try:
        return len(base64.b64decode(client_key.strip(), validate=True)) == 16
    except (ValueError, TypeError):
        return False


def encode_frame(opcode: int, payload: bytes = b'') -> bytes:
    """Return one final, unmasked frame (server to client)."""
    size = len(payload)
    head = bytes([0x80 | opcode])
    if size < 126:
        head += bytes([size])
    elif size < 1 << 16:
        head += bytes([126]) + _U16.pack(size)
    else:
        head += bytes([127]) + _U64.pack(size)
    return head + payload


def encode_text(text: str) -> bytes:
    """Return a text frame."""
    return encode_frame(OP_TEXT, text.encode('utf-8'))


def encode_close(code: int = CLOSE_NORMAL, reason: str = '') -> bytes:
    """Return a close frame with a status code and a reason (at most 123 bytes)."""
    return encode_frame(OP_CLOSE, _U16.pack(code) + reason.encode('utf-8')[:123])


def close_code(message: Message) -> int | None:
    """Return the status code of a close message (None if it carries none)."""
    return _U16.unpack(message.data[:2])[0] if len(message.data) >= 2 else None


def unmask(payload: bytes, key: bytes) -> bytes:
    """XOR ``payload`` with the 4-byte masking key (section 5.3)."""
    if not payload:
        return b''
    repeated = (key * (len(payload) // 4 + 1))[:len(payload)]
    return (int.from_bytes(payload, 'big') ^ int.from_bytes(repeated, 'big')).to_bytes(
        len(payload), 'big')


class FrameDecoder:
    """
    Decode client frames from a byte stream into complete messages.

    :param max_message_bytes: a longer message raises WebSocketError (code 1009).
    """

    def __init__(self, max_message_bytes: int = MAX_MESSAGE_BYTES) -> None:
        self.max_message_bytes = max_message_bytes
        self._buffer = b''
        self._parts: list[bytes] = []
        self._opcode: int | None = None

    def feed(self, data: bytes) -> list[Message]:
        """
        Add received bytes; return the messages completed by them.

        :raises WebSocketError: on an unmasked, reserved-bit, oversized or out-of-order frame.
        """
        self._buffer += data
        messages: list[Message] = []
        while True:
            frame = self._next_frame()
            if frame is None:
                return messages
            message = self._assemble(*frame)
            if message is not None:
                messages.append(message)

    def _next_frame(self) -> tuple[bool, int, bytes] | None:
        buf = self._buffer
        if len(buf) < 2:
            return None
        fin, opcode, masked, size = buf[0] & 0x80, buf[0] & 0x0F, buf[1] & 0x80, buf[1] & 0x7F
        if buf[0] & 0x70:
            raise WebSocketError(f'reserved bits set in frame header 0x{buf[0]:02x} '
                                 '(no extension was negotiated)')
        if not masked:
            raise WebSocketError('client frame not masked (RFC 6455 5.1 requires it)')
        offset = 2
        if size == 126:
            if len(buf) < 4:
                return None
            size, offset = _U16.unpack(buf[2:4])[0], 4
        elif size == 127:
            if len(buf) < 10:
                return None
            size, offset = _U64.unpack(buf[2:10])[0], 10
        if opcode in CONTROL_OPS and (size > 125 or not fin):
            raise WebSocketError(f'control frame 0x{opcode:x} of {size} bytes or fragmented '
                                 '(allowed: final, at most 125 bytes)')
        if size > self.max_message_bytes:
            raise WebSocketError(f'frame of {size} bytes: allowed at most '
                                 f'{self.max_message_bytes}', CLOSE_TOO_BIG)
        end = offset + 4 + size
        if len(buf) < end:
            return None
        key, payload = buf[offset:offset + 4], buf[offset + 4:end]
        self._buffer = buf[end:]
        return bool(fin), opcode, unmask(payload, key)

    def _assemble(self, fin: bool, opcode: int, payload: bytes) -> Message | None:
        if opcode in CONTROL_OPS:
            return Message(opcode, payload)
        if opcode == OP_CONTINUATION:
            if self._opcode is None:
                raise WebSocketError('continuation frame without a message to continue')
        elif opcode in DATA_OPS:
            if self._opcode is not None:
                raise WebSocketError('new data frame while a fragmented message is open')
            self._opcode = opcode
        else:
            raise WebSocketError(f'unknown opcode 0x{opcode:x} (allowed 0x0-0x2, 0x8-0xA)')
        self._parts.append(payload)
        if sum(len(p) for p in self._parts) > self.max_message_bytes:
            raise WebSocketError(f'message over {self.max_message_bytes} bytes', CLOSE_TOO_BIG)
        if not fin:
            return None
        message = Message(self._opcode, b''.join(self._parts))
        self._opcode, self._parts = None, []
        if message.opcode == OP_TEXT:
            try:
                message.text
            except UnicodeDecodeError as err:
                raise WebSocketError(f'text message is not valid UTF-8: {err}', 1007) from err
        return message
