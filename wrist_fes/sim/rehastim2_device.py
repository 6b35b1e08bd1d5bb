# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
A virtual RehaStim2 speaking ScienceMode2, pure and time-injected.

The emulated behaviour follows the protocol description (docs/rehastim2.md):

* Connection: until the host answers Init with InitAck (result 0), the device
  sends Init every 500 ms and ignores every other command.
* Watchdog: once connected, if no valid packet (any command, Watchdog included)
  arrives for 1200 ms, stimulation stops, every mode resets and the device sends
  Init again.
* Commands are executed one at a time, 10 to 24 ms after they arrive (seeded,
  uniform); the response goes out at execution. A command that arrives while
  another is being executed is answered at once with Busy error (-8) and has no
  effect. A bad checksum or length is answered with Transfer error (-1), an
  unknown command number with UnknownCommand.
* Channel list mode: InitChannelListMode (from start or initialized mode) sets
  the channels and the main interval; StartChannelListMode starts the list or
  updates it; the list is processed every main interval with the parameters in
  force at that moment, so an update overwritten before the next period is never
  delivered (counted as dropped). A pulse width under 20 us is delivered as 20 us,
  0 included: only current 0 or a stopped list means no charge.
* Stimulation errors (emergency switch -1, electrode -2, module -3) are injected
  with :meth:`Rehastim2Device.inject_error`: stimulation stops, the mode resets to
  start mode and a StimulationError packet goes to the host.

The wrist (a :class:`VirtualRig`) is on one channel (``channel``); it sees the
pulses of that channel only, with the width capped at the rig's 350 us. The IMU
on the forearm is a separate device (:class:`ImuOnlySource`) whose SAMPLE frames
collect in :meth:`take_imu`.
"""

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from wrist_fes.errors import ConfigError, ProtocolError
from wrist_fes.protocol import sciencemode2 as sm2
from wrist_fes.protocol.v1 import PW_HARD_LIMIT_US
from wrist_fes.sim.imu_source import ImuOnlySource, SAMPLE_PERIOD_US
from wrist_fes.sim.rig import VirtualRig

EventSink = Callable[..., None]
DEFAULT_INTERVAL_US = 20000  # the log's period tick before any InitChannelListMode
EXEC_DELAY_US = (10000, 24000)
PROTOCOL_VERSION = 1  # the version byte our virtual device sends in Init (docs/rehastim2.md)
ACK_OF = {
    sm2.Command.GET_STIMULATION_MODE: sm2.Command.GET_STIMULATION_MODE_ACK,
    sm2.Command.INIT_CHANNEL_LIST_MODE: sm2.Command.INIT_CHANNEL_LIST_MODE_ACK,
    sm2.Command.START_CHANNEL_LIST_MODE: sm2.Command.START_CHANNEL_LIST_MODE_ACK,
    sm2.Command.STOP_CHANNEL_LIST_MODE: sm2.Command.STOP_CHANNEL_LIST_MODE_ACK,
    sm2.Command.SINGLE_PULSE: sm2.Command.SINGLE_PULSE_ACK,
}


@dataclass(frozen=True)
class DeviceCounts:
    """What the virtual RehaStim2 has done so far."""

    updates_received: int
    updates_applied: int
    updates_dropped: int
    busy_refusals: int
    transfer_errors: int
    unknown_commands: int
    ignored_unconnected: int
    inits_sent: int
    watchdog_trips: int


@dataclass
class _InFlight:
    packet: sm2.Packet
    received_us: int
    execute_us: int


class Rehastim2Device:
    """
    The RehaStim2 state machine with the virtual person on one channel.

    :param subject: virtual subject code ('S1' or 'S2').
    :param seed: seed of the person, the IMU and the execution delays.
    :param on_event: ``on_event(kind, t_us, **fields)`` for the event log
        (docs/virtual_device.md; kinds 'pulse', 'sample', 'command', 'state',
        'dropped').
    :param start_us: device clock at power-on (us).
    :param channel: the channel (1 to 8) whose electrodes sit on the wrist flexors.
    :param send_init: False emulates a device that never sends Init.
    :param rig: a ready rig instead of ``VirtualRig(subject, seed)``.
    """

    def __init__(self, subject: str = 'S1', seed: int = 0, on_event: EventSink | None = None,
                 *, start_us: int = 0, channel: int = 1, send_init: bool = True,
                 rig: VirtualRig | None = None) -> None:
        if not (isinstance(channel, int) and 1 <= channel <= sm2.CHANNELS):
            raise ConfigError(f'channel={channel!r} is out of range: allowed 1 to 8')
        if isinstance(start_us, bool) or not isinstance(start_us, int) or start_us < 0:
            raise ConfigError(f'start_us={start_us!r} is out of range: allowed an integer >= 0')
        self.rig = rig if rig is not None else VirtualRig(subject, seed)
        self.imu = ImuOnlySource(self.rig)
        self.channel = channel
        self._emit: EventSink = on_event or (lambda kind, t_us, **fields: None)
        self._rng = np.random.default_rng([int(seed), 0x5332])
        self._decoder = sm2.StreamDecoder()
        self._send_init = send_init
        self._t = start_us
        self._rig_t = start_us
        self._out = bytearray()
        self._imu_out = bytearray()
        self._number = 0  # the device's own packet counter (Init, StimulationError)
        self.connected = False
        self.mode = sm2.StimulationMode.START
        self.config: sm2.ChannelListConfig | None = None
        self._settings: list[sm2.ChannelSetting] = []
        self._update_id = 0
        self._update_used = True
        self._in_flight: _InFlight | None = None
        self._last_valid = start_us
        self._next_init: int | None = start_us if send_init else None
        self._interval = DEFAULT_INTERVAL_US
        self._next_period = start_us + self._interval
        self._periods = 0
        self._next_sample = start_us + SAMPLE_PERIOD_US
        self._drive_pw = 0.0
        self._drive_ua = 0.0
        self._drive_hz = 1e6 / self._interval
        self._last_pw = 0
        self._counts = dict.fromkeys(DeviceCounts.__dataclass_fields__, 0)

    # --- state ------------------------------------------------------------------
    @property
    def t_us(self) -> int:
        """Return the device clock (us)."""
        return self._t

    @property
    def true_angle_deg(self) -> float:
        """Return the virtual person's true flexion angle (deg); never on the wire."""
        return self.rig.true_angle_deg

    @property
    def stimulating(self) -> bool:
        """Return True while the channel list runs (pulses may carry current)."""
        return self.mode == sm2.StimulationMode.STARTED

    @property
    def wrist_current_ma(self) -> float:
        """Return the current (mA) of the wrist channel's pulses now (0 = no charge)."""
        return self._drive_ua / 1000.0

    @property
    def host_frames_bad(self) -> int:
        """Return the number of host frames rejected by the decoder."""
        return self._decoder.bad

    def counts(self) -> DeviceCounts:
        """Return the counters."""
        return DeviceCounts(**self._counts)

    @property
    def next_event_us(self) -> int:
        """Return the device time (us) of the next scheduled event."""
        times = [self._next_period, self._next_sample]
        if self._in_flight is not None:
            times.append(self._in_flight.execute_us)
        if self.connected:
            times.append(self._last_valid + sm2.WATCHDOG_TIMEOUT_MS * 1000)
        elif self._next_init is not None:
            times.append(self._next_init)
        return int(min(times))

    # --- host side --------------------------------------------------------------
    def receive(self, data: bytes) -> None:
        """Handle the host's bytes at the current device time."""
        for item in self._decoder.feed(data):
            if item.packet is None:
                self._on_bad_frame(item.error)
            else:
                self._on_packet(item.packet)

    def take_imu(self) -> bytes:
        """Return (and clear) the IMU device's output since the last call."""
        out = bytes(self._imu_out)
        self._imu_out.clear()
        return out

    def inject_error(self, error: sm2.StimulationError) -> None:
        """Raise a stimulation error now: stimulation stops, StimulationError goes out."""
        if not self.connected:
            return
        self._stop_list(f'stimulation error {error.name}', fault=error.name)
        self._send_own(sm2.Command.STIMULATION_ERROR, sm2.result_data(int(error)))

    def advance_to(self, t_us: int) -> bytes:
        """
        Run the device until ``t_us``; return the stimulator port's output.

        :raises ConfigError: if ``t_us`` is before the current device time.
        """
        if t_us < self._t:
            raise ConfigError(f't_us={t_us} is before the device time {self._t} us: '
                              'the clock only moves forward')
        while True:
            nxt = self.next_event_us
            if nxt > t_us:
                break
            self._run_person_to(nxt)
            self._run_due(nxt)
        self._run_person_to(t_us)
        out = bytes(self._out)
        self._out.clear()
        return out

    def power_off(self, reason: str = 'shutdown') -> bytes:
        """Stop stimulation now (no error sent); return pending output."""
        self._stop_list(reason, fault='NONE')
        out = bytes(self._out)
        self._out.clear()
        return out

    # --- scheduling ---------------------------------------------------------------
    def _run_due(self, now: int) -> None:
        if self.connected and now >= self._last_valid + sm2.WATCHDOG_TIMEOUT_MS * 1000:
            self._watchdog_trip()
        if self._in_flight is not None and now >= self._in_flight.execute_us:
            flight, self._in_flight = self._in_flight, None
            self._execute(flight)
        if now >= self._next_period:
            self._period()
        if now >= self._next_sample:
            self._sample()
        if not self.connected and self._next_init is not None and now >= self._next_init:
            self._send_own(sm2.Command.INIT, sm2.init_data(PROTOCOL_VERSION))
            self._counts['inits_sent'] += 1
            self._next_init = now + sm2.INIT_REPETITION_MS * 1000

    def _watchdog_trip(self) -> None:
        self._counts['watchdog_trips'] += 1
        self._stop_list('watchdog: no valid packet for 1200 ms', fault='WATCHDOG')
        self.connected = False
        self._in_flight = None
        self._next_init = self._t if self._send_init else None

    # --- packets ------------------------------------------------------------------
    def _on_bad_frame(self, error: ProtocolError | None) -> None:
        self._counts['transfer_errors'] += 1
        self._emit('command', self._t, msg='BAD_FRAME', error=str(error))

    def _on_packet(self, packet: sm2.Packet) -> None:
        command = packet.command
        if not self.connected:
            if command == sm2.Command.INIT_ACK and packet.data[:1] == b'\x00':
                self.connected = True
                self._last_valid = self._t
                self._next_init = None
                self._emit('command', self._t, msg='INIT_ACK', seq=packet.number)
            else:
                self._counts['ignored_unconnected'] += 1
            return
        self._last_valid = self._t
        if command in (sm2.Command.WATCHDOG, sm2.Command.INIT_ACK):
            return
        if command not in ACK_OF:
            self._counts['unknown_commands'] += 1
            self._send(packet.number, sm2.Command.UNKNOWN_COMMAND, bytes((command,)))
            return
        self._log_command(packet)
        if self._in_flight is not None:
            self._counts['busy_refusals'] += 1
            self._send(packet.number, ACK_OF[sm2.Command(command)],
                       sm2.result_data(sm2.Result.BUSY))
            return
        delay = int(self._rng.integers(EXEC_DELAY_US[0], EXEC_DELAY_US[1] + 1))
        self._in_flight = _InFlight(packet, self._t, self._t + delay)

    def _log_command(self, packet: sm2.Packet) -> None:
        fields: dict = {'msg': sm2.command_name(packet.command), 'seq': packet.number}
        if packet.command == sm2.Command.START_CHANNEL_LIST_MODE:
            self._counts['updates_received'] += 1
            try:
                wrist = self._wrist_setting(sm2.parse_start_channel_list(packet.data))
            except (ProtocolError, ConfigError):
                wrist = None
            if wrist is not None:
                fields.update(value=wrist.pulse_width_us, current_ma=wrist.current_ma)
        self._emit('command', self._t, **fields)

    def _execute(self, flight: _InFlight) -> None:
        packet = flight.packet
        command = sm2.Command(packet.command)
        data = b''
        if command == sm2.Command.GET_STIMULATION_MODE:
            data = sm2.get_mode_ack_data(self.mode)
        elif command == sm2.Command.INIT_CHANNEL_LIST_MODE:
            data = sm2.result_data(self._init_list(packet.data))
        elif command == sm2.Command.START_CHANNEL_LIST_MODE:
            data = sm2.result_data(self._start_list(packet.data, flight.received_us))
        elif command == sm2.Command.STOP_CHANNEL_LIST_MODE:
            self._stop_list('StopChannelListMode', fault='NONE')
            data = sm2.result_data(sm2.Result.OK)
        else:
            data = sm2.result_data(self._single_pulse(packet.data))
        self._send(packet.number, ACK_OF[command], data)

    def _init_list(self, data: bytes) -> int:
        if self.mode == sm2.StimulationMode.STARTED:
            return sm2.Result.WRONG_MODE
        try:
            config = sm2.parse_init_channel_list(data)
        except (ProtocolError, ConfigError):
            return sm2.Result.PARAMETER_ERROR
        self.config = config
        self.mode = sm2.StimulationMode.INITIALIZED
        self._settings = []
        return sm2.Result.OK

    def _start_list(self, data: bytes, received_us: int) -> int:
        if self.mode == sm2.StimulationMode.START or self.config is None:
            return sm2.Result.WRONG_MODE
        try:
            settings = sm2.parse_start_channel_list(data)
        except (ProtocolError, ConfigError):
            return sm2.Result.PARAMETER_ERROR
        if len(settings) != len(self.config.channels):
            return sm2.Result.PARAMETER_ERROR
        if not self._update_used:
            self._counts['updates_dropped'] += 1
            self._emit('dropped', self._t, update=self._update_id)
        self._update_id += 1
        self._update_used = False
        self._counts['updates_applied'] += 1
        self._settings = settings
        wrist = self._wrist_setting(settings)
        self._emit('command', self._t, msg='APPLIED', update=self._update_id,
                   received_us=received_us,
                   value=None if wrist is None else wrist.pulse_width_us,
                   current_ma=None if wrist is None else wrist.current_ma)
        if self.mode == sm2.StimulationMode.INITIALIZED:
            self.mode = sm2.StimulationMode.STARTED
            self._interval = int(round(self.config.main_interval_ms * 1000))
            self._next_period = self._t  # the list starts now
            self._emit('state', self._t, state='ARMED', fault='NONE',
                       reason='StartChannelListMode', mode=self.mode.name)
        return sm2.Result.OK

    def _single_pulse(self, data: bytes) -> int:
        if self.mode != sm2.StimulationMode.START:
            return sm2.Result.WRONG_MODE
        try:
            channel, setting = sm2.parse_single_pulse(data)
        except (ProtocolError, ConfigError):
            return sm2.Result.PARAMETER_ERROR
        width = sm2.delivered_width_us(setting.pulse_width_us)
        self._emit('single_pulse', self._t, channel=channel, width_us=width,
                   current_ma=setting.current_ma)
        return sm2.Result.OK

    def _stop_list(self, reason: str, fault: str) -> None:
        was = self.mode
        self.mode = sm2.StimulationMode.START
        self.config = None
        self._settings = []
        self._drive_pw = 0.0
        self._drive_ua = 0.0
        self._last_pw = 0
        if was == sm2.StimulationMode.STARTED or fault != 'NONE':
            self._emit('state', self._t, state='DISARMED', fault=fault, reason=reason,
                       mode=self.mode.name)

    def _wrist_setting(self, settings: list[sm2.ChannelSetting]) -> sm2.ChannelSetting | None:
        channels = self.config.channels if self.config is not None else ()
        if self.channel in channels and len(settings) == len(channels):
            return settings[channels.index(self.channel)]
        return None

    # --- pulses and samples -----------------------------------------------------------
    def _period(self) -> None:
        self._periods += 1
        wrist: sm2.ChannelSetting | None = None
        group = 1
        if self.stimulating and self.config is not None:
            self._update_used = True
            for index, (ch, setting) in enumerate(zip(self.config.channels, self._settings)):
                if self._skipped(ch):
                    continue
                if ch == self.channel:
                    wrist = setting
                    group = int(setting.group) + 1
                else:
                    self._emit('other_pulse', self._t + 1500 * index, channel=ch,
                               width_us=sm2.delivered_width_us(setting.pulse_width_us),
                               current_ma=setting.current_ma)
        width = sm2.delivered_width_us(wrist.pulse_width_us) if wrist is not None else 0
        current = wrist.current_ma if wrist is not None else 0
        charged = wrist is not None and current > 0
        self._last_pw = width if charged else 0
        self._drive_pw = float(min(width, PW_HARD_LIMIT_US)) if charged else 0.0
        self._drive_ua = current * 1000.0 if charged else 0.0
        self._drive_hz = group * 1e6 / self._interval
        self._emit('pulse', self._t, pw_us=self._last_pw, armed=self.stimulating,
                   width_us=width, current_ma=current, update=self._update_id)
        self._next_period += self._interval

    def _skipped(self, channel: int) -> bool:
        config = self.config
        if config is None or channel not in config.low_frequency_channels:
            return False
        return (self._periods - 1) % (config.low_frequency_factor + 1) != 0

    def _sample(self) -> None:
        seq = self.imu.seq
        self._imu_out += self.imu.sample(self._t)
        self._emit('sample', self._t, seq=seq, true_angle_deg=self.rig.true_angle_deg,
                   pw_us=self._last_pw)
        self._next_sample += SAMPLE_PERIOD_US

    def _run_person_to(self, t_us: int) -> None:
        if t_us > self._rig_t:
            self.rig.advance_us(t_us - self._rig_t, self._drive_pw,
                                frequency_hz=self._drive_hz,
                                amplitude_ua=self._drive_ua)
            self._rig_t = t_us
        self._t = t_us

    # --- output -------------------------------------------------------------------
    def _send(self, number: int, command: int, data: bytes) -> None:
        self._out += sm2.encode(number, int(command), data)

    def _send_own(self, command: int, data: bytes) -> None:
        self._send(self._number, command, data)
        self._number = (self._number + 1) % 256
