# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The firmware state machine: every protocol v1 rule, on the device clock."""

import pytest

from wrist_fes.errors import ConfigError
from wrist_fes.protocol.v1 import Ack, AckResult, Arm, Configure, encode_frame, Fault, Sample
from wrist_fes.protocol.v1 import SetPulseWidth, State, Status, Stop, StreamDecoder
from wrist_fes.sim.device_model import VirtualStimulator


class Harness:
    """Drive a VirtualStimulator; keep the decoded packets with the time they left."""

    def __init__(self, **kwargs) -> None:
        self.events = []
        self.dev = VirtualStimulator(on_event=self._event, **kwargs)
        self.decoder = StreamDecoder()
        self.out = []  # (device t_us when returned, message)
        self.seq = 0

    def _event(self, kind, t_us, **fields):
        self.events.append((kind, t_us, fields))

    def send(self, message):
        self.dev.receive(encode_frame(message, self.seq))
        self.seq += 1
        return self.seq - 1

    def run_to(self, t_us, step_us=1000):
        while self.dev.t_us < t_us:
            target = min(t_us, self.dev.t_us + step_us)
            for packet in self.decoder.feed(self.dev.advance_to(target)):
                self.out.append((target, packet.message))
        return self.flush()

    def flush(self):
        packets = self.decoder.feed(self.dev.advance_to(self.dev.t_us))
        new = [p.message for p in packets]
        self.out.extend((self.dev.t_us, m) for m in new)
        return new

    def of(self, cls):
        return [(t, m) for t, m in self.out if isinstance(m, cls)]

    def pulses(self):
        return [(t, f['pw_us']) for kind, t, f in self.events if kind == 'pulse']

    def armed_at(self, t_us):
        self.run_to(t_us)
        self.send(Arm(True))
        return self.flush()


def test_boot_status_reports_the_defaults():
    h = Harness()
    h.run_to(0)
    (_, status), = h.of(Status)
    assert status == Status(state=0, fault=0, pw_limit_us=350, amplitude_ua=25000,
                            frequency_hz=50, watchdog_ms=100, accel_fs_g=2, gyro_fs_dps=250,
                            protocol_version=1)


def test_samples_come_at_exactly_100_hz_on_the_device_clock():
    h = Harness()
    h.run_to(2_000_000, step_us=3700)
    times = [m.t_us for _, m in h.of(Sample)]
    assert len(times) == 200
    assert {b - a for a, b in zip(times, times[1:])} == {10000}


def test_status_comes_at_2_hz_without_commands():
    h = Harness()
    h.flush()  # the boot STATUS at t = 0
    h.run_to(3_000_000, step_us=1000)
    times = [t for t, _ in h.of(Status)]
    assert times == [0, 500_000, 1_000_000, 1_500_000, 2_000_000, 2_500_000, 3_000_000]


def test_device_clock_wraps_at_32_bits():
    start = (1 << 32) - 25_000
    h = Harness(start_us=start)
    h.run_to(start + 50_000)
    times = [m.t_us for _, m in h.of(Sample)]
    assert times == [(start + k * 10_000) % (1 << 32) for k in range(1, 6)]
    assert times[-1] < times[0]


@pytest.mark.parametrize('message', [Arm(True), Arm(False), Stop(),
                                     Configure(25000, 50, 300, 100)])
def test_acked_commands_get_an_ack_then_a_status(message):
    h = Harness()
    h.run_to(5000)
    seq = h.send(message)
    replies = h.flush()
    assert replies[0] == Ack(acked_seq=seq, result=AckResult.OK)
    assert isinstance(replies[1], Status)


def test_set_pulse_width_gets_no_ack_and_no_status():
    h = Harness()
    h.armed_at(5000)
    h.send(SetPulseWidth(200))
    assert h.flush() == []


def test_set_pulse_width_applies_from_the_next_pulse():
    h = Harness()
    h.armed_at(5000)
    h.run_to(25_000)  # pulses at 0 and 20 ms delivered 0
    h.send(SetPulseWidth(180))
    assert h.dev.delivered_pw_us == 0
    h.run_to(39_999)
    assert h.dev.delivered_pw_us == 0
    h.run_to(40_000)
    assert h.pulses()[-1] == (40_000, 180)
    assert h.dev.delivered_pw_us == 180


def test_samples_report_the_last_delivered_pulse_and_the_state():
    h = Harness()
    h.armed_at(5000)
    h.send(SetPulseWidth(150))
    h.run_to(30_000)
    last = h.of(Sample)[-1][1]
    assert (last.pw_us, last.state) == (150, State.ARMED)


def test_set_pulse_width_is_ignored_unless_armed():
    h = Harness()
    h.run_to(5000)
    h.send(SetPulseWidth(300))
    h.run_to(200_000)
    assert all(pw == 0 for _, pw in h.pulses())
    assert h.dev.state == State.DISARMED


def test_pulse_width_is_clamped_to_pw_limit():
    h = Harness()
    h.run_to(5000)
    h.send(Configure(25000, 50, 220, 100))
    h.armed_at(6000)
    h.send(SetPulseWidth(340))
    h.run_to(20_000)
    assert h.pulses()[-1] == (20_000, 220)
    assert h.of(Sample)[-1][1].pw_us == 220


@pytest.mark.parametrize('watchdog_ms', [20, 100, 250])
def test_watchdog_acts_within_watchdog_ms_plus_one_pulse(watchdog_ms):
    h = Harness()
    h.run_to(1000)
    h.send(Configure(25000, 50, 350, watchdog_ms))
    h.armed_at(2000)
    last_feed = None
    for t in range(10_000, 400_000, 10_000):  # feed every 10 ms for 0.4 s
        h.run_to(t)
        h.send(SetPulseWidth(200))
        last_feed = t
    h.run_to(last_feed + 2 * watchdog_ms * 1000)
    trips = [(t, f) for kind, t, f in h.events if kind == 'state' and f['reason'] == 'watchdog']
    assert len(trips) == 1
    trip_us = trips[0][0]
    assert trip_us - last_feed <= watchdog_ms * 1000 + 20_000
    assert trip_us - last_feed >= watchdog_ms * 1000  # and not before it expires
    assert all(pw == 0 for t, pw in h.pulses() if t >= trip_us)
    assert (h.dev.state, h.dev.fault) == (State.DISARMED, Fault.WATCHDOG)
    status_times = [t for t, m in h.of(Status) if m.fault == Fault.WATCHDOG]
    assert status_times and status_times[0] - trip_us <= 1000


def test_watchdog_starts_at_arm_even_without_any_pulse_width():
    h = Harness()
    h.armed_at(1000)
    h.run_to(1000 + 100_000)
    assert h.dev.fault == Fault.WATCHDOG


def test_regular_commands_keep_the_output_armed():
    h = Harness()
    h.armed_at(1000)
    for t in range(20_000, 2_000_000, 20_000):
        h.run_to(t)
        h.send(SetPulseWidth(120))
    assert (h.dev.state, h.dev.fault) == (State.ARMED, Fault.NONE)


def test_configure_while_armed_is_refused_with_wrong_state():
    h = Harness()
    h.armed_at(1000)
    seq = h.send(Configure(25000, 50, 200, 100))
    assert h.flush()[0] == Ack(acked_seq=seq, result=AckResult.WRONG_STATE)
    assert h.dev.config.pw_limit_us == 350


@pytest.mark.parametrize('config', [
    Configure(25000, 50, 351, 100), Configure(25000, 50, 350, 19),
    Configure(25000, 50, 350, 1001), Configure(25000, 0, 350, 100),
    Configure(25000, 101, 350, 100), Configure(0, 50, 350, 100)])
def test_configure_out_of_range_is_refused_and_changes_nothing(config):
    h = Harness()
    h.run_to(1000)
    seq = h.send(config)
    assert h.flush()[0] == Ack(acked_seq=seq, result=AckResult.OUT_OF_RANGE)
    assert h.dev.config == Configure(25000, 50, 350, 100)


def test_configure_frequency_sets_the_pulse_period():
    h = Harness()
    h.run_to(1000)
    h.send(Configure(25000, 25, 350, 100))
    h.run_to(400_000)
    times = [t for t, _ in h.pulses() if t > 1000]
    assert {b - a for a, b in zip(times, times[1:])} == {40_000}
    assert h.of(Status)[-1][1].frequency_hz == 25


def test_stop_outputs_zero_at_once_and_latches_estop_until_arm():
    h = Harness()
    h.armed_at(1000)
    h.send(SetPulseWidth(250))
    h.run_to(30_000)
    assert h.dev.delivered_pw_us == 250
    h.send(Stop())
    assert h.dev.delivered_pw_us == 0  # before any further time passes
    assert (h.dev.state, h.dev.fault) == (State.DISARMED, Fault.ESTOP)
    h.send(SetPulseWidth(250))
    h.run_to(200_000)
    assert all(pw == 0 for t, pw in h.pulses() if t > 30_000)
    assert h.dev.fault == Fault.ESTOP
    h.send(Arm(True))
    assert (h.dev.state, h.dev.fault) == (State.ARMED, Fault.NONE)


def test_arming_clears_a_latched_watchdog_fault():
    h = Harness()
    h.armed_at(1000)
    h.run_to(200_000)
    assert h.dev.fault == Fault.WATCHDOG
    h.send(Arm(True))
    status = h.flush()[-1]
    assert (status.state, status.fault) == (State.ARMED, Fault.NONE)


def test_disarm_stops_the_output_without_a_fault():
    h = Harness()
    h.armed_at(1000)
    h.send(SetPulseWidth(200))
    h.run_to(25_000)
    h.send(Arm(False))
    assert h.dev.delivered_pw_us == 0
    assert (h.dev.state, h.dev.fault) == (State.DISARMED, Fault.NONE)


def test_bad_host_frames_are_counted_and_skipped():
    h = Harness()
    h.run_to(1000)
    good = encode_frame(Arm(True), 7)
    bad_crc = bytearray(good)
    bad_crc[2] ^= 0x40
    not_a_command = encode_frame(Sample(0, 0, 0, 0, 0, 0, 0, 0, 0), 8)
    h.dev.receive(bytes(bad_crc) + b'\x01\x02\x03\x00' + not_a_command)
    assert h.dev.host_frames_bad == 3
    assert h.dev.state == State.DISARMED
    h.dev.receive(good)
    assert h.dev.host_frames_ok == 1
    assert h.dev.state == State.ARMED


def test_events_expose_pulses_samples_commands_and_states():
    h = Harness()
    h.armed_at(1000)
    h.send(SetPulseWidth(300))
    h.run_to(100_000)
    kinds = {kind for kind, _, _ in h.events}
    assert kinds == {'pulse', 'sample', 'command', 'state'}
    samples = [(t, f) for kind, t, f in h.events if kind == 'sample']
    assert all(isinstance(f['true_angle_deg'], float) for _, f in samples)
    assert samples[-1][0] == 100_000
    commands = [f for kind, _, f in h.events if kind == 'command']
    assert [c['msg'] for c in commands] == ['ARM', 'SET_PULSE_WIDTH']
    assert commands[1]['value'] == 300


def test_sample_event_seq_matches_the_frame_on_the_wire():
    h = Harness()
    decoder = StreamDecoder()
    packets = decoder.feed(h.dev.advance_to(50_000))
    wire = {p.seq for p in packets if isinstance(p.message, Sample)}
    logged = {f['seq'] for kind, _, f in h.events if kind == 'sample'}
    assert wire == logged and len(wire) == 5


def test_the_person_only_sees_delivered_pulses():
    h = Harness(seed=1)
    h.run_to(500_000)
    rest = h.dev.true_angle_deg
    h.send(SetPulseWidth(300))  # disarmed: must not reach the person
    h.run_to(2_000_000)
    assert abs(h.dev.true_angle_deg - rest) < 1.0
    h.send(Arm(True))
    for t in range(2_020_000, 4_000_000, 20_000):
        h.send(SetPulseWidth(300))
        h.run_to(t)
    assert h.dev.true_angle_deg - rest > 30.0


def test_power_off_sets_the_output_to_zero():
    h = Harness()
    h.armed_at(1000)
    h.send(SetPulseWidth(200))
    h.run_to(25_000)
    decoder = StreamDecoder()
    (packet,) = decoder.feed(h.dev.power_off())
    assert packet.message.state == State.DISARMED
    assert h.dev.delivered_pw_us == 0


def test_time_never_runs_backwards():
    h = Harness()
    h.run_to(10_000)
    with pytest.raises(ConfigError, match='before'):
        h.dev.advance_to(5_000)


def test_next_event_is_the_next_sample_pulse_or_status():
    device = VirtualStimulator('S1', seed=0)
    device.advance_to(12_345)
    nxt = device.next_event_us
    assert 12_345 < nxt <= 22_345
    device.advance_to(nxt)
    assert device.next_event_us > nxt
