# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The virtual RehaStim2 against the protocol description, on a fake clock.

The host side of these tests writes literal frames (the worked examples of
test_sciencemode2.py) where it matters that the emulator reads the description's
bytes, not only what our codec writes.
"""

import pytest
from wrist_fes.protocol import sciencemode2 as sm2
from wrist_fes.protocol.v1 import Sample, StreamDecoder
from wrist_fes.sim.rehastim2_device import Rehastim2Device

INIT_ACK_0 = bytes.fromhex('f0 81 7f 81 56 00 02 00 0f')
INIT_CLM_1 = bytes.fromhex('f0 81 ee 81 5c 01 1e 00 01 00 0d 00 26 00 0f')  # ch1, 20 ms
START_250_25 = bytes.fromhex('f0 81 ba 81 53 02 20 00 00 fa 19 0f')
WATCHDOG_0 = bytes.fromhex('f0 81 49 81 57 00 04 0f')


class Host:
    """Drive a device on a fake clock and collect what it sends and logs."""

    def __init__(self, **kwargs):
        self.events = []
        self.dev = Rehastim2Device(on_event=lambda kind, t, **f: self.events.append(
            (kind, t, f)), **kwargs)
        self.dec = sm2.StreamDecoder()
        self.rx = []

    def run_ms(self, ms, step_us=1000):
        end = self.dev.t_us + int(ms * 1000)
        while self.dev.t_us < end:
            self.rx += [i.packet for i in self.dec.feed(self.dev.advance_to(
                min(end, self.dev.t_us + step_us)))]

    def send(self, data):
        self.dev.receive(data)

    def kinds(self, kind):
        return [e for e in self.events if e[0] == kind]

    def responses(self, command):
        return [p for p in self.rx if p.command == command]


def connected(**kwargs):
    host = Host(**kwargs)
    host.run_ms(1)
    assert host.responses(sm2.Command.INIT) == [sm2.Packet(0, 1, b'\x01')]
    host.send(INIT_ACK_0)
    assert host.dev.connected
    return host


def stimulating():
    host = connected()
    host.send(INIT_CLM_1)
    host.run_ms(30)
    host.send(START_250_25)
    host.run_ms(30)
    return host


def test_init_repeats_every_500_ms_until_init_ack():
    host = Host()
    host.run_ms(1600)
    inits = host.responses(sm2.Command.INIT)
    assert [p.number for p in inits] == [0, 1, 2, 3]
    host.send(START_250_25)  # not connected: ignored, no answer
    host.run_ms(100)
    assert host.responses(sm2.Command.START_CHANNEL_LIST_MODE_ACK) == []
    assert host.dev.counts().ignored_unconnected == 1


def test_commands_execute_10_to_24_ms_after_arrival_and_ack_then():
    host = connected(seed=3)
    delays = []
    for k in range(20):
        host.send(sm2.encode(k, sm2.Command.GET_STIMULATION_MODE))
        sent = host.dev.t_us
        before = len(host.rx)
        while len(host.rx) == before:
            host.run_ms(0.1, step_us=100)
        delays.append((host.dev.t_us - sent) / 1000)
        assert host.rx[-1] == sm2.Packet(k, 11, b'\x00\x00')
    assert 10.0 <= min(delays) and max(delays) <= 24.1
    assert max(delays) - min(delays) > 5  # seeded, but spread over the range


def test_channel_list_mode_delivers_pulses_every_main_interval():
    host = stimulating()
    acks = host.responses(sm2.Command.INIT_CHANNEL_LIST_MODE_ACK) + host.responses(
        sm2.Command.START_CHANNEL_LIST_MODE_ACK)
    assert [sm2.parse_result(p) for p in acks] == [0, 0]
    host.run_ms(200)
    pulses = [e for e in host.kinds('pulse') if e[2]['armed']]
    times = [t for _, t, _ in pulses]
    assert all(b - a == 20000 for a, b in zip(times, times[1:]))
    assert {(f['width_us'], f['current_ma']) for _, _, f in pulses} == {(250, 25)}
    assert host.dev.true_angle_deg > 1.0  # the wrist moves


def test_zero_pulse_width_is_delivered_as_20_us_but_zero_current_is_no_charge():
    host = stimulating()
    host.send(sm2.encode(3, 32, sm2.start_channel_list_data([sm2.ChannelSetting(0, 25)])))
    host.run_ms(60)
    last = host.kinds('pulse')[-1][2]
    assert (last['width_us'], last['current_ma'], last['pw_us']) == (20, 25, 20)
    host.send(sm2.encode(4, 32, sm2.start_channel_list_data([sm2.ChannelSetting(0, 0)])))
    host.run_ms(60)
    last = host.kinds('pulse')[-1][2]
    assert (last['current_ma'], last['pw_us']) == (0, 0)
    assert host.dev.wrist_current_ma == 0.0


def test_updates_faster_than_the_interval_are_dropped():
    host = stimulating()
    for k in range(40):  # the next update as soon as the last is acknowledged (~17 ms)
        before = len(host.responses(33))
        host.send(sm2.encode(k % 256, 32, sm2.start_channel_list_data(
            [sm2.ChannelSetting(100 + k, 25)])))
        while len(host.responses(33)) == before:
            host.run_ms(0.1, step_us=100)
    host.run_ms(40)
    counts = host.dev.counts()
    assert counts.busy_refusals == 0
    assert counts.updates_dropped > 0
    delivered = {f['width_us'] for _, _, f in host.kinds('pulse') if f['armed']} - {250}
    assert len(delivered) == counts.updates_applied - 1 - counts.updates_dropped
    dropped = [f['update'] for _, _, f in host.kinds('dropped')]
    assert len(dropped) == counts.updates_dropped


def test_a_command_during_execution_gets_busy():
    host = stimulating()
    host.send(sm2.encode(7, 32, sm2.start_channel_list_data([sm2.ChannelSetting(100, 25)])))
    host.send(sm2.encode(8, 34))
    host.run_ms(30)
    assert sm2.Packet(8, 35, b'\xf8') in host.rx
    assert host.dev.stimulating  # the stop was refused, not executed


def test_watchdog_stops_after_1200_ms_without_a_valid_packet_and_inits_again():
    host = stimulating()
    t0 = host.dev.t_us
    host.run_ms(1000)
    host.send(WATCHDOG_0)  # a valid packet feeds the watchdog
    host.run_ms(1000)
    assert host.dev.stimulating
    host.run_ms(300)
    assert not host.dev.stimulating and not host.dev.connected
    stop = [e for e in host.kinds('state') if e[2]['fault'] == 'WATCHDOG'][0]
    assert stop[1] - (t0 + 1000000) == 1200000
    assert host.responses(sm2.Command.INIT)[-1].number >= 1
    charged = [t for _, t, f in host.kinds('pulse') if f['current_ma'] > 0]
    assert max(charged) < stop[1]


@pytest.mark.parametrize('error', list(sm2.StimulationError))
def test_stimulation_errors_stop_and_are_reported(error):
    host = stimulating()
    host.dev.inject_error(error)
    host.run_ms(40)
    reports = host.responses(sm2.Command.STIMULATION_ERROR)
    assert [sm2.parse_result(p) for p in reports] == [int(error)]
    assert not host.dev.stimulating
    assert host.kinds('pulse')[-1][2]['pw_us'] == 0
    host.send(sm2.encode(9, 32, sm2.start_channel_list_data([sm2.ChannelSetting(100, 25)])))
    host.run_ms(30)
    assert sm2.Packet(9, 33, b'\xfd') in host.rx  # wrong mode: needs a new init


def test_transfer_errors_and_unknown_commands_are_answered():
    host = connected()
    bad = bytearray(START_250_25)
    bad[2] ^= 0x01
    host.send(bytes(bad))
    host.send(sm2.encode(1, 99))
    host.run_ms(5)
    assert sm2.Packet(1, 3, bytes((99,))) in host.rx
    assert host.dev.counts().transfer_errors == 1


def test_parameter_errors():
    host = connected()
    host.send(sm2.encode(1, 30, b'\x00\x00\x00\x0d\x00\x26\x00'))  # no active channel
    host.run_ms(30)
    assert host.rx[-1] == sm2.Packet(1, 31, b'\xfe')
    host.send(sm2.encode(2, 32, bytes(4)))  # start before init: wrong mode
    host.run_ms(30)
    assert host.rx[-1] == sm2.Packet(2, 33, b'\xfd')


def test_imu_frames_are_protocol_v1_samples_at_100_hz():
    host = stimulating()
    data = host.dev.take_imu()
    host.run_ms(100)
    data += host.dev.take_imu()
    packets = StreamDecoder().feed(data)
    assert packets and all(isinstance(p.message, Sample) for p in packets)
    times = [p.message.t_us for p in packets]
    assert all(b - a == 10000 for a, b in zip(times, times[1:]))
    assert all(p.message.pw_us == 0 and p.message.state == 0 for p in packets)


def test_device_that_never_sends_init():
    host = Host(send_init=False)
    host.run_ms(2000)
    assert host.rx == [] and not host.dev.connected
