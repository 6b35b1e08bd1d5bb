# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
A virtual P24 speaking ScienceMode4 (mid level), pure and time-injected.

The emulated behaviour follows the P24 Instructions for Use v1.1 and Hasomed's C
library headers (docs/p24.md, section 4, says which fact comes from where and what
is assumed):

* General commands: Get_stim_status, Get_device_id, Get_extended_version and Reset
  are answered. Low-level commands are not emulated (answered Unknown_cmd).
* Ml_init initialises the mid level and switches the high voltage on (response
  after 2 x 40 ms); Ml_update starts or updates the stimulation of the enabled
  channels and stops the others; Ml_stop stops every channel at once and switches
  the high voltage off (response after 40 ms); Ml_get_current_data reports which
  channels stimulate and each channel's error state. Commands run one at a time,
  in the order they arrive; other responses go out 1 ms after execution starts.
* The 2 s timeout: while stimulating, if neither Ml_update nor Ml_get_current_data
  arrives for 2 s, every channel stops; the mid level stays initialised and an
  Ml_update starts the stimulation again. There is no emergency stop.
* A point shorter than 10 us lasts 10 us, 0 included: only current 0 (or a stopped
  channel) means no charge.
* Errors (electrode, pulse timeout, pulse low current) are injected with
  :meth:`P24Device.inject_error`: the channel stops (every channel if Ml_init asked
  to stop all on an error) and reports the error state in Ml_get_current_data_ack.
  Assumed (the IFU does not say): the error latches until Ml_init, Ml_stop or Reset;
  an Ml_update is acknowledged but does not restart a channel in error.

The wrist (a :class:`VirtualRig`) sits on ``channel``. Its pulse width is the
duration of the first point with a current other than 0 (a biphasic pattern's phase
width), capped at the rig's 350 us; its current that point's. The IMU on the forearm
is a separate device (:class:`ImuOnlySource`) whose SAMPLE frames collect in
:meth:`take_imu`.
"""

from collections import deque
from dataclasses import dataclass
import math
from typing import Callable

from wrist_fes.errors import ConfigError, ProtocolError
from wrist_fes.protocol import sciencemode4 as sm4
from wrist_fes.protocol.v1 import PW_HARD_LIMIT_US
from wrist_fes.sim.imu_source import ImuOnlySource, SAMPLE_PERIOD_US
from wrist_fes.sim.rig import VirtualRig

EventSink = Callable[..., None]
IDLE_TICK_US = 20000  # the log's 'pulse' tick while the wrist channel does not stimulate
RESPONSE_US = 1000  # assumed: no response time is documented for the P24
EXECUTION_US: dict[int, int] = {
    sm4.Command.ML_INIT: sm4.ML_INIT_EXECUTION_MS * 1000,
    sm4.Command.ML_STOP: sm4.ML_STOP_EXECUTION_MS * 1000}
DEVICE_ID = 'VIRTUALP24'
VERSION = sm4.Version(firmware=(0, 0, 0), science_mode=(4, 0, 0), firmware_hash=0,
                      hash_type=0, hash_valid=False)
PATTERN_RESERVE_US = 60  # the C library's mute (40 us) and reserve (20 us) per pattern
ERROR_NAMES = {state.name: state for state in sm4.ChannelState if state != sm4.ChannelState.OK}
BAD_FRAME = -1  # the queue's stand-in for a frame the decoder rejected


@dataclass(frozen=True)
class DeviceCounts:
    """What the virtual P24 has done so far."""

    updates_received: int
    updates_applied: int
    updates_dropped: int
    refused: int
    transfer_errors: int
    unknown_commands: int
    current_data_requests: int
    timeouts: int
    errors_injected: int


@dataclass
class _Running:
    """One stimulating channel."""

    config: sm4.ChannelConfig
    next_pulse_us: int
    ramp_left: int
    update_id: int
    used: bool = False


@dataclass
class _Queued:
    packet: sm4.Packet
    received_us: int


class P24Device:
    """
    The P24's mid level with the virtual person on one channel.

    :param subject: virtual subject code (S1, S2, F01 .. F20).
    :param seed: seed of the person and the IMU.
    :param on_event: ``on_event(kind, t_us, **fields)`` for the event log
        (docs/virtual_device.md; kinds 'pulse', 'sample', 'command', 'state', 'dropped').
    :param start_us: device clock at power-on (us).
    :param channel: the channel (1 to 8) whose electrodes sit on the wrist flexors.
    :param rig: a ready rig instead of ``VirtualRig(subject, seed)``.
    """

    def __init__(self, subject: str = 'S1', seed: int = 0, on_event: EventSink | None = None,
                 *, start_us: int = 0, channel: int = 1, rig: VirtualRig | None = None) -> None:
        if not (isinstance(channel, int) and 1 <= channel <= sm4.CHANNELS):
            raise ConfigError(f'channel={channel!r} is out of range: allowed 1 to 8')
        if isinstance(start_us, bool) or not isinstance(start_us, int) or start_us < 0:
            raise ConfigError(f'start_us={start_us!r} is out of range: allowed an integer >= 0')
        self.rig = rig if rig is not None else VirtualRig(subject, seed)
        self.imu = ImuOnlySource(self.rig)
        self.channel = channel
        self._emit: EventSink = on_event or (lambda kind, t_us, **fields: None)
        self._decoder = sm4.StreamDecoder()
        self._t = start_us
        self._rig_t = start_us
        self._out = bytearray()
        self._imu_out = bytearray()
        self.status = sm4.StimStatus.NO_LEVEL_INITIALIZED
        self.stop_all_on_error = False
        self._running: dict[int, _Running] = {}
        self.states = [sm4.ChannelState.OK] * sm4.CHANNELS
        self._queue: deque[_Queued] = deque()
        self._busy_until: int | None = None
        self._reply: tuple[int, int, bytes] | None = None  # (number, command, data) at busy end
        self._last_alive = start_us
        self._update_id = 0
        self._next_tick = start_us + IDLE_TICK_US
        self._next_sample = start_us + SAMPLE_PERIOD_US
        self._drive_pw = 0.0
        self._drive_ua = 0.0
        self._drive_hz = 1e6 / IDLE_TICK_US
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
        """Return True while the wrist channel stimulates (its pulses may carry current)."""
        return self.channel in self._running

    @property
    def wrist_current_ma(self) -> float:
        """Return the current (mA) of the wrist channel's last pulse (0 = no charge)."""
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
        times = [self._next_sample]
        times += [run.next_pulse_us for run in self._running.values()]
        if not self.stimulating:
            times.append(self._next_tick)
        if self._busy_until is not None:
            times.append(self._busy_until)
        if self._running:
            times.append(self._last_alive + sm4.ML_TIMEOUT_MS * 1000)
        return int(min(times))

    # --- host side --------------------------------------------------------------
    def receive(self, data: bytes) -> None:
        """Handle the host's bytes at the current device time."""
        for item in self._decoder.feed(data):
            if item.packet is None:
                self._counts['transfer_errors'] += 1
                self._emit('command', self._t, msg='BAD_FRAME', error=str(item.error))
                self._queue.append(_Queued(sm4.Packet(0, BAD_FRAME), self._t))
            else:
                self._on_packet(item.packet)
        self._start_next()

    def take_imu(self) -> bytes:
        """Return (and clear) the IMU device's output since the last call."""
        out = bytes(self._imu_out)
        self._imu_out.clear()
        return out

    def inject_error(self, state: sm4.ChannelState) -> None:
        """Raise an error on the wrist channel now: it (or every channel) stops."""
        if state == sm4.ChannelState.OK or self.channel not in self._running:
            return
        self._counts['errors_injected'] += 1
        self.states[self.channel - 1] = state
        stopped = list(self._running) if self.stop_all_on_error else [self.channel]
        for channel in stopped:
            self._stop_channel(channel, f'channel {self.channel} {state.name}', state.name)
        self._settle_status()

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
        """Stop stimulation now (nothing sent); return pending output."""
        for channel in list(self._running):
            self._stop_channel(channel, reason, 'NONE')
        out = bytes(self._out)
        self._out.clear()
        return out

    # --- scheduling ---------------------------------------------------------------
    def _run_due(self, now: int) -> None:
        if self._running and now >= self._last_alive + sm4.ML_TIMEOUT_MS * 1000:
            self._timeout()
        if self._busy_until is not None and now >= self._busy_until:
            self._finish()
        for channel in sorted(self._running):
            run = self._running.get(channel)
            if run is not None and now >= run.next_pulse_us:
                self._pulse(channel, run)
        if not self.stimulating and now >= self._next_tick:
            self._idle_tick()
        if now >= self._next_sample:
            self._sample()

    def _timeout(self) -> None:
        self._counts['timeouts'] += 1
        for channel in list(self._running):
            self._stop_channel(channel, 'timeout: no Ml_update or Ml_get_current_data for 2 s',
                               'TIMEOUT')
        self._settle_status()

    # --- packets ------------------------------------------------------------------
    def _on_packet(self, packet: sm4.Packet) -> None:
        command = packet.command
        if command in (sm4.Command.ML_UPDATE, sm4.Command.ML_GET_CURRENT_DATA):
            self._last_alive = self._t  # the keep-alive counts from arrival
        fields: dict = {'msg': sm4.command_name(command), 'seq': packet.number}
        if command == sm4.Command.ML_UPDATE:
            self._counts['updates_received'] += 1
            fields.update(self._wrist_fields(packet.data))
        self._emit('command', self._t, **fields)
        self._queue.append(_Queued(packet, self._t))

    def _wrist_fields(self, data: bytes) -> dict:
        try:
            config = sm4.parse_ml_update(data).get(self.channel)
        except (ProtocolError, ConfigError):
            return {}
        point = _charged_point(config)
        if point is None:
            return {'value': 0 if config is None else config.points[0].time_us,
                    'current_ma': 0.0}
        return {'value': point.time_us, 'current_ma': abs(point.current_ma)}

    def _start_next(self) -> None:
        while self._busy_until is None and self._queue:
            item = self._queue.popleft()
            number, command, data, duration = self._execute(item)
            if command is None:
                continue
            self._reply = (number, command, data)
            self._busy_until = self._t + duration

    def _finish(self) -> None:
        assert self._reply is not None
        number, command, data = self._reply
        self._out += sm4.encode(number, command, data)
        self._busy_until = None
        self._reply = None
        self._start_next()

    def _execute(self, item: _Queued) -> tuple[int, int | None, bytes, int]:
        """Apply one command now; return (number, response command, data, duration us)."""
        packet = item.packet
        number, command = packet.number, packet.command
        if command == BAD_FRAME:
            return 0, sm4.Command.GENERAL_ERROR, sm4.result_data(sm4.Result.TRANSFER_ERROR), \
                RESPONSE_US
        handlers: dict[int, Callable[[sm4.Packet, int], bytes]] = {
            sm4.Command.ML_INIT: self._ml_init, sm4.Command.ML_UPDATE: self._ml_update,
            sm4.Command.ML_STOP: self._ml_stop,
            sm4.Command.ML_GET_CURRENT_DATA: self._ml_get_current_data,
            sm4.Command.GET_STIM_STATUS: self._get_stim_status,
            sm4.Command.GET_DEVICE_ID: lambda p, t: sm4.device_id_ack_data(DEVICE_ID),
            sm4.Command.GET_EXTENDED_VERSION: lambda p, t: sm4.extended_version_ack_data(
                VERSION),
            sm4.Command.RESET: self._reset,
        }
        handler = handlers.get(command)
        if handler is None:
            self._counts['unknown_commands'] += 1
            return number, sm4.Command.UNKNOWN_CMD, sm4.result_data(
                sm4.Result.INVALID_CMD_ERROR), RESPONSE_US
        data = handler(packet, item.received_us)
        if data[:1] != b'\x00':
            self._counts['refused'] += 1
        return number, command + 1, data, EXECUTION_US.get(command, RESPONSE_US)

    def _ml_init(self, packet: sm4.Packet, received_us: int) -> bytes:
        try:
            stop_all = sm4.parse_ml_init(packet.data)
        except ProtocolError:
            return sm4.result_data(sm4.Result.PARAMETER_ERROR)
        for channel in list(self._running):
            self._stop_channel(channel, 'Ml_init', 'NONE')
        self.stop_all_on_error = stop_all
        self.states = [sm4.ChannelState.OK] * sm4.CHANNELS
        self.status = sm4.StimStatus.MID_LEVEL_INITIALIZED
        return sm4.result_data(sm4.Result.SUCCESSFUL)

    def _ml_update(self, packet: sm4.Packet, received_us: int) -> bytes:
        if self.status not in (sm4.StimStatus.MID_LEVEL_INITIALIZED,
                               sm4.StimStatus.MID_LEVEL_RUNNING):
            return sm4.result_data(sm4.Result.NOT_INITIALIZED)
        try:
            channels = sm4.parse_ml_update(packet.data)
        except (ProtocolError, ConfigError):
            return sm4.result_data(sm4.Result.PARAMETER_ERROR)
        if not _fits(channels):
            return sm4.result_data(sm4.Result.PARAMETER_ERROR)
        for channel in [c for c in self._running if c not in channels]:
            self._stop_channel(channel, 'Ml_update disables it', 'NONE')
        self._update_id += 1
        self._counts['updates_applied'] += 1
        for channel, config in channels.items():
            self._apply(channel, config)
        self._settle_status()
        wrist = channels.get(self.channel)
        point = _charged_point(wrist)
        self._emit('command', self._t, msg='APPLIED', update=self._update_id,
                   received_us=received_us,
                   value=None if wrist is None else (point or wrist.points[0]).time_us,
                   current_ma=None if wrist is None else abs(point.current_ma if point else 0))
        return sm4.result_data(sm4.Result.SUCCESSFUL)

    def _apply(self, channel: int, config: sm4.ChannelConfig) -> None:
        run = self._running.get(channel)
        if run is None:
            if self.states[channel - 1] != sm4.ChannelState.OK:
                return  # latched until Ml_init, Ml_stop or Reset (assumed)
            self._running[channel] = _Running(config, self._t, config.ramp, self._update_id)
            if channel == self.channel:
                self._emit('state', self._t, state='ARMED', fault='NONE', reason='Ml_update',
                           status=sm4.StimStatus.MID_LEVEL_RUNNING.name)
            return
        if not run.used and channel == self.channel:
            self._counts['updates_dropped'] += 1
            self._emit('dropped', self._t, update=run.update_id)
        if config.period_ms != run.config.period_ms:
            last = run.next_pulse_us - int(round(run.config.period_ms * 1000))
            run.next_pulse_us = max(self._t, last + int(round(config.period_ms * 1000)))
        run.config = config
        run.update_id = self._update_id
        run.used = False

    def _ml_stop(self, packet: sm4.Packet, received_us: int) -> bytes:
        if self.status not in (sm4.StimStatus.MID_LEVEL_INITIALIZED,
                               sm4.StimStatus.MID_LEVEL_RUNNING):
            return sm4.result_data(sm4.Result.NOT_INITIALIZED)
        for channel in list(self._running):
            self._stop_channel(channel, 'Ml_stop', 'NONE')
        self.status = sm4.StimStatus.NO_LEVEL_INITIALIZED
        self.states = [sm4.ChannelState.OK] * sm4.CHANNELS
        return sm4.result_data(sm4.Result.SUCCESSFUL)

    def _ml_get_current_data(self, packet: sm4.Packet, received_us: int) -> bytes:
        self._counts['current_data_requests'] += 1
        if packet.data != bytes((sm4.DATA_CHANNELS,)):
            return sm4.result_data(sm4.Result.PARAMETER_ERROR)
        active = tuple(ch in self._running for ch in range(1, sm4.CHANNELS + 1))
        return sm4.ml_get_current_data_ack_data(sm4.CurrentData(
            result=sm4.Result.SUCCESSFUL, active=active, states=tuple(self.states)))

    def _get_stim_status(self, packet: sm4.Packet, received_us: int) -> bytes:
        on = self.status != sm4.StimStatus.NO_LEVEL_INITIALIZED
        return sm4.stim_status_ack_data(self.status,
                                        sm4.HighVoltage.V150 if on else sm4.HighVoltage.OFF)

    def _reset(self, packet: sm4.Packet, received_us: int) -> bytes:
        for channel in list(self._running):
            self._stop_channel(channel, 'Reset', 'NONE')
        self.status = sm4.StimStatus.NO_LEVEL_INITIALIZED
        self.states = [sm4.ChannelState.OK] * sm4.CHANNELS
        return sm4.result_data(sm4.Result.SUCCESSFUL)

    def _stop_channel(self, channel: int, reason: str, fault: str) -> None:
        if self._running.pop(channel, None) is None:
            return
        if channel == self.channel:
            self._drive_pw = self._drive_ua = 0.0
            self._last_pw = 0
            self._next_tick = self._t
            self._emit('state', self._t, state='DISARMED', fault=fault, reason=reason,
                       status=self.status.name)

    def _settle_status(self) -> None:
        if self.status in (sm4.StimStatus.MID_LEVEL_INITIALIZED,
                           sm4.StimStatus.MID_LEVEL_RUNNING):
            self.status = (sm4.StimStatus.MID_LEVEL_RUNNING if self._running
                           else sm4.StimStatus.MID_LEVEL_INITIALIZED)

    # --- pulses and samples -----------------------------------------------------------
    def _pulse(self, channel: int, run: _Running) -> None:
        config = run.config
        point = _charged_point(config)
        scale = 1.0
        if run.ramp_left > 0:
            scale = (config.ramp - run.ramp_left + 1) / (config.ramp + 1)
            run.ramp_left -= 1
        width = sm4.delivered_time_us(point.time_us if point else config.points[0].time_us)
        current = abs(point.current_ma) * scale if point else 0.0
        run.used = True
        run.next_pulse_us += int(round(config.period_ms * 1000))
        if channel != self.channel:
            self._emit('other_pulse', self._t, channel=channel, width_us=width,
                       current_ma=current)
            return
        charged = current > 0.0
        self._last_pw = width if charged else 0
        self._drive_pw = float(min(width, PW_HARD_LIMIT_US)) if charged else 0.0
        self._drive_ua = current * 1000.0 if charged else 0.0
        self._drive_hz = 1000.0 / config.period_ms
        self._emit('pulse', self._t, pw_us=self._last_pw, armed=True, width_us=width,
                   current_ma=current, update=run.update_id)

    def _idle_tick(self) -> None:
        self._emit('pulse', self._t, pw_us=0, armed=False, width_us=0, current_ma=0.0,
                   update=self._update_id)
        self._next_tick = self._t + IDLE_TICK_US

    def _sample(self) -> None:
        seq = self.imu.seq
        self._imu_out += self.imu.sample(self._t)
        self._emit('sample', self._t, seq=seq, true_angle_deg=self.rig.true_angle_deg,
                   pw_us=self._last_pw)
        self._next_sample += SAMPLE_PERIOD_US

    def _run_person_to(self, t_us: int) -> None:
        if t_us > self._rig_t:
            self.rig.advance_us(t_us - self._rig_t, self._drive_pw,
                                frequency_hz=self._drive_hz, amplitude_ua=self._drive_ua)
            self._rig_t = t_us
        self._t = t_us


def _charged_point(config: sm4.ChannelConfig | None) -> sm4.Point | None:
    """Return the first point with a current other than 0 (None: the pattern carries none)."""
    if config is None:
        return None
    return next((p for p in config.points if p.current_ma != 0.0), None)


def _fits(channels: dict[int, sm4.ChannelConfig]) -> bool:
    """
    Return True if the patterns fit their periods.

    The C library (smpt_ml_packet_validity.c, ``check_parameters``) refuses an update
    whose patterns, each with 60 us of mute and reserve, add up to 1 ms or more per
    ms of period.
    """
    load = sum((c.pattern_us + PATTERN_RESERVE_US) / c.period_ms for c in channels.values())
    return math.ceil(load) < 1000
