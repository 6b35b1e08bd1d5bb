# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The RehaStim2 backend: ScienceMode2 over a serial link, plus a separate IMU link.

One I/O thread owns every command to the device (the protocol allows one
command in flight: each waits for its response, at most 100 ms by the
description). It always sends the newest pulse-width command, never an old one
again, and no faster than ``min_update_spacing`` of the stimulation interval.

Safety rules (docs/safety.md, docs/rehastim2.md):

* "0 us" is sent as current 0 mA (the device raises any width under 20 us to
  20 us, 0 included); disarm, stop and every fault also stop the channel list.
* The keep-alive (ScienceMode2 Watchdog packet, every 0.5 s) runs only while
  disarmed. While armed, only fresh pulse-width commands feed the device's
  1200 ms watchdog, so no thread of ours keeps stimulation going once commands
  stop: the command timeout (the bridge's 0.1 s less 6 ms for the device's
  execution delay, checked by the bridge and every 10 ms by the I/O thread itself)
  sends 0 mA and stops the list first.
* A StimulationError from the device (emergency switch, electrode, module), a
  repeated Init while armed (the device reset), two updates in a row without a
  response within 100 ms each, a refused command or no Init at all: ERROR, disarm,
  a log line; nothing re-arms except an explicit ``arm(True)``. One late response
  is a warning (a host stall of the bridge process shows up like that).
* Arming is refused without a live writer (``NO_WRITER``): no pulse-width command
  within the backend's command timeout (the bridge's less 6 ms), since the device
  would then be left to its 1200 ms watchdog. Disarming is always allowed.
"""

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
import threading
import time

import serial

from wrist_fes.errors import ConfigError
from wrist_fes.link.backend import BackendDiagnostics, BackendSettings, EventCallback
from wrist_fes.link.backend import SampleCallback, writer_problem
from wrist_fes.link.serial_link import open_serial, SerialLink
from wrist_fes.link.stimulator import SampleStamper, StampedSample
from wrist_fes.protocol import sciencemode2 as sm2
from wrist_fes.protocol.command_guard import check_limit, CommandTimeout, sanitize_pulse_width
from wrist_fes.protocol.command_guard import SanitizedCommand
from wrist_fes.protocol.v1 import Packet as V1Packet, Sample, Status

KEEPALIVE_S = 0.5
# The device executes a command up to 24 ms after it arrives and the I/O thread checks
# the timeout every 10 ms, so no current follows the last command within timeout -
# EARLY_S + 10 + 24 + one 20 ms interval. 6 ms is the least early action that keeps
# that within the 150 ms target (94 + 10 + 24 + 20 = 148 ms) while leaving the most
# tolerance of host stalls (94 ms between two commands; protocol v1's watchdog: 100 ms).
EARLY_S = 0.006
SILENT_DEVICE_S = 0.5  # armed and no response at all for this long: the link is a fault
LinkFactory = Callable[..., SerialLink]


@dataclass(frozen=True)
class Rehastim2Config:
    """
    RehaStim2 settings.

    :param channel: stimulation channel on the wrist flexors (1 to 8).
    :param current_ma: pulse current (mA, whole, 1 to 130); the subject's amplitude.
    :param frequency_hz: stimulation rate (Hz); 1000/f must be a main interval of
        8 to 1025 ms in 0.5 ms steps (50 Hz = 20 ms).
    :param pw_limit_us: pulse-width limit (us, above 0 up to 350).
    :param command_timeout_s: the bridge's command timeout (s, 0.05 to 1.0). The backend
        acts ``EARLY_S`` (6 ms) earlier, so that the current stops within 150 ms of the
        last command although the device executes a command up to 24 ms late.
    :param response_timeout_s: a response later than this is a fault (description: 100 ms).
    :param init_timeout_s: no Init for this long after the port opened is an ERROR.
    :param min_update_spacing: least time between two updates, as a fraction of the
        stimulation interval (updates faster than the interval are dropped by the device).
    """

    channel: int = 1
    current_ma: int = 25
    frequency_hz: float = 50.0
    pw_limit_us: float = 350.0
    command_timeout_s: float = 0.1
    response_timeout_s: float = sm2.MAX_RESPONSE_MS / 1000.0
    init_timeout_s: float = 1.5
    min_update_spacing: float = 0.75

    def __post_init__(self) -> None:
        """Check every field (ConfigError names it and the range)."""
        check_limit(self.pw_limit_us)
        if not (isinstance(self.channel, int) and 1 <= self.channel <= sm2.CHANNELS):
            raise ConfigError(f'channel={self.channel!r} is out of range: allowed 1 to 8')
        if not (isinstance(self.current_ma, int) and 1 <= self.current_ma <= sm2.CURRENT_MAX_MA):
            raise ConfigError(f'current_ma={self.current_ma!r} is out of range: allowed whole '
                              'mA, 1 to 130')
        if not 0.05 <= self.command_timeout_s <= 1.0:
            raise ConfigError(f'command_timeout_s={self.command_timeout_s!r} is out of range: '
                              '0.05 to 1.0 s for a RehaStim2 (the backend acts 6 ms earlier)')
        if not 0.0 <= self.min_update_spacing <= 1.0:
            raise ConfigError(f'min_update_spacing={self.min_update_spacing!r} is out of range: '
                              '0 to 1')
        self.channel_list()  # checks the interval

    @property
    def effective_timeout_s(self) -> float:
        """Return the command timeout the backend applies (s): the bridge's less 6 ms."""
        return self.command_timeout_s - EARLY_S

    @property
    def interval_s(self) -> float:
        """Return the main stimulation interval (s)."""
        return 1.0 / self.frequency_hz

    def channel_list(self) -> sm2.ChannelListConfig:
        """Return the InitChannelListMode parameters (one channel, single pulses)."""
        if not self.frequency_hz > 0:
            raise ConfigError(f'frequency_hz={self.frequency_hz!r} is out of range: allowed '
                              'about 1 to 125 Hz (a main interval of 8 to 1025 ms)')
        interval = round(2000.0 / self.frequency_hz) / 2.0
        if abs(interval - 1000.0 / self.frequency_hz) > 1e-6:
            raise ConfigError(f'frequency_hz={self.frequency_hz!r} gives a main interval of '
                              f'{1000.0 / self.frequency_hz:g} ms: allowed 0.5 ms steps '
                              '(e.g. 50 Hz = 20 ms, 40 Hz = 25 ms)')
        return sm2.ChannelListConfig(channels=(self.channel,), main_interval_ms=interval)


def rehastim2_from_settings(settings: BackendSettings, on_sample: SampleCallback,
                            on_event: EventCallback) -> 'Rehastim2Stimulator':
    """Build the RehaStim2 backend from the bridge's parameters."""
    if abs(settings.amplitude_ma - round(settings.amplitude_ma)) > 1e-9:
        raise ConfigError(f'amplitude_ma={settings.amplitude_ma!r} is not whole: the '
                          'RehaStim2 takes whole mA (its hardware steps are 2 mA)')
    config = Rehastim2Config(channel=settings.channel,
                             current_ma=int(round(settings.amplitude_ma)),
                             frequency_hz=settings.frequency_hz,
                             pw_limit_us=settings.pw_limit_us,
                             command_timeout_s=settings.command_timeout_s)
    port, imu_port, imu_baud = settings.port, settings.imu_port, settings.imu_baud

    def stim_link(on_packet, on_state) -> SerialLink:
        return SerialLink(port, sm2.BAUD, on_packet, on_state,
                          opener=lambda p, b: open_serial(p, b, serial.PARITY_EVEN),
                          decoder=sm2.StreamDecoder())

    def imu_link(on_packet, on_state) -> SerialLink:
        return SerialLink(imu_port, imu_baud, on_packet, on_state)
    return Rehastim2Stimulator(stim_link, config, on_sample, on_event,
                               imu_link_factory=imu_link if imu_port else None)


@dataclass
class _Request:
    """A command the I/O thread runs for a caller waiting on ``done``."""

    kind: str  # 'arm', 'disarm', 'stop', 'off'
    reason: str = ''
    ok: bool = False
    message: str = ''

    def __post_init__(self) -> None:
        self.done = threading.Event()


class Rehastim2Stimulator:
    """
    One RehaStim2 session (ScienceMode2), with the IMU on its own protocol v1 link.

    :param link_factory: builds the stimulator's SerialLink (on_packet, on_state).
    :param config: the settings.
    :param on_sample: called with each StampedSample of the IMU link.
    :param on_event: called with (level, text) for the log.
    :param imu_link_factory: builds the IMU's SerialLink; None = no IMU here.
    :param clock: monotonic clock (s).
    :param wall_clock: host clock (s) that anchors IMU stamps.
    """

    def __init__(self, link_factory: LinkFactory, config: Rehastim2Config,
                 on_sample: SampleCallback, on_event: EventCallback,
                 imu_link_factory: LinkFactory | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 wall_clock: Callable[[], float] = time.time) -> None:
        self.config = config
        self._on_sample = on_sample
        self._on_event = on_event
        self._clock = clock
        self._timeout = CommandTimeout(config.effective_timeout_s)
        self._last_command_s: float | None = None  # newest command (s), kept over disarms
        self._stamper = SampleStamper(wall_clock)
        self._cv = threading.Condition()
        self._requests: deque = deque()
        self._latest: SanitizedCommand | None = None  # newest command not yet sent
        self._response: sm2.Packet | None = None
        self._expect: tuple[int, int] | None = None  # (number, response command)
        self._number = 0
        self._stop_thread = threading.Event()
        self._thread: threading.Thread | None = None
        self._armed = False
        self.connected = False  # InitAck sent since the port opened
        self._closing = False
        self.fault = 'NONE'
        self.device_version: int | None = None
        self._opened_at: float | None = None
        self._init_missing_logged = False
        self._last_tx = -1e9
        self._last_update = -1e9
        self.applied_pw_us = 0  # width the device acknowledged with current > 0 (0 = none)
        self.imu_status: Status | None = None
        self.samples = 0
        self.updates_sent = 0
        self.updates_busy = 0
        self.updates_unanswered = 0
        self.missed_in_row = 0
        self._last_response_s = -1e9
        self.response_ms: deque = deque(maxlen=500)
        self.link = link_factory(self._on_frame, self._on_link_state)
        self.imu_link = (imu_link_factory(self._on_imu_packet, self._on_imu_state)
                         if imu_link_factory is not None else None)

    # --- interface --------------------------------------------------------------
    @property
    def armed(self) -> bool:
        """Return True while the channel list runs on our request."""
        return self._armed

    @property
    def port(self) -> str:
        """Return the stimulator's port."""
        return self.link.port

    def describe(self) -> str:
        """Return the start-up log line."""
        c = self.config
        imu = self.imu_link.port if self.imu_link is not None else 'none (sensor_msgs/Imu driver)'
        return (f'RehaStim2 (ScienceMode2, 460800 8E1) on {self.link.port}, IMU {imu}: '
                f'channel {c.channel}, {c.current_ma} mA, {c.frequency_hz:g} Hz, limit '
                f'{c.pw_limit_us:g} us, command timeout {c.command_timeout_s} s, device '
                f'watchdog {sm2.WATCHDOG_TIMEOUT_MS} ms')

    def start(self) -> None:
        """Open the links and start the I/O thread."""
        self._thread = threading.Thread(target=self._run, name='rehastim2-io', daemon=True)
        self._thread.start()
        self.link.start()
        if self.imu_link is not None:
            self.imu_link.start()

    def close(self) -> None:
        """Send 0 mA and stop the channel list, then close the links."""
        if self._thread is not None and self._thread.is_alive():
            self._on_event('WARN', 'stimulation off: bridge shutting down')
            self._call(_Request('off', 'bridge shutting down'), 0.5)
        self._closing = True
        self._stop_thread.set()
        with self._cv:
            self._cv.notify_all()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
        self.link.stop()
        if self.imu_link is not None:
            self.imu_link.stop()

    def set_pulse_width(self, value: float) -> SanitizedCommand:
        """Sanitise one fresh command (us); the I/O thread sends the newest one."""
        command = sanitize_pulse_width(value, self.config.pw_limit_us)
        if command.warning:
            self._on_event('WARN', command.warning)
        now = self._clock()
        self._timeout.feed(now)
        self._last_command_s = now
        if self._armed:  # a command while disarmed is never kept for later
            with self._cv:
                self._latest = command
                self._cv.notify_all()
        return command

    def command_age(self) -> float | None:
        """Return seconds since the newest pulse-width command, or None if none came yet."""
        return None if self._last_command_s is None else self._clock() - self._last_command_s

    def arm(self, on: bool) -> tuple[bool, str]:
        """
        Arm (init and start the channel list at 0 mA) or disarm; wait for the device.

        Arming is refused (``backend.NO_WRITER``) unless a pulse-width command arrived
        within the backend's command timeout; disarming is always allowed.
        """
        if on and not self.link.connected:
            return False, f'link to {self.link.port} is down: cannot arm'
        if on and not self.connected:
            return False, ('arm refused: no Init from the RehaStim2 since the port opened '
                           '(is it on and in ScienceMode2?)')
        problem = (writer_problem(self.command_age(), self.config.effective_timeout_s,
                                  ': command_timeout_s less 0.006 s') if on else '')
        if problem:
            return False, problem
        return self._call(_Request('arm' if on else 'disarm'), 1.0)

    def stop(self) -> tuple[bool, str]:
        """Emergency stop: no further current, the list stopped; latched until arm."""
        self._armed = False
        self.fault = 'ESTOP'
        self._timeout.clear()
        return self._call(_Request('stop'), 1.0)

    def safe_off(self, reason: str) -> None:
        """Disarm now; the I/O thread sends 0 mA and stops the list (no waiting)."""
        self._armed = False
        self._timeout.clear()
        self._on_event('WARN', f'stimulation off: {reason}')
        with self._cv:
            self._latest = None
            self._requests.append(_Request('off', reason))
            self._cv.notify_all()

    def check_command_timeout(self) -> str | None:
        """If armed and no fresh command came for the timeout, go safe; return why."""
        if not self._armed:
            return None
        now = self._clock()
        if not self._timeout.expired(now):
            return None
        age = self._timeout.age(now)
        reason = (f'no pulse-width command for {age:.3f} s (timeout '
                  f'{self.config.command_timeout_s:.3f} s less 0.006 s for the execution '
                  'delay of the RehaStim2)' if age is not None
                  else 'armed without any pulse-width command')
        self.safe_off(reason)
        return reason

    def diagnostics(self) -> BackendDiagnostics:
        """Return ERROR while the link is down, no Init came, or after a device fault."""
        stats = self.link.stats()
        level, message = 'OK', 'link up'
        if not stats.connected:
            level, message = 'ERROR', f'link down: {stats.last_error}'
        elif not self.connected:
            level, message = ('ERROR' if self._init_overdue() else 'WARN',
                              'no Init from the RehaStim2 yet')
        elif self.fault not in ('NONE', 'ESTOP'):
            level, message = 'ERROR', f'device fault {self.fault}: disarmed until stim/arm'
        elif stats.decoder.bad:
            level = 'WARN'
        imu = self.imu_link.stats() if self.imu_link is not None else None
        values = {
            'device': 'rehastim2', 'link': 'up' if stats.connected else 'down',
            'port': self.link.port, 'state': 'ARMED' if self._armed else 'DISARMED',
            'fault': self.fault, 'init_ack': self.connected,
            'frames_ok': stats.decoder.ok, 'frames_bad': stats.decoder.bad,
            'tx_frames': stats.tx_frames, 'tx_errors': stats.tx_errors,
            'connects': stats.connects, 'disconnects': stats.disconnects,
            'updates_sent': self.updates_sent, 'updates_busy': self.updates_busy,
            'updates_unanswered': self.updates_unanswered,
            'response_ms_max': f'{max(self.response_ms):.1f}' if self.response_ms else '',
            'pw_limit_us': self.config.pw_limit_us, 'current_ma': self.config.current_ma,
            'channel': self.config.channel, 'last_error': stats.last_error,
            'imu_link': 'none' if imu is None else ('up' if imu.connected else 'down'),
            'imu_frames_bad': '' if imu is None else imu.decoder.bad,
        }
        if imu is not None and not imu.connected and level == 'OK':
            level, message = 'ERROR', f'IMU link down: {imu.last_error}'
        return BackendDiagnostics(level, message, values)

    # --- reader thread ------------------------------------------------------------
    def _on_frame(self, item: sm2.Decoded) -> None:
        packet = item.packet
        if packet is None:
            return
        if packet.command == sm2.Command.INIT:
            self._on_init(packet)
        elif packet.command == sm2.Command.STIMULATION_ERROR:
            self._on_stimulation_error(packet)
        elif packet.command == sm2.Command.UNKNOWN_COMMAND:
            self._on_event('WARN', f'the RehaStim2 did not know command {packet.data.hex()}')
        with self._cv:
            if self._expect == (packet.number, packet.command):
                self._response = packet
                self._cv.notify_all()

    def _on_init(self, packet: sm2.Packet) -> None:
        version = packet.data[0] if packet.data else None
        was_connected = self.connected
        self.connected = self.link.send_bytes(sm2.encode(packet.number, sm2.Command.INIT_ACK,
                                                         sm2.result_data(sm2.Result.OK)))
        self._last_tx = self._clock()
        if self.device_version != version:
            self.device_version = version
            self._on_event('INFO', f'RehaStim2 Init (protocol version {version}): InitAck sent')
        if was_connected and self._armed:
            self._device_fault('DEVICE_RESET', 'the RehaStim2 sent Init again (its 1200 ms '
                               'watchdog expired or it restarted): it stopped stimulating')
        elif was_connected:
            self._on_event('WARN', 'the RehaStim2 sent Init again while disarmed (it reset); '
                                   'InitAck sent')

    def _on_stimulation_error(self, packet: sm2.Packet) -> None:
        code = sm2.parse_result(packet) if packet.data else 0
        try:
            name = sm2.StimulationError(code).name
        except ValueError:
            name = f'STIMULATION_ERROR_{code}'
        self._device_fault(name, f'RehaStim2 stimulation error {name} ({code}): the device '
                                 'stopped stimulating')

    def _device_fault(self, name: str, text: str) -> None:
        self._armed = False
        self.fault = name
        self.applied_pw_us = 0
        self._timeout.clear()
        self._on_event('ERROR', f'{text}; disarmed, re-arm only with stim/arm after '
                                'fixing the cause')
        with self._cv:
            self._latest = None
            self._requests.append(_Request('off', name))
            self._cv.notify_all()

    def _on_link_state(self, connected: bool, reason: str) -> None:
        self.connected = False
        self._init_missing_logged = False
        if connected:
            self._opened_at = self._clock()
            self._on_event('INFO', f'link up: {reason}; waiting for the RehaStim2 Init, '
                                   'staying disarmed')
            return
        self._opened_at = None
        if self._armed:
            self._armed = False
            self.fault = 'LINK_DOWN'
        self.applied_pw_us = 0
        self._timeout.clear()
        self._on_event('INFO' if self._closing else 'ERROR', f'link down: {reason}')

    def _on_imu_packet(self, packet: V1Packet) -> None:
        message = packet.message
        if isinstance(message, Status):
            self.imu_status = message
        elif isinstance(message, Sample):
            reading, dev_us = self._stamper.reading(message, self.imu_status)
            self.samples += 1
            self._on_sample(StampedSample(reading=reading, device_t_us=dev_us,
                                          pw_us=self.applied_pw_us, armed=self._armed))

    def _on_imu_state(self, connected: bool, reason: str) -> None:
        if connected:
            self._stamper.clock.reset()
            self._on_event('INFO', f'IMU link up: {reason}')
        else:
            self._on_event('INFO' if self._closing else 'ERROR', f'IMU link down: {reason}')

    # --- I/O thread ------------------------------------------------------------------
    def _call(self, request: _Request, timeout_s: float) -> tuple[bool, str]:
        with self._cv:
            if request.kind in ('stop', 'off', 'disarm'):
                self._latest = None
            self._requests.append(request)
            self._cv.notify_all()
        if not request.done.wait(timeout_s):
            return False, f'{request.kind}: the I/O thread did not finish within {timeout_s} s'
        return request.ok, request.message

    def _run(self) -> None:
        while not self._stop_thread.is_set():
            request, command = self._next_job()
            if request is not None:
                self._run_request(request)
            elif command is not None:
                self._send_update(command)
            else:
                self._idle()

    def _next_job(self) -> tuple[_Request | None, SanitizedCommand | None]:
        with self._cv:
            self._cv.wait_for(lambda: self._requests or self._update_due()
                              or self._stop_thread.is_set(), timeout=0.01)
            if self._requests:
                return self._requests.popleft(), None
            if self._update_due():
                command, self._latest = self._latest, None
                return None, command
        return None, None

    def _update_due(self) -> bool:
        spacing = self.config.min_update_spacing * self.config.interval_s
        return (self._armed and self._latest is not None
                and self._clock() - self._last_update >= spacing)

    def _idle(self) -> None:
        self.check_command_timeout()
        now = self._clock()
        if (not self._init_missing_logged and not self.connected and self._init_overdue()):
            self._init_missing_logged = True
            self._on_event('ERROR', f'no Init from the RehaStim2 on {self.link.port} within '
                                    f'{self.config.init_timeout_s} s of opening the port: '
                                    'arming refused (is it on, in ScienceMode2, on this port?)')
        if self.connected and not self._armed and now - self._last_tx >= KEEPALIVE_S:
            self._send(sm2.Command.WATCHDOG)

    def _init_overdue(self) -> bool:
        opened = self._opened_at
        return opened is not None and self._clock() - opened > self.config.init_timeout_s

    def _run_request(self, request: _Request) -> None:
        try:
            if request.kind == 'arm':
                request.ok, request.message = self._do_arm()
            elif request.kind == 'disarm':
                self._armed = False
                request.ok, request.message = self._do_off('disarm')
            elif request.kind == 'stop':
                request.ok, request.message = self._do_off('stop')
            else:
                request.ok, request.message = self._do_off(f'off ({request.reason})')
        finally:
            request.done.set()

    def _do_arm(self) -> tuple[bool, str]:
        self.fault = 'NONE'
        self.missed_in_row = 0
        config = self.config.channel_list()
        ok, text = self._command(sm2.Command.INIT_CHANNEL_LIST_MODE,
                                 sm2.init_channel_list_data(config), 'InitChannelListMode')
        if ok:
            ok, text = self._command(sm2.Command.START_CHANNEL_LIST_MODE, self._setting_data(0),
                                     'StartChannelListMode at 0 mA')
        if not ok:
            self._do_off('arm failed')
            return False, f'arm: {text}'
        with self._cv:
            self._latest = None
        self._timeout.feed(self._clock())
        self._armed = True
        return True, (f'arm: ok (channel {config.channels[0]}, {config.main_interval_ms:g} ms, '
                      'channel list running at 0 mA until the first command)')

    def _do_off(self, what: str) -> tuple[bool, str]:
        """Send 0 mA and stop the channel list (both even if one fails)."""
        self.applied_pw_us = 0
        if not self.connected:
            return False, f'{what}: no connection to the RehaStim2 (it stops by its watchdog)'
        zero_ok, zero_text = self._command(sm2.Command.START_CHANNEL_LIST_MODE,
                                           self._setting_data(0), '0 mA')
        stop_ok, stop_text = self._command(sm2.Command.STOP_CHANNEL_LIST_MODE, b'',
                                           'StopChannelListMode')
        if stop_ok:
            return True, f'{what}: ok'
        return False, f'{what}: {stop_text}' + ('' if zero_ok else f'; {zero_text}')

    def _setting_data(self, pw_us: int) -> bytes:
        current = self.config.current_ma if pw_us > 0 else 0
        return sm2.start_channel_list_data([sm2.ChannelSetting(int(pw_us), current)])

    def _send_update(self, command: SanitizedCommand) -> None:
        if not self._armed:
            return
        self._last_update = self._clock()
        self.updates_sent += 1
        ok, text = self._command(sm2.Command.START_CHANNEL_LIST_MODE,
                                 self._setting_data(command.pw_us), 'update')
        if ok:
            self.applied_pw_us = (sm2.delivered_width_us(command.pw_us) if command.pw_us > 0
                                  else 0)
            self.missed_in_row = 0
            return
        if not self._armed:  # disarmed meanwhile (a device error, stop): its cause stands
            return
        if text.endswith(f'({sm2.Result.BUSY.name})'):
            self.updates_busy += 1
            return
        if 'no response' in text:
            self.updates_unanswered += 1
            self.missed_in_row += 1
            silent = self._clock() - self._last_response_s
            if silent < SILENT_DEVICE_S:
                if self.missed_in_row == 1:
                    self._on_event('WARN', f'pulse-width update: {text}; the next update '
                                           'follows')
                return
            self._device_fault('NO_RESPONSE', f'no response from the RehaStim2 for '
                                              f'{silent:.2f} s ({self.missed_in_row} updates '
                                              'in a row unanswered)')
            return
        self._device_fault('UPDATE_REFUSED', f'pulse-width update failed: {text}')

    def _send(self, command: int, data: bytes = b'') -> int | None:
        number = self._number
        self._number = (self._number + 1) % 256
        with self._cv:
            response = sm2.Command(command) + 1 if command != sm2.Command.WATCHDOG else None
            self._expect = (number, response) if response is not None else None
            self._response = None
        if not self.link.send_bytes(sm2.encode(number, command, data)):
            return None
        self._last_tx = self._clock()
        return number

    def _command(self, command: int, data: bytes, what: str) -> tuple[bool, str]:
        """Send one command and wait for its response (at most response_timeout_s)."""
        sent_at = self._clock()
        if self._send(command, data) is None:
            return False, f'{what}: write to {self.link.port} failed'
        with self._cv:
            got = self._cv.wait_for(lambda: self._response is not None,
                                    timeout=self.config.response_timeout_s)
            response, self._response, self._expect = self._response, None, None
        if not got or response is None:
            return False, (f'{what}: no response from the RehaStim2 within '
                           f'{self.config.response_timeout_s * 1000:.0f} ms')
        self._last_response_s = self._clock()
        self.response_ms.append((self._last_response_s - sent_at) * 1000.0)
        result = sm2.parse_result(response)
        if result == sm2.Result.OK:
            return True, f'{what}: ok'
        try:
            name = sm2.Result(result).name
        except ValueError:
            name = str(result)
        return False, f'{what}: refused by the RehaStim2 ({name})'
