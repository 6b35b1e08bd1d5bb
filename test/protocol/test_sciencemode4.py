# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The ScienceMode4 codec against byte examples built by Hasomed's own C library.

Every frame in test/data/sciencemode4_examples.txt was printed by
test/data/sciencemode4_examples.c, which calls the packet builders of Hasomed's
ScienceMode4 C library (ScienceMode4_c_library, commit 0cb1201): ``smpt_build_cmd``
and ``smpt_build_ack`` (src/general/packet/smpt_packet_general.c, framing in
smpt_packet_internal.c: ``smpt_build_packet``, ``smpt_insert_header``, ``smpt_compute_checksum``),
``smpt_build_ml_init``, ``smpt_build_ml_update`` (points by ``smpt_insert_ll_point``),
``smpt_build_ml_get_current_data`` (src/mid-level/smpt_ml_packet_client.c),
``smpt_build_ml_get_current_data_ack`` (smpt_ml_packet_server.c) and the general acks
``smpt_build_get_stim_status_ack``, ``smpt_build_get_device_id_ack``,
``smpt_build_get_extended_version_ack`` (src/general/packet/smpt_packet_server.c).
Our codec was written from the P24 Instructions for Use, so these check it against an
independent implementation. The same examples check the science-mode-4 package
(test/link/test_sciencemode4_library.py).
"""

from pathlib import Path

import pytest
from wrist_fes.errors import ConfigError, CrcError, FramingError, LengthError, ProtocolError
from wrist_fes.protocol import sciencemode4 as sm4

EXAMPLES_FILE = Path(__file__).parents[1] / 'data' / 'sciencemode4_examples.txt'
P, C = sm4.Point, sm4.ChannelConfig
BIPHASIC_25 = (P(250, 25.0), P(250, -25.0))
ELECTRODE_ETC = sm4.CurrentData(
    result=0, active=(False, True, False, False, False, False, False, False),
    states=(sm4.ChannelState.ELECTRODE_ERROR, 0, 0, sm4.ChannelState.PULSE_TIMEOUT_ERROR, 0, 0,
            sm4.ChannelState.PULSE_LOW_CURRENT_ERROR, 0))
EXPECTED = {
    # the C library's label (test/data/sciencemode4_examples.txt): number, command, data
    'get_stim_status pn1': (1, 62, b''),
    'get_device_id pn2': (2, 52, b''),
    'get_extended_version pn3': (3, 68, b''),
    'ml_stop pn5': (5, 34, b''),
    'ml_stop pn60': (60, 34, b''),  # the prefix byte 60 << 2 = 0xF0 goes out stuffed
    'ml_init stop_all pn4': (4, 30, b'\x01'),
    'ml_init continue pn0': (0, 30, b'\x00'),
    'ml_update ch1 20ms 250us +-25mA pn6': (  # 250 us: the point's first byte 0x0F, stuffed
        6, 32, sm4.ml_update_data({1: C(20.0, BIPHASIC_25)})),
    'ml_update ch1 20ms 250us +-0mA pn7': (
        7, 32, sm4.ml_update_data({1: C(20.0, (P(250, 0.0), P(250, 0.0)))})),
    'ml_update ch3 25ms 100us +-12.5mA ramp3 pn60': (
        60, 32, sm4.ml_update_data({3: C(25.0, (P(100, 12.5), P(100, -12.5)), ramp=3)})),
    'ml_update ch8 20ms 350us +-25mA pn9': (
        9, 32, sm4.ml_update_data({8: C(20.0, (P(350, 25.0), P(350, -25.0)))})),
    'ml_get_current_data channels pn8': (8, 36, b'\x04'),
    'ml_get_current_data_ack ch1 running pn8': (8, 37, sm4.ml_get_current_data_ack_data(
        sm4.CurrentData(0, (True,) + (False,) * 7, (sm4.ChannelState.OK,) * 8))),
    'ml_get_current_data_ack ch1 electrode ch4 timeout ch7 lowcurrent ch2 running pn9': (
        9, 37, sm4.ml_get_current_data_ack_data(ELECTRODE_ETC)),
    'ml_init_ack ok pn4': (4, 31, b'\x00'),
    'ml_update_ack ok pn6': (6, 33, b'\x00'),
    'ml_update_ack parameter_error pn6': (6, 33, b'\x02'),
    'ml_update_ack not_initialized pn7': (7, 33, b'\x07'),
    'ml_stop_ack ok pn5': (5, 35, b'\x00'),
    'general_error transfer pn0': (0, 66, b'\x01'),
    'unknown_cmd pn11': (11, 67, b'\x0b'),
    'get_stim_status_ack uninitialized hv_off pn1': (1, 63, sm4.stim_status_ack_data(
        sm4.StimStatus.NO_LEVEL_INITIALIZED, sm4.HighVoltage.OFF)),
    'get_stim_status_ack ml_running hv150 pn12': (12, 63, sm4.stim_status_ack_data(
        sm4.StimStatus.MID_LEVEL_RUNNING, sm4.HighVoltage.V150)),
    'get_device_id_ack VIRTUALP24 pn2': (2, 53, sm4.device_id_ack_data('VIRTUALP24')),
    'get_extended_version_ack fw1.2.3 smpt4.0.0 hash1a2b3c4d git valid pn3': (
        3, 69, sm4.extended_version_ack_data(sm4.Version((1, 2, 3), (4, 0, 0), 0x1A2B3C4D))),
}


def c_library_examples() -> dict[str, bytes]:
    """Return {label: wire bytes} as the C library printed them."""
    lines = EXAMPLES_FILE.read_text(encoding='ascii').splitlines()
    return {label: bytes.fromhex(wire) for label, wire in (ln.split(': ', 1) for ln in lines)}


WIRE = c_library_examples()
EXAMPLES = [(label, *EXPECTED[label], WIRE[label]) for label in WIRE]
IDS = [e[0] for e in EXAMPLES]


def test_every_c_library_example_is_checked():
    assert set(WIRE) == set(EXPECTED) and len(WIRE) == 25


@pytest.mark.parametrize('what,number,command,data,wire', EXAMPLES, ids=IDS)
def test_encode_matches_the_c_library(what, number, command, data, wire):
    assert sm4.encode(number, command, data) == wire


@pytest.mark.parametrize('what,number,command,data,wire', EXAMPLES, ids=IDS)
def test_decode_reads_the_c_library(what, number, command, data, wire):
    assert sm4.decode(wire) == sm4.Packet(number, command, data)


def test_stream_decoder_splits_the_c_library_frames_and_counts_junk():
    """The whole set, back to back with junk between two, comes out in order."""
    frames = [e[4] for e in EXAMPLES]
    stream = b''.join(frames[:3]) + b'\x13\x37' + b''.join(frames[3:])
    decoder = sm4.StreamDecoder()
    out = decoder.feed(stream[:17]) + decoder.feed(stream[17:])
    assert [d.packet for d in out] == [sm4.Packet(e[1], e[2], e[3]) for e in EXAMPLES]
    assert decoder.ok == len(EXAMPLES) and decoder.bad == 1


def test_stuffed_header_bytes_are_data_not_frame_edges():
    """A stuffed checksum byte equal to the stop byte (checksum byte 0x5A) is not an edge."""
    for number in range(64):
        wire = sm4.encode(number, sm4.Command.ML_GET_CURRENT_DATA, b'\x04')
        if sm4.STOP in wire[1:9] or sm4.START in wire[1:9]:
            break
    else:
        pytest.fail('no packet number gives a stop or start byte in the stuffed header')
    decoder = sm4.StreamDecoder()
    assert [d.packet for d in decoder.feed(wire)] == [sm4.Packet(number, 36, b'\x04')]


def test_crc_check_value_and_the_ifu_stuffing_example():
    assert sm4.crc16(b'123456789') == 0x31C3  # the CRC-16/XMODEM catalogue check value
    assert sm4.stuff(b'\xf0') == b'\x81\xa5'  # IFU p. 17: "0xF0 is stuffed to 0x81, 0xA5"
    assert sm4.unstuff(b'\x81\xa5\x81\x5a\x81\xd4') == b'\xf0\x0f\x81'


def test_ml_update_and_points_round_trip():
    channels = {2: C(20.0, BIPHASIC_25), 5: C(0.5, (P(0, 0.0),), ramp=15),
                7: C(8191.5, (P(4095, -130.0), P(10, 130.0)), fine_period=True)}
    assert sm4.parse_ml_update(sm4.ml_update_data(channels)) == channels
    assert sm4.parse_point(sm4.point_data(P(4095, -130.0))) == P(4095, -130.0)


@pytest.mark.parametrize('bad', [
    lambda: P(4096, 1.0), lambda: P(-1, 1.0), lambda: P(100, 130.5), lambda: P(100, 12.25),
    lambda: C(0.0, BIPHASIC_25), lambda: C(16383.5, BIPHASIC_25), lambda: C(20.25, BIPHASIC_25),
    lambda: C(20.0, ()), lambda: C(20.0, (P(10, 1.0),) * 17), lambda: C(20.0, BIPHASIC_25, 16),
    lambda: sm4.ml_update_data({9: C(20.0, BIPHASIC_25)}), lambda: sm4.encode(64, 32),
    lambda: sm4.encode(0, 1024), lambda: sm4.device_id_ack_data('P24'),
])
def test_values_out_of_range_are_config_errors(bad):
    with pytest.raises(ConfigError, match='allowed|ASCII'):
        bad()


def test_the_pulse_width_floor_covers_zero():
    """C library (smpt_definitions_data_types.h, Smpt_point): "Every value < 10 = 10 us"."""
    assert [sm4.delivered_time_us(t) for t in (0, 1, 9, 10, 11)] == [10, 10, 10, 10, 11]
    assert C(20.0, (P(0, 0.0), P(3, 0.0))).pattern_us == 20


def test_bad_frames_raise_the_right_errors():
    wire = bytearray(WIRE['ml_init stop_all pn4'])
    with pytest.raises(FramingError):
        sm4.decode(bytes(wire[:-1]))
    with pytest.raises(LengthError, match='length field'):
        sm4.decode(bytes(wire[:-2] + wire[-1:]))
    flipped = bytearray(wire)
    flipped[-2] ^= 0x01
    with pytest.raises(CrcError):
        sm4.decode(bytes(flipped))
    unstuffed = bytearray(wire)
    unstuffed[1] = 0x00
    with pytest.raises(FramingError, match='not stuffed'):
        sm4.decode(bytes(unstuffed))
    with pytest.raises(LengthError):
        sm4.parse_ml_update(bytes.fromhex('01100050'))  # announces 2 points, carries none
    with pytest.raises(LengthError):
        sm4.parse_ml_update(sm4.ml_update_data({1: C(20.0, BIPHASIC_25)}) + b'\x00')
    with pytest.raises(ProtocolError, match='selection'):
        sm4.parse_ml_get_current_data_ack(bytes.fromhex('00020000000000'))


def test_current_data_ack_round_trip():
    assert sm4.parse_ml_get_current_data_ack(
        sm4.ml_get_current_data_ack_data(ELECTRODE_ETC)) == ELECTRODE_ETC
