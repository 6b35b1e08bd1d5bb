# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The host-side stimulator session against the device model, in-process and sleep-free."""

import pytest

from wrist_fes.errors import ConfigError
from wrist_fes.link.backend import NO_WRITER
from wrist_fes.link.stimulator import DeviceClock, StimConfig, Stimulator
from wrist_fes.protocol.v1 import Fault, State, StreamDecoder
from wrist_fes.sim.device_model import VirtualStimulator


class LoopLink:
    """A SerialLink stand-in wired straight to a VirtualStimulator."""

    def __init__(self, device, on_packet, on_state):
        self.device = device
        self.port = 'loop'
        self.connected = False
        self._on_packet = on_packet
        self._on_state = on_state
        self._decoder = StreamDecoder()
        self._seq = 0

    def start(self):
        self.connected = True

    def stop(self):
        self.connected = False

    def send(self, message):
        from wrist_fes.protocol.v1 import encode_frame
        if not self.connected:
            return None
        seq = self._seq
        self._seq = (seq + 1) % 256
        self.device.receive(encode_frame(message, seq))
        self.pump(self.device.t_us)
        return seq

    def pump(self, t_us):
        for packet in self._decoder.feed(self.device.advance_to(t_us)):
            self._on_packet(packet)


class Clock:

    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def _session(**config):
    device = VirtualStimulator('S1', seed=1)
    samples, events, clock = [], [], Clock()
    links = []

    def factory(on_packet, on_state):
        links.append(LoopLink(device, on_packet, on_state))
        return links[0]
    stim = Stimulator(factory, StimConfig(**config), samples.append,
                      lambda level, text: events.append((level, text)), clock=clock,
                      wall_clock=lambda: 1000.0)
    stim.start()
    stim.configure()
    return stim, links[0], device, samples, events, clock


def _arm(stim):
    """Arm as a connected controller does: it has been commanding 0 us (a live writer)."""
    stim.set_pulse_width(0.0)
    return stim.arm(True)


def _run(link, clock, device, seconds, step_us=10_000):
    end = device.t_us + int(seconds * 1e6)
    while device.t_us < end:
        link.pump(device.t_us + step_us)
        clock.t = device.t_us * 1e-6


def test_arm_waits_for_ack_and_commands_reach_the_device():
    stim, link, device, samples, _, clock = _session()
    _run(link, clock, device, 0.1)
    assert _arm(stim) == (True, 'arm: ok')
    for _ in range(10):
        stim.set_pulse_width(150.0)
        _run(link, clock, device, 0.02)
    assert device.delivered_pw_us == 150
    assert stim.armed and samples[-1].armed


def test_configure_while_armed_is_refused_by_the_device():
    stim, link, device, _, _, clock = _session()
    _run(link, clock, device, 0.05)
    _arm(stim)
    ok, text = stim._command_with_ack(stim.config.configure_message(), 'configure')
    assert not ok and 'WRONG_STATE' in text


def test_command_timeout_drops_to_zero_and_disarms():
    stim, link, device, _, events, clock = _session(command_timeout_s=0.1, watchdog_ms=500)
    _run(link, clock, device, 0.05)
    _arm(stim)
    stim.set_pulse_width(200.0)
    _run(link, clock, device, 0.05)
    assert stim.check_command_timeout() is None
    _run(link, clock, device, 0.06)
    reason = stim.check_command_timeout()
    assert reason and 'no pulse-width command' in reason
    _run(link, clock, device, 0.03)
    assert device.delivered_pw_us == 0 and device.state == State.DISARMED
    assert device.fault == Fault.NONE


def test_stop_latches_estop_and_arm_clears_it():
    stim, link, device, _, events, clock = _session()
    _run(link, clock, device, 0.05)
    _arm(stim)
    stim.set_pulse_width(100.0)
    assert stim.stop()[0]
    assert device.fault == Fault.ESTOP and device.delivered_pw_us == 0
    assert any('ESTOP' in text for _, text in events)
    assert _arm(stim)[0] and device.fault == Fault.NONE


def test_safe_off_sends_zero_then_disarm():
    stim, link, device, _, _, clock = _session()
    _run(link, clock, device, 0.05)
    _arm(stim)
    stim.set_pulse_width(120.0)
    _run(link, clock, device, 0.04)
    stim.safe_off('test')
    _run(link, clock, device, 0.02)
    assert device.delivered_pw_us == 0 and device.state == State.DISARMED


def test_device_clock_unwraps_u32_and_stays_monotonic():
    clock = DeviceClock()
    _, s0 = clock.stamp(2**32 - 5000, 50.0)
    total, s1 = clock.stamp(5000, 99.0)
    assert total == 2**32 + 5000
    assert s1 == pytest.approx(s0 + 0.01)
    clock.reset()
    _, s2 = clock.stamp(10, 10.0)
    assert s2 >= s1


def test_config_out_of_range_names_the_field():
    with pytest.raises(ConfigError, match='watchdog_ms'):
        StimConfig(watchdog_ms=5)
    with pytest.raises(ConfigError, match='out of range'):
        StimConfig(pw_limit_us=600)


class DroppingLink(LoopLink):
    """A LoopLink that loses the device's answers to the first ``drop`` CONFIGURE frames."""

    def __init__(self, device, on_packet, on_state, drop):
        super().__init__(device, on_packet, on_state)
        self.drop = drop

    def send(self, message):
        from wrist_fes.protocol.v1 import Configure
        if isinstance(message, Configure) and self.drop > 0:
            self.drop -= 1
            seq = self._seq
            self._seq = (seq + 1) % 256
            return seq  # written, but the frame (and so its ACK) is lost on the line
        return super().send(message)


def _dropping_session(drop, attempts=3):
    device = VirtualStimulator('S1', seed=1)
    events, clock = [], Clock()
    links = []

    def factory(on_packet, on_state):
        links.append(DroppingLink(device, on_packet, on_state, drop))
        return links[0]
    stim = Stimulator(factory, StimConfig(ack_timeout_s=0.001), lambda s: None,
                      lambda level, text: events.append((level, text)), clock=clock,
                      wall_clock=lambda: 1000.0)
    stim.start()
    return stim, stim.configure(attempts), events


def test_arm_is_refused_until_configure_is_acknowledged():
    device = VirtualStimulator('S1', seed=1)
    stim = Stimulator(lambda on_packet, on_state: LoopLink(device, on_packet, on_state),
                      StimConfig(), lambda s: None, lambda level, text: None,
                      clock=Clock(), wall_clock=lambda: 1000.0)
    stim.start()
    ok, text = _arm(stim)
    assert not ok and 'has not acknowledged CONFIGURE' in text
    assert stim.arm(False)[0]  # disarming is always allowed
    assert stim.configure() and stim.configured
    assert _arm(stim) == (True, 'arm: ok')


def test_a_lost_configure_ack_is_retried():
    stim, ok, events = _dropping_session(drop=1)
    assert ok and stim.configured
    assert ('WARN', 'configure: no ACK from the device within 0.001 s (attempt 1 of 3)') in events
    assert events[-1] == ('INFO', 'configure: ok; the device acknowledged 25 mA, 50 Hz, '
                          'pulse-width limit 350 us, watchdog 100 ms')


def test_configure_gives_up_after_its_attempts_and_arming_stays_refused():
    stim, ok, events = _dropping_session(drop=5, attempts=3)
    assert not ok and not stim.configured
    assert events[-1][0] == 'ERROR' and 'configure failed 3 times' in events[-1][1]
    assert not _arm(stim)[0]


def test_a_reconnect_needs_a_new_configure():
    stim, link, device, _, _, clock = _session()
    assert stim.configured
    stim._handle_link_state(False, 'port vanished')  # the link object itself stays open
    assert not stim.configured
    ok, text = _arm(stim)
    assert not ok and 'has not acknowledged CONFIGURE' in text
    assert stim.configure() and _arm(stim)[0]


class ClampingDevice(VirtualStimulator):
    """A device whose STATUS reports a lower current than it was configured with."""

    def status_message(self):
        from dataclasses import replace
        return replace(super().status_message(), amplitude_ua=20000)


def test_the_settings_the_device_reports_are_kept_and_a_mismatch_refuses_arming():
    stim, _, _, _, events, _ = _session(amplitude_ma=15.0, frequency_hz=30.0, pw_limit_us=277.0)
    assert stim.configured
    assert (stim.acknowledged.amplitude_ma, stim.acknowledged.frequency_hz,
            stim.acknowledged.pw_limit_us, stim.acknowledged.watchdog_ms) == (15.0, 30, 277, 100)
    assert events[-1] == ('INFO', 'configure: ok; the device acknowledged 15 mA, 30 Hz, '
                          'pulse-width limit 277 us, watchdog 100 ms')
    device, events = ClampingDevice('S1', seed=1), []
    stim = Stimulator(lambda on_packet, on_state: LoopLink(device, on_packet, on_state),
                      StimConfig(amplitude_ma=25.0), lambda s: None,
                      lambda level, text: events.append((level, text)), clock=Clock(),
                      wall_clock=lambda: 1000.0)
    stim.start()
    assert not stim.configure(attempts=2) and stim.acknowledged is None
    assert ('WARN', 'configure: the device reports 20 mA, 50 Hz, pulse-width limit 350 us, '
            'watchdog 100 ms, not the 25 mA, 50 Hz, pulse-width limit 350 us, watchdog 100 ms '
            'sent: arming stays refused (attempt 1 of 2)') in events
    assert not _arm(stim)[0]


def test_arming_without_a_live_writer_is_refused_and_says_why():
    # A controller that DDS has not matched yet: armed, the device would meet its
    # watchdog 100 ms later. The bridge refuses instead, naming the cause.
    stim, link, device, _, _, clock = _session()
    ok, text = stim.arm(True)
    assert not ok and text.startswith(NO_WRITER) and 'no pulse-width command' in text
    assert device.state == State.DISARMED
    stim.set_pulse_width(0.0)
    _run(link, clock, device, 0.3)  # the writer went quiet: 0.3 s > 0.1 s
    ok, text = stim.arm(True)
    assert not ok and '0.300 s old' in text and 'allowed 0.1 s' in text
    stim.set_pulse_width(0.0)
    assert stim.arm(True) == (True, 'arm: ok')
    assert stim.arm(False)[0]  # disarming never needs a writer
    _run(link, clock, device, 0.3)
    assert stim.arm(False)[0]


def test_a_safe_off_on_its_way_is_not_repeated_under_another_reason():
    # The disarm is sent; until the device's next frame says DISARMED the host still
    # sees it armed. The 20 ms timeout check must not add a second, wrong reason.
    stim, link, device, _, events, clock = _session()
    _arm(stim)
    stim.set_pulse_width(120.0)
    _run(link, clock, device, 0.04)
    stim.safe_off('2 publishers on stim/pulse_width')
    stim.device_state = State.ARMED  # as if the DISARMED frame were not in yet
    clock.t += 0.2
    assert stim.check_command_timeout() is None
    clock.t += stim.config.ack_timeout_s  # still armed after that: off again
    assert 'armed without any pulse-width command' in stim.check_command_timeout()
    reasons = [text for _, text in events if text.startswith('stimulation off')]
    assert reasons[0] == 'stimulation off: 2 publishers on stim/pulse_width'
