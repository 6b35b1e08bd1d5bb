# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The console's WebSocket codec against RFC 6455's own examples and its rules."""

import os

from hypothesis import given, strategies as st
import pytest

from wrist_fes.console import websocket as ws


def _masked(opcode: int, payload: bytes, fin: bool = True, key: bytes = b'\x37\xfa\x21\x3d'
            ) -> bytes:
    size = len(payload)
    head = bytes([(0x80 if fin else 0) | opcode])
    if size < 126:
        head += bytes([0x80 | size])
    elif size < 1 << 16:
        head += bytes([0x80 | 126]) + size.to_bytes(2, 'big')
    else:
        head += bytes([0x80 | 127]) + size.to_bytes(8, 'big')
    return head + key + ws.unmask(payload, key)


def test_accept_key_of_the_rfc_example():
    # RFC 6455 section 1.3: this key gives this accept value.
    assert ws.accept_key('dGhlIHNhbXBsZSBub25jZQ==') == 's3pPLMBiTxaQ9kYGzzhZRbK+xOo='
    assert ws.valid_client_key('dGhlIHNhbXBsZSBub25jZQ==')
    assert not ws.valid_client_key('short')
    assert not ws.valid_client_key('not base64 !!')


def test_masked_hello_of_the_rfc_example_decodes():
    # RFC 6455 section 5.7: a single-frame masked text message "Hello".
    frame = bytes([0x81, 0x85, 0x37, 0xfa, 0x21, 0x3d, 0x7f, 0x9f, 0x4d, 0x51, 0x58])
    assert ws.FrameDecoder().feed(frame) == [ws.Message(ws.OP_TEXT, b'Hello')]


def test_unmasked_server_frames_of_the_rfc_examples():
    assert ws.encode_text('Hello') == bytes([0x81, 0x05]) + b'Hello'
    assert ws.encode_frame(ws.OP_PONG, b'Hello')[:2] == bytes([0x8a, 0x05])
    assert ws.encode_frame(ws.OP_BINARY, bytes(256))[:4] == bytes([0x82, 0x7e, 0x01, 0x00])
    assert ws.encode_frame(ws.OP_BINARY, bytes(65536))[:10] == bytes(
        [0x82, 0x7f, 0, 0, 0, 0, 0, 1, 0, 0])


def test_fragmented_message_with_a_ping_in_between():
    # RFC 6455 section 5.4: control frames may come between the fragments.
    data = (_masked(ws.OP_TEXT, b'Hel', fin=False) + _masked(ws.OP_PING, b'x')
            + _masked(ws.OP_CONTINUATION, b'lo'))
    assert ws.FrameDecoder().feed(data) == [ws.Message(ws.OP_PING, b'x'),
                                            ws.Message(ws.OP_TEXT, b'Hello')]


@given(st.binary(max_size=70000), st.integers(1, 50))
def test_any_payload_survives_any_split_of_the_stream(payload, chunk):
    data = _masked(ws.OP_BINARY, payload, key=os.urandom(4))
    decoder = ws.FrameDecoder(max_message_bytes=1 << 20)
    messages = []
    for i in range(0, len(data), max(1, len(data) // chunk)):
        messages += decoder.feed(data[i:i + max(1, len(data) // chunk)])
    assert messages == [ws.Message(ws.OP_BINARY, payload)]


@pytest.mark.parametrize('frame,words', [
    (bytes([0x81, 0x05]) + b'Hello', 'not masked'),
    (bytes([0xc1, 0x80, 0, 0, 0, 0]), 'reserved bits'),
    (_masked(ws.OP_PING, bytes(126)), 'control frame'),
    (_masked(ws.OP_CLOSE, b'', fin=False), 'control frame'),
    (_masked(ws.OP_CONTINUATION, b'x'), 'continuation'),
    (_masked(0x3, b'x'), 'unknown opcode'),
    (_masked(ws.OP_TEXT, b'\xff\xfe'), 'UTF-8'),
])
def test_bad_frames_are_refused_with_the_reason(frame, words):
    with pytest.raises(ws.WebSocketError, match=words):
        ws.FrameDecoder().feed(frame)


def test_oversized_frames_and_messages_close_with_1009():
    with pytest.raises(ws.WebSocketError) as err:
        ws.FrameDecoder(max_message_bytes=10).feed(_masked(ws.OP_TEXT, bytes(11)))
    assert err.value.code == ws.CLOSE_TOO_BIG
    decoder = ws.FrameDecoder(max_message_bytes=10)
    decoder.feed(_masked(ws.OP_TEXT, bytes(6), fin=False))
    with pytest.raises(ws.WebSocketError) as err:
        decoder.feed(_masked(ws.OP_CONTINUATION, bytes(6)))
    assert err.value.code == ws.CLOSE_TOO_BIG


def test_close_frame_round_trip():
    frame = ws.encode_close(1008, 'policy')
    message = ws.FrameDecoder().feed(_masked(ws.OP_CLOSE, frame[2:]))[0]
    assert ws.close_code(message) == 1008 and message.data[2:] == b'policy'
    assert ws.close_code(ws.Message(ws.OP_CLOSE, b'')) is None
