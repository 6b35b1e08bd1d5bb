# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Wire protocol v1: the byte-exact vectors, and a decoder that never crashes."""

import json
from pathlib import Path

from hypothesis import given, settings, strategies as st
import pytest

from wrist_fes.errors import CrcError, FramingError, LengthError, UnknownTypeError
from wrist_fes.protocol import v1 as p

DATA = Path(__file__).resolve().parents[1] / 'data' / 'protocol_v1_vectors.json'
SHARED = Path(__file__).resolve().parents[3] / 'shared' / 'protocol_v1_vectors.json'
VECTORS = json.loads(DATA.read_text())
CLASSES = {1: p.Sample, 2: p.Status, 3: p.Ack, 16: p.SetPulseWidth, 17: p.Arm,
           18: p.Configure, 19: p.Stop}


def _message(frame):
    fields = dict(frame['fields'])
    if frame['type'] == p.MsgType.ARM:
        fields['arm'] = bool(fields['arm'])
    return CLASSES[frame['type']](**fields)


def test_vector_copy_matches_shared_spec_when_present():
    if not SHARED.exists():
        pytest.skip('shared spec folder not present (clean clone)')
    assert json.loads(SHARED.read_text()) == VECTORS


def test_crc_check_value():
    assert p.crc16(b'123456789') == int(VECTORS['crc_check']['crc16_ccitt_false'], 16) == 0x29B1


@pytest.mark.parametrize('frame', VECTORS['frames'], ids=lambda f: f['name'])
def test_encoder_reproduces_vector(frame):
    message = _message(frame)
    assert p.encode_payload(message).hex() == frame['payload_hex']
    assert p.encode_frame(message, frame['seq']).hex() == frame['wire_hex']


@pytest.mark.parametrize('frame', VECTORS['frames'], ids=lambda f: f['name'])
def test_decoder_reproduces_vector(frame):
    wire = bytes.fromhex(frame['wire_hex'])
    packet = p.decode_frame(wire[:-1])
    assert packet.seq == frame['seq']
    assert packet.message == _message(frame)
    decoder = p.StreamDecoder()
    assert decoder.feed(wire) == [packet]
    assert decoder.counts() == p.DecoderCounts(ok=1, bad=0, lost=0, overflow=0)


def test_all_vectors_as_one_stream_count_no_loss_within_a_direction():
    device = [f for f in VECTORS['frames'] if f['type'] < 0x10]
    decoder = p.StreamDecoder()
    stream = b''.join(bytes.fromhex(f['wire_hex']) for f in device)
    packets = decoder.feed(stream)
    assert [pk.message for pk in packets] == [_message(f) for f in device]
    # seq 7, 255, 8, 9: gaps 255->8 counts 8 lost (0..7), 7->255 counts 247.
    assert decoder.lost == (255 - 7 - 1) + (8 - 255 - 1) % 256


def test_decoder_rejects_bad_crc():
    wire = bytearray(bytes.fromhex(VECTORS['frames'][4]['wire_hex']))
    raw = bytearray(p.cobs.decode(bytes(wire[:-1])))
    raw[-1] ^= 0x01
    with pytest.raises(CrcError, match='CRC'):
        p.decode_frame(p.cobs.encode(bytes(raw)))


def test_decoder_rejects_short_and_unknown_and_wrong_length():
    with pytest.raises(FramingError, match='shorter'):
        p.decode_frame(p.cobs.encode(b'\x01\x02'))
    body = b'\x7f\x00'
    with pytest.raises(UnknownTypeError, match='0x7f'):
        p.decode_frame(p.cobs.encode(body + p.crc16(body).to_bytes(2, 'little')))
    body = b'\x10\x00\x01'
    with pytest.raises(LengthError, match='SET_PULSE_WIDTH payload is 1 bytes, expected 2'):
        p.decode_frame(p.cobs.encode(body + p.crc16(body).to_bytes(2, 'little')))


def test_decoder_resynchronises_after_garbage():
    good = bytes.fromhex(VECTORS['frames'][5]['wire_hex'])
    decoder = p.StreamDecoder()
    packets = decoder.feed(b'\x13\x37\xff' * 5 + b'\x00' + good)
    assert [pk.message for pk in packets] == [p.SetPulseWidth(350)]
    assert decoder.bad == 1


def test_overlong_frame_is_dropped_and_counted():
    decoder = p.StreamDecoder(max_frame_bytes=16)
    good = bytes.fromhex(VECTORS['frames'][5]['wire_hex'])
    packets = decoder.feed(b'\x05' * 40 + b'\x00' + good)
    assert [pk.message for pk in packets] == [p.SetPulseWidth(350)]
    assert decoder.overflow == 1


messages = st.one_of(
    st.builds(p.SetPulseWidth, st.integers(0, 65535)),
    st.builds(p.Arm, st.booleans()),
    st.builds(p.Configure, *[st.integers(0, 65535)] * 4),
    st.just(p.Stop()),
    st.builds(p.Ack, st.integers(0, 255), st.integers(0, 255)),
    st.builds(p.Sample, st.integers(0, 2**32 - 1), *[st.integers(-32768, 32767)] * 6,
              st.integers(0, 65535), st.integers(0, 255)),
)


@settings(max_examples=300, deadline=None)
@given(messages, st.integers(0, 255))
def test_round_trip_every_message(message, seq):
    packets = p.StreamDecoder().feed(p.encode_frame(message, seq))
    assert packets == [p.Packet(seq=seq, message=message)]


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=300))
def test_random_bytes_never_crash_and_next_valid_frame_decodes(noise):
    decoder = p.StreamDecoder()
    decoder.feed(noise)
    good = p.encode_frame(p.SetPulseWidth(123), 42)
    packets = decoder.feed(b'\x00' + good)
    assert packets[-1] == p.Packet(seq=42, message=p.SetPulseWidth(123))


@settings(max_examples=300, deadline=None, derandomize=True)
@given(messages, st.integers(0, 255), st.data())
def test_bit_flips_and_truncation_are_detected_never_raised(message, seq, data):
    wire = bytearray(p.encode_frame(message, seq))
    if data.draw(st.booleans()):
        index = data.draw(st.integers(0, len(wire) - 2))
        wire[index] ^= 1 << data.draw(st.integers(0, 7))
    else:
        wire = wire[:data.draw(st.integers(1, len(wire) - 2))] + b'\x00'
    decoder = p.StreamDecoder()
    packets = decoder.feed(bytes(wire))
    assert packets == [], f'corrupted frame {bytes(wire).hex()} decoded as {packets}'
    assert decoder.bad >= 1
    follow = decoder.feed(p.encode_frame(p.Arm(False), 1))
    assert follow == [p.Packet(seq=1, message=p.Arm(False))]


def test_frame_with_line_noise_glued_before_it_is_recovered():
    good = p.encode_frame(p.Sample(5, 1, 2, 16384, 0, 0, 0, 100, 1), 11)
    decoder = p.StreamDecoder()
    packets = decoder.feed(b'\x00\x13\x37\xfe' + good)
    assert packets == [p.Packet(11, p.Sample(5, 1, 2, 16384, 0, 0, 0, 100, 1))]
    assert (decoder.bad, decoder.resynced, decoder.ok) == (1, 1, 1)


@settings(max_examples=200, deadline=None, derandomize=True)
@given(st.binary(min_size=1, max_size=40).filter(lambda b: 0 not in b), messages)
def test_any_noise_prefix_never_yields_a_wrong_message(noise, message):
    decoder = p.StreamDecoder()
    packets = decoder.feed(b'\x00' + noise + p.encode_frame(message, 3))
    assert all(pk == p.Packet(3, message) for pk in packets)
