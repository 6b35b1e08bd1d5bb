# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The virtual P24 against the P24's documented behaviour, on a fake clock.

The host side writes the frames Hasomed's C library builds
(test/data/sciencemode4_examples.txt, printed by test/data/sciencemode4_examples.c
through ``smpt_build_cmd``, ``smpt_build_ml_init``, ``smpt_build_ml_update`` and
``smpt_build_ml_get_current_data``), and the emulator's answers are compared with the
responses the same library builds (``smpt_build_ack``, ``smpt_build_get_stim_status_ack``,
``smpt_build_ml_get_current_data_ack``), byte for byte: the emulator is checked
against an implementation that is not our codec.
"""

from pathlib import Path

import pytest
from wrist_fes.errors import ConfigError
from wrist_fes.protocol import sciencemode4 as sm4
from wrist_fes.protocol.v1 import Sample, StreamDecoder
from wrist_fes.sim.p24_device import P24Device

EXAMPLES_FILE = Path(__file__).parents[1] / 'data' / 'sciencemode4_examples.txt'
C_LIB = {label: bytes.fromhex(wire) for label, wire in (
    line.split(': ', 1) for line in EXAMPLES_FILE.read_text(encoding='ascii').splitlines())}
P, C = sm4.Point, sm4.ChannelConfig


class Host:
    """Drive a device on a fake clock and collect its output bytes and its log."""

    def __init__(self, **kwargs):
        self.events = []
        self.dev = P24Device(on_event=lambda kind, t, **f: self.events.append((kind, t, f)),
                             **kwargs)
        self.out = b''
        self.number = 0

    def run_ms(self, ms, step_us=500):
        end = self.dev.t_us + int(ms * 1000)
        while self.dev.t_us < end:
            self.out += self.dev.advance_to(min(end, self.dev.t_us + step_us))

    def take(self) -> bytes:
        out, self.out = self.out, b''
        return out

    def send(self, data: bytes):
        self.dev.receive(data)
        self.out += self.dev.advance_to(self.dev.t_us)

    def command(self, command, data=b''):
        self.number = (self.number + 1) % 64
        self.send(sm4.encode(self.number, command, data))

    def answer(self, ms=2) -> list[sm4.Packet]:
        self.run_ms(ms)
        return [d.packet for d in sm4.StreamDecoder().feed(self.take())]

    def kinds(self, kind):
        return [e for e in self.events if e[0] == kind]

    def wrist_pulses(self, since_us=0):
        return [f for k, t, f in self.events if k == 'pulse' and f['armed'] and t >= since_us]


def update(width_us=250, current_ma=25.0, period_ms=20.0, channel=1, **kw):
    points = (P(width_us, current_ma), P(width_us, -current_ma))
    return sm4.ml_update_data({channel: C(period_ms, points, **kw)})


def initialised(**kwargs) -> Host:
    host = Host(**kwargs)
    host.send(C_LIB['ml_init stop_all pn4'])
    host.run_ms(81)
    assert host.take() == C_LIB['ml_init_ack ok pn4']
    return host


def stimulating(**kwargs) -> Host:
    host = initialised(**kwargs)
    host.send(C_LIB['ml_update ch1 20ms 250us +-25mA pn6'])
    host.run_ms(1)
    assert host.take() == C_LIB['ml_update_ack ok pn6']
    return host


def test_answers_the_c_library_commands_with_the_c_library_responses():
    host = Host()
    host.send(C_LIB['get_stim_status pn1'])
    host.run_ms(1)
    assert host.take() == C_LIB['get_stim_status_ack uninitialized hv_off pn1']
    host.send(C_LIB['get_device_id pn2'])
    host.run_ms(1)
    assert host.take() == C_LIB['get_device_id_ack VIRTUALP24 pn2']
    host.send(C_LIB['ml_update ch1 20ms 250us +-0mA pn7'])  # before Ml_init
    host.run_ms(1)
    assert host.take() == C_LIB['ml_update_ack not_initialized pn7']
    host.send(C_LIB['ml_init stop_all pn4'])
    host.run_ms(79.5)
    assert host.take() == b''  # Ml_init switches the high voltage on: 2 x 40 ms
    host.run_ms(0.5)
    assert host.take() == C_LIB['ml_init_ack ok pn4']
    host.send(C_LIB['ml_update ch1 20ms 250us +-25mA pn6'])
    host.run_ms(1)
    assert host.take() == C_LIB['ml_update_ack ok pn6']
    host.send(C_LIB['ml_get_current_data channels pn8'])
    host.run_ms(1)
    assert host.take() == C_LIB['ml_get_current_data_ack ch1 running pn8']
    host.send(C_LIB['ml_stop pn5'])
    host.run_ms(39.5)
    assert host.take() == b''  # Ml_stop switches the high voltage off: 40 ms
    host.run_ms(0.5)
    assert host.take() == C_LIB['ml_stop_ack ok pn5']


def test_a_bad_frame_gets_a_transfer_error_and_an_unknown_command_unknown_cmd():
    host = Host()
    bad = bytearray(C_LIB['ml_stop pn5'])
    bad[-2] ^= 0x01
    host.send(bytes(bad))
    host.run_ms(1)
    assert host.take() == C_LIB['general_error transfer pn0']
    host.send(sm4.encode(11, sm4.Command.LL_INIT, b'\x00'))  # the low level is not emulated
    host.run_ms(1)
    assert host.take() == C_LIB['unknown_cmd pn11']
    assert host.dev.counts().transfer_errors == 1 and host.dev.counts().unknown_commands == 1


def test_mid_level_pulses_at_the_period_with_the_first_point_as_the_width():
    host = stimulating()
    start = host.dev.t_us
    host.run_ms(200)
    pulses = [(t, f) for k, t, f in host.events if k == 'pulse' and f['armed']]
    gaps = {b[0] - a[0] for a, b in zip(pulses, pulses[1:])}
    assert gaps == {20000} and len(pulses) == 11
    assert {(f['pw_us'], f['current_ma']) for _, f in pulses} == {(250, 25.0)}
    assert pulses[0][0] <= start and host.dev.wrist_current_ma == 25.0


def test_zero_current_is_no_charge_and_zero_width_is_10_us():
    """A point under 10 us lasts 10 us, 0 included: "0 us" must be 0 mA (C library, Smpt_point)."""
    host = stimulating()
    host.command(sm4.Command.ML_UPDATE, update(0, 25.0))
    host.run_ms(45)
    assert {(f['pw_us'], f['width_us']) for f in host.wrist_pulses(host.dev.t_us - 40000)} \
        == {(10, 10)}
    host.command(sm4.Command.ML_UPDATE, update(200, 0.0))
    host.run_ms(45)
    zero = host.wrist_pulses(host.dev.t_us - 40000)
    assert zero and all(f['pw_us'] == 0 and f['current_ma'] == 0.0 for f in zero)
    assert host.dev.wrist_current_ma == 0.0


def test_an_update_keeps_the_phase_and_overwritten_updates_are_dropped():
    host = stimulating()
    first = host.wrist_pulses()[0]
    host.run_ms(5)
    host.command(sm4.Command.ML_UPDATE, update(100))
    host.command(sm4.Command.ML_UPDATE, update(120))  # before the next pulse: drops 100
    host.run_ms(60)
    times = [t for k, t, f in host.events if k == 'pulse' and f['armed']]
    assert all((t - times[0]) % 20000 == 0 for t in times)
    assert host.dev.counts().updates_dropped == 1 and len(host.kinds('dropped')) == 1
    assert {f['pw_us'] for f in host.wrist_pulses(times[0] + 1)} == {120}
    assert first['pw_us'] == 250


def test_the_2_s_timeout_stops_and_an_update_starts_again():
    host = stimulating()
    for _ in range(3):  # keep-alive every 1.5 s: stimulation goes on
        host.run_ms(1500)
        host.command(sm4.Command.ML_GET_CURRENT_DATA, sm4.ml_get_current_data_data())
    assert host.dev.stimulating
    alive = host.dev.t_us
    host.run_ms(1999)
    assert host.dev.stimulating
    host.run_ms(2)
    assert not host.dev.stimulating and host.dev.counts().timeouts == 1
    assert host.kinds('state')[-1][2]['fault'] == 'TIMEOUT'
    assert not host.wrist_pulses(alive + 2_000_000)
    assert host.dev.status == sm4.StimStatus.MID_LEVEL_INITIALIZED  # still initialised
    host.take()
    host.command(sm4.Command.ML_UPDATE, update())
    assert [p.data for p in host.answer()] == [b'\x00'] and host.dev.stimulating


def test_an_injected_electrode_error_stops_reports_and_latches_until_ml_init():
    host = stimulating()
    host.run_ms(30)
    host.dev.inject_error(sm4.ChannelState.ELECTRODE_ERROR)
    t_err = host.dev.t_us
    host.run_ms(100)
    assert not host.wrist_pulses(t_err + 1)
    assert host.kinds('state')[-1][2]['fault'] == 'ELECTRODE_ERROR'
    host.take()
    host.command(sm4.Command.ML_UPDATE, update())  # acknowledged, no restart (assumed)
    host.command(sm4.Command.ML_GET_CURRENT_DATA, sm4.ml_get_current_data_data())
    answers = host.answer(5)
    assert answers[0].data == b'\x00'
    data = sm4.parse_ml_get_current_data_ack(answers[1].data)
    assert data.result == 0 and not any(data.active)
    assert data.states[0] == sm4.ChannelState.ELECTRODE_ERROR
    host.run_ms(100)
    assert not host.wrist_pulses(t_err + 1)
    host.command(sm4.Command.ML_INIT, sm4.ml_init_data(True))  # clears it
    host.command(sm4.Command.ML_UPDATE, update())
    host.run_ms(150)
    assert host.wrist_pulses(host.dev.t_us - 45000)
    host.take()
    host.command(sm4.Command.ML_GET_CURRENT_DATA, sm4.ml_get_current_data_data())
    assert sm4.parse_ml_get_current_data_ack(host.answer()[0].data).states[0] == 0


def test_stop_all_on_error_stops_the_other_channels_too():
    for stop_all, others_left in ((True, False), (False, True)):
        host = Host()
        host.command(sm4.Command.ML_INIT, sm4.ml_init_data(stop_all))
        host.run_ms(81)
        both = {1: C(20.0, (P(200, 20.0), P(200, -20.0))), 4: C(25.0, (P(100, 10.0),))}
        host.command(sm4.Command.ML_UPDATE, sm4.ml_update_data(both))
        host.run_ms(10)
        host.dev.inject_error(sm4.ChannelState.PULSE_TIMEOUT_ERROR)
        t_err = host.dev.t_us
        host.run_ms(100)
        others = [t for k, t, f in host.events if k == 'other_pulse' and t > t_err]
        assert bool(others) == others_left


def test_ml_stop_ends_pulses_at_once_and_update_then_needs_ml_init():
    host = stimulating()
    host.run_ms(25)
    host.command(sm4.Command.ML_STOP)
    t_stop = host.dev.t_us
    host.run_ms(100)
    assert not host.wrist_pulses(t_stop) and not host.dev.stimulating
    host.take()
    host.command(sm4.Command.ML_UPDATE, update())
    assert host.answer()[0].data == bytes((sm4.Result.NOT_INITIALIZED,))


def test_refusals_parameter_errors_and_a_pattern_longer_than_its_period():
    host = initialised()
    host.command(sm4.Command.ML_UPDATE, b'\x01\x10')  # truncated
    host.command(sm4.Command.ML_UPDATE, update(4000, 10.0, period_ms=8.0))  # 8 ms > 8 ms
    host.command(sm4.Command.ML_GET_CURRENT_DATA, b'\x02')  # only selection 4 is emulated
    results = [p.data[0] for p in host.answer(5)]
    assert results == [sm4.Result.PARAMETER_ERROR] * 3 and not host.dev.stimulating
    host.command(sm4.Command.ML_UPDATE, update(3900, 10.0, period_ms=8.0))  # 7.86 ms: fits
    assert host.answer()[0].data == b'\x00' and host.dev.stimulating


def test_commands_queue_behind_ml_init_in_order():
    host = Host()
    host.command(sm4.Command.ML_INIT, sm4.ml_init_data(True))
    host.command(sm4.Command.ML_UPDATE, update())
    host.command(sm4.Command.GET_STIM_STATUS)
    answers = host.answer(85)
    assert [p.command for p in answers] == [31, 33, 63]
    assert answers[2].data == sm4.stim_status_ack_data(sm4.StimStatus.MID_LEVEL_RUNNING,
                                                       sm4.HighVoltage.V150)


def test_imu_streams_sample_frames_at_100_hz_on_its_own_port():
    host = Host()
    host.run_ms(100)
    frames = [p.message for p in StreamDecoder().feed(host.dev.take_imu())]
    assert len(frames) == 10 and all(isinstance(m, Sample) for m in frames)


def test_ramp_increases_the_current_linearly_after_enabling():
    host = initialised()
    host.command(sm4.Command.ML_UPDATE, update(200, 20.0, ramp=3))
    host.run_ms(90)
    assert [f['current_ma'] for f in host.wrist_pulses()][:5] == [5.0, 10.0, 15.0, 20.0, 20.0]


def test_bad_construction_is_refused():
    with pytest.raises(ConfigError, match='channel'):
        P24Device(channel=9)
    with pytest.raises(ConfigError, match='start_us'):
        P24Device(start_us=-1)
    dev = P24Device()
    dev.advance_to(1000)
    with pytest.raises(ConfigError, match='only moves forward'):
        dev.advance_to(10)
