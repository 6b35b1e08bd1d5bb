# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The virtual device process on a real pty, driven through pyserial."""

import json
import os
from pathlib import Path
import signal
import time

import pytest
import serial

from wrist_fes.protocol.v1 import Ack, AckResult, Arm, encode_frame, Fault, Sample, SetPulseWidth
from wrist_fes.protocol.v1 import Status, StreamDecoder

READY = r'virtual device ready: (\S+) -> (\S+)'


class Host:
    """A minimal host on the pty: reads packets, waits on them, never sleeps blindly."""

    def __init__(self, path: str) -> None:
        self.port = serial.Serial(path, timeout=0.05)
        self.decoder = StreamDecoder()
        self.seq = 0

    def send(self, message) -> int:
        self.port.write(encode_frame(message, self.seq))
        self.seq = (self.seq + 1) % 256
        return (self.seq - 1) % 256

    def packets(self):
        return self.decoder.feed(self.port.read(self.port.in_waiting or 1))

    def wait_for(self, predicate, timeout=5.0, on_packet=None):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            for packet in self.packets():
                if on_packet is not None:
                    on_packet(packet.message)
                if predicate(packet.message):
                    return packet.message
        raise AssertionError(f'no matching packet within {timeout} s '
                             f'(decoder {self.decoder.counts()})')

    def close(self) -> None:
        self.port.close()


def _start(procs, tmp_path, *extra):
    link = tmp_path / 'ttyVFES'
    proc = procs.start('vdev', ['wrist-fes', 'virtual-device', '--link', str(link), *extra])
    match = proc.wait_for(READY)
    assert Path(match.group(1)) == link
    assert os.path.realpath(link) == match.group(2)
    return proc, link


@pytest.mark.ros
def test_device_arms_stimulates_streams_and_trips_its_watchdog(procs, tmp_path):
    events = tmp_path / 'events.jsonl'
    proc, link = _start(procs, tmp_path, '--subject', 'S2', '--seed', '3',
                        '--events', str(events))
    host = Host(str(link))
    try:
        host.wait_for(lambda m: isinstance(m, Status))
        seq = host.send(Arm(True))
        ack = host.wait_for(lambda m: isinstance(m, Ack) and m.acked_seq == seq)
        assert ack.result == AckResult.OK
        samples = []

        def pace(message):  # one SET_PULSE_WIDTH per two SAMPLEs: 50 Hz on the device clock
            if isinstance(message, Sample):
                samples.append(message)
                if len(samples) % 2 == 0:
                    host.send(SetPulseWidth(250))
        host.send(SetPulseWidth(250))
        host.wait_for(lambda m: len(samples) >= 150, timeout=10.0, on_packet=pace)
        late = samples[-50:]
        assert all(s.pw_us == 250 and s.state == 1 for s in late)
        steps = [(b.t_us - a.t_us) % (1 << 32) for a, b in zip(samples, samples[1:])]
        assert steps.count(10000) >= 0.95 * len(steps)
        # no more commands: the device must disarm itself with a latched WATCHDOG fault
        status = host.wait_for(lambda m: isinstance(m, Status) and m.fault == Fault.WATCHDOG,
                               timeout=2.0)
        assert status.state == 0
    finally:
        host.close()
    proc.interrupt()
    assert proc.wait_exit(timeout=10) == 0
    assert not os.path.lexists(link)
    lines = [json.loads(line) for line in events.read_text().splitlines()]
    pulses = [e for e in lines if e['kind'] == 'pulse' and e['pw_us'] == 250]
    assert pulses and all(e['armed'] for e in pulses)
    sample_events = [e for e in lines if e['kind'] == 'sample']
    assert len(sample_events) >= 150
    assert max(e['true_angle_deg'] for e in sample_events) > 15.0
    assert any(e['kind'] == 'state' and e['reason'] == 'watchdog' for e in lines)


@pytest.mark.ros
def test_sigusr1_makes_the_port_vanish_and_come_back(procs, tmp_path):
    proc, link = _start(procs, tmp_path, '--reopen-delay', '0.3')
    host = Host(str(link))
    host.wait_for(lambda m: isinstance(m, Sample))
    host.close()
    proc.popen.send_signal(signal.SIGUSR1)
    proc.wait_for(r'(?s)' + READY + r'.*' + READY)
    host = Host(str(link))
    try:
        sample = host.wait_for(lambda m: isinstance(m, Sample))
        assert sample.state == 0
    finally:
        host.close()
    proc.popen.send_signal(signal.SIGTERM)
    assert proc.wait_exit(timeout=10) == 0
    assert not os.path.lexists(link)


@pytest.mark.ros
def test_line_noise_options_corrupt_frames_but_samples_still_arrive(procs, tmp_path):
    _, link = _start(procs, tmp_path, '--garbage-fraction', '0.1', '--bitflip-rate', '0.0005')
    host = Host(str(link))
    try:
        count = []
        host.wait_for(lambda m: isinstance(m, Sample) and count.append(m) is None
                      and len(count) >= 100, timeout=10.0)
        assert host.decoder.bad > 0
    finally:
        host.close()


@pytest.mark.ros
def test_duration_ends_the_process_cleanly(procs, tmp_path):
    proc, link = _start(procs, tmp_path, '--duration', '0.5')
    assert proc.wait_exit(timeout=10) == 0
    assert not os.path.lexists(link)


@pytest.mark.ros
@pytest.mark.parametrize('option,value', [('--garbage-fraction', '1.5'),
                                          ('--bitflip-rate', '-0.1'), ('--duration', '0')])
def test_bad_option_exits_non_zero_naming_it(procs, tmp_path, option, value):
    proc = procs.start('vdev', ['wrist-fes', 'virtual-device', '--link',
                                str(tmp_path / 'tty'), option, value])
    assert proc.wait_exit(timeout=20) != 0
    assert option in proc.output()


@pytest.mark.ros
def test_a_signal_error_of_another_device_is_refused(procs, tmp_path):
    proc = procs.start('vdev', ['wrist-fes', 'virtual-device', '--link', str(tmp_path / 'tty'),
                                '--device', 'p24', '--signal-error', 'EMERGENCY_SWITCH'])
    assert proc.wait_exit(timeout=20) != 0
    assert '--signal-error=EMERGENCY_SWITCH does not apply to --device p24' in proc.output()


@pytest.mark.ros
def test_p24_answers_a_sciencemode4_host_over_its_pty(procs, tmp_path):
    """Any ScienceMode4 client can talk to it: frames written by our codec, read back."""
    from wrist_fes.protocol import sciencemode4 as sm4
    proc, link = _start(procs, tmp_path, '--device', 'p24')
    assert os.path.lexists(f'{link}_imu')
    port = serial.Serial(str(link), timeout=0.05)
    try:
        port.write(sm4.encode(1, sm4.Command.GET_STIM_STATUS))
        decoder = sm4.StreamDecoder()
        deadline = time.monotonic() + 5.0
        got = []
        while not got and time.monotonic() < deadline:
            got = [d.packet for d in decoder.feed(port.read(64)) if d.packet is not None]
        assert got == [sm4.Packet(1, sm4.Command.GET_STIM_STATUS_ACK, sm4.stim_status_ack_data(
            sm4.StimStatus.NO_LEVEL_INITIALIZED, sm4.HighVoltage.OFF))]
    finally:
        port.close()


def test_late_loop_lines_are_limited_to_five_a_second_and_the_rest_counted(capsys):
    from wrist_fes.cli.virtual_device import _LateWakes
    late = _LateWakes()
    for k in range(8):  # eight late wake-ups within one second
        late.report(10.0 + 0.1 * k, 0.012 + 0.001 * k)
    late.report(11.5, 0.02)  # the next second: the count of the held ones first
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 7
    assert all('loop woke' in line and 'at wall time' in line for line in lines[:5])
    assert lines[5] == ('virtual device: 3 more late loops in the second before, not printed, '
                        'worst 19.0 ms')
    assert 'loop woke 20.0 ms late' in lines[6]
