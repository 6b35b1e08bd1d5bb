# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The ScienceMode2 codec against byte examples written from the protocol description.

Each expected frame below was worked out from the description's rules (packet
structure, byte stuffing, CRC-8 with polynomial 0x07 over the stuffed body) by a
polynomial long division, not by this codec; two were also checked by hand (the
watchdog and the Init frame, see docs/rehastim2.md).
"""

import pytest
from wrist_fes.errors import ConfigError, CrcError, FramingError, LengthError
from wrist_fes.protocol import sciencemode2 as sm2

EXAMPLES = [
    # (what, number, command, data, wire bytes)
    ('Watchdog', 0, 4, b'', 'f0 81 49 81 57 00 04 0f'),
    ('Init, version 1', 0, 1, b'\x01', 'f0 81 47 81 56 00 01 01 0f'),
    ('InitAck, result 0', 0, 2, b'\x00', 'f0 81 7f 81 56 00 02 00 0f'),
    ('InitChannelListMode ch1, t1 20 ms, t2 8 ms', 1, 30, bytes.fromhex('0001000d002600'),
     'f0 81 ee 81 5c 01 1e 00 01 00 0d 00 26 00 0f'),
    ('StartChannelListMode 250 us 25 mA', 2, 32, bytes.fromhex('0000fa19'),
     'f0 81 ba 81 53 02 20 00 00 fa 19 0f'),
    ('StartChannelListMode, number 0x0F and 240 us = 0xF0 both stuffed', 15, 32,
     bytes.fromhex('0000f019'), 'f0 81 71 81 5d 81 5a 20 00 00 81 a5 19 0f'),
    ('StartChannelListMode 0 us 0 mA', 3, 32, bytes(4), 'f0 81 4a 81 53 03 20 00 00 00 00 0f'),
    ('StartChannelListModeAck ok', 2, 33, b'\x00', 'f0 81 38 81 56 02 21 00 0f'),
    ('StartChannelListModeAck busy (-8)', 2, 33, b'\xf8', 'f0 81 de 81 56 02 21 f8 0f'),
    ('StopChannelListMode', 4, 34, b'', 'f0 81 ef 81 57 04 22 0f'),
    ('StimulationError electrode (-2)', 5, 38, b'\xfe', 'f0 81 b1 81 56 05 26 fe 0f'),
    ('Watchdog whose stuffed checksum is the stop byte', 220, 4, b'', 'f0 81 0f 81 57 dc 04 0f'),
    ('Watchdog whose stuffed checksum is the start byte', 196, 4, b'', 'f0 81 f0 81 57 c4 04 0f'),
]


@pytest.mark.parametrize('what,number,command,data,wire', EXAMPLES, ids=[e[0] for e in EXAMPLES])
def test_encode_matches_the_worked_examples(what, number, command, data, wire):
    assert sm2.encode(number, command, data) == bytes.fromhex(wire)


@pytest.mark.parametrize('what,number,command,data,wire', EXAMPLES, ids=[e[0] for e in EXAMPLES])
def test_decode_reads_the_worked_examples(what, number, command, data, wire):
    assert sm2.decode(bytes.fromhex(wire)) == sm2.Packet(number, command, data)


def test_crc8_check_value_and_description_stuffing_example():
    assert sm2.crc8(b'123456789') == 0xF4  # the CRC-8 (poly 0x07) catalogue check value
    assert sm2.stuff(b'\xf0') == b'\x81\xa5'  # the description's own example
    assert sm2.stuff(b'\x55\x0a') == b'\x55\x0a'  # the stuffing key itself is not escaped
    assert sm2.unstuff(b'\x81\x00\x81\x5f') == b'\x55\x0a'  # extra escapes are understood


def test_channel_list_data_layouts():
    config = sm2.ChannelListConfig(channels=(1,), main_interval_ms=20.0, inter_pulse_ms=8.0)
    assert sm2.init_channel_list_data(config) == bytes.fromhex('0001000d002600')
    assert sm2.parse_init_channel_list(bytes.fromhex('0001000d002600')) == config
    wide = sm2.ChannelListConfig(channels=(2, 7, 8), main_interval_ms=1025.0)
    data = sm2.init_channel_list_data(wide)
    assert data[1] == 0b11000010 and data[4:6] == b'\x08\x00'  # 2048 = MSB 8, LSB 0
    settings = [sm2.ChannelSetting(500, 130), sm2.ChannelSetting(20, 2, sm2.PulseGroup.DOUBLET)]
    assert sm2.start_channel_list_data(settings) == bytes.fromhex('0001f482 01001402')
    assert sm2.parse_start_channel_list(bytes.fromhex('0001f48201001402')) == settings


@pytest.mark.parametrize('kwargs,needle', [
    ({'channels': (0,), 'main_interval_ms': 20.0}, 'channel numbers 1 to 8'),
    ({'channels': (), 'main_interval_ms': 20.0}, 'empty'),
    ({'channels': (1,), 'main_interval_ms': 7.0}, 'main_interval_ms=7.0'),
    ({'channels': (1,), 'main_interval_ms': 20.25}, '0.5 ms steps'),
    ({'channels': (1,), 'main_interval_ms': 20.0, 'low_frequency_factor': 8}, '0 to 7'),
])
def test_channel_list_config_names_the_bad_value(kwargs, needle):
    with pytest.raises(ConfigError, match=needle):
        sm2.ChannelListConfig(**kwargs)


def test_settings_out_of_range_are_refused_with_the_range():
    with pytest.raises(ConfigError, match='0 to 500 us'):
        sm2.start_channel_list_data([sm2.ChannelSetting(501, 10)])
    with pytest.raises(ConfigError, match='0 to 130 mA'):
        sm2.start_channel_list_data([sm2.ChannelSetting(100, 131)])
    with pytest.raises(LengthError, match='multiple of 4'):
        sm2.parse_start_channel_list(b'\x00\x00\x10')


def test_pulse_width_floor_covers_zero():
    assert [sm2.delivered_width_us(w) for w in (0, 5, 19, 20, 350)] == [20, 20, 20, 20, 350]


def test_decode_rejects_corrupt_frames():
    good = bytes.fromhex('f0 81 ba 81 53 02 20 00 00 fa 19 0f')
    with pytest.raises(CrcError):
        sm2.decode(good[:9] + b'\xfb' + good[10:])
    with pytest.raises(LengthError):
        sm2.decode(good[:4] + bytes((good[4] ^ 1,)) + good[5:])
    with pytest.raises(FramingError):
        sm2.decode(good[:1] + b'\x00' + good[2:])


def test_stream_decoder_resynchronises_and_reports_errors():
    dec = sm2.StreamDecoder()
    a = sm2.encode(1, 4)
    b = sm2.encode(2, 32, bytes.fromhex('0000f019'))
    corrupt = bytearray(sm2.encode(3, 4))
    corrupt[6] ^= 0x01
    stream = b'junk' + a + a[:6] + b + bytes(corrupt) + b[:3]  # a cut inside its body
    items = dec.feed(stream[:7]) + dec.feed(stream[7:])
    packets = [i.packet for i in items if i.packet is not None]
    errors = [i.error for i in items if i.error is not None]
    assert packets == [sm2.Packet(1, 4), sm2.Packet(2, 32, bytes.fromhex('0000f019'))]
    assert len(errors) == 2  # the frame cut by a start byte and the bad checksum
    assert dec.counts().ok == 2 and dec.counts().bad == 3  # plus the junk before the first
    rest = dec.feed(b[3:])
    assert [i.packet for i in rest] == [sm2.Packet(2, 32, bytes.fromhex('0000f019'))]


@pytest.mark.parametrize('what,number,command,data,wire', EXAMPLES, ids=[e[0] for e in EXAMPLES])
def test_stream_decoder_reads_every_example_byte_by_byte(what, number, command, data, wire):
    dec = sm2.StreamDecoder()
    items = [i for b in bytes.fromhex(wire) for i in dec.feed(bytes((b,)))]
    assert [i.packet for i in items] == [sm2.Packet(number, command, data)]


def test_result_parsing_is_signed():
    assert sm2.parse_result(sm2.Packet(0, 38, b'\xff')) == sm2.StimulationError.EMERGENCY_SWITCH
    assert sm2.parse_get_mode_ack(sm2.Packet(0, 11, b'\x00\x02')) == (
        0, sm2.StimulationMode.STARTED)
    assert sm2.parse_get_mode_ack(sm2.Packet(0, 11, b'\xf8')) == (-8, None)
