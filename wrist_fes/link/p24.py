# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The P24 backend: ScienceMode4 mid level through science-mode-4, plus a separate IMU link.

science-mode-4 (PyPI, MIT, Python 3.11+) is an optional dependency
(``pip install science-mode-4``); without it ``device:=p24`` fails at start with a
message that says so, and the other backends are unaffected. Its calls are
asyncio coroutines that must not run in parallel; the backend runs its event loop
in its own I/O thread, which owns every command and always sends the newest
pulse-width command, never an old one again.

Safety rules (docs/safety.md, docs/p24.md):

* "0 us" is sent as current 0 mA: the P24 makes any point under 10 us 10 us long,
  0 included. Disarm, stop and every fault send Ml_stop (stimulation ends, high
  voltage off); if Ml_stop is not acknowledged, 0 mA follows.
* The P24 has no emergency stop of its own and stops by itself only after 2 s
  without Ml_update or Ml_get_current_data. So the backend's keep-alive
  (Ml_get_current_data every ``status_period_s`` while armed) is sent only while
  commands are fresh: the command timeout (the bridge's 0.1 s, checked by the bridge
  and in the I/O loop every 10 ms) sends Ml_stop first. While disarmed the link is
  watched with Get_stim_status.
* Ml_get_current_data reports each channel's error state (electrode error, pulse
  timeout, pulse low current); an error, the wrist channel found not stimulating,
  a refused command, no response for 0.5 s or a link error: ERROR, Ml_stop,
  disarmed, a log line; nothing re-arms except an explicit ``arm(True)``.
* Arming is refused without a live writer (``NO_WRITER``), as for every backend.
"""

import asyncio
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
import logging
import sys
import threading
import time
from typing import Any

import serial

from wrist_fes.errors import ConfigError, LinkError
from wrist_fes.link.backend import BackendDiagnostics, BackendSettings, EventCallback
from wrist_fes.link.backend import SampleCallback, writer_problem
from wrist_fes.link.serial_link import SerialLink
from wrist_fes.link.stimulator import SampleStamper, StampedSample
from wrist_fes.protocol import sciencemode4 as sm4
from wrist_fes.protocol.command_guard import check_limit, CommandTimeout, sanitize_pulse_width
from wrist_fes.protocol.command_guard import SanitizedCommand
from wrist_fes.protocol.v1 import Packet as V1Packet, Sample, Status

LIBRARY = 'science-mode-4'
BAUD = 3_000_000  # IFU table 1 (8 data bits, no parity, 2 stop bits, RTS/CTS)
INSTALL = 'pip install science-mode-4'
KEEPALIVE_S = 0.5  # Get_stim_status while disarmed: is the device still there?
SILENT_DEVICE_S = 0.5  # armed and no response at all for this long: the link is a fault
RECONNECT_S = 0.5
CONNECT_TIMEOUT_S = 2.0  # science-mode-4's initialize: status (and Ml_stop), id, version
ARM_TIMEOUT_S = 1.0  # Ml_init takes 80 ms on the device
STOP_TIMEOUT_S = 0.3  # Ml_stop takes 40 ms on the device
LinkFactory = Callable[..., SerialLink]


def load_library() -> Any:
    """
    Return the science_mode_4 module.

    :raises ConfigError: if it cannot be imported, naming the package and how to get it.
    """
    version = '.'.join(str(v) for v in sys.version_info[:3])
    if sys.version_info < (3, 11):
        raise ConfigError(f'device:=p24 needs the {LIBRARY} package, which needs Python 3.11 or '
                          f'newer; this is Python {version} (ROS 2 Humble ships 3.10): use '
                          'Jazzy or Kilted, or another backend')
    try:
        import science_mode_4
    except ImportError as err:
        raise ConfigError(f'device:=p24 needs the {LIBRARY} package (ScienceMode4 for the '
                          f'P24), which is not installed: {INSTALL} (or pip install '
                          f'"wrist_fes[p24]"); the other devices do not need it ({err})') \
            from None
    logging.getLogger('science_mode_4').setLevel(logging.ERROR)  # it logs every update
    return science_mode_4


@dataclass(frozen=True)
class P24Config:
    """
    P24 settings.

    :param channel: stimulation channel on the wrist flexors (1 to 8).
    :param current_ma: pulse current (mA, 0.5 mA steps, 1 to 130); the subject's amplitude.
    :param frequency_hz: stimulation rate (Hz); 1000/f must be whole ms (science-mode-4
        takes the period in whole ms), 1 to 16383 ms: 50 Hz = 20 ms.
    :param pw_limit_us: pulse-width limit (us, above 0 up to 350); each of the two
        phases of the biphasic pulse lasts the commanded width.
    :param command_timeout_s: the bridge's command timeout (s, 0.02 to 1.0).
    :param response_timeout_s: a response later than this is missed.
    :param status_period_s: Ml_get_current_data (errors, keep-alive) this often while
        armed (s, 0.02 to 1.5; well within the device's 2 s timeout).
    :param min_update_spacing: least time between two updates, as a fraction of the period.
    """

    channel: int = 1
    current_ma: float = 25.0
    frequency_hz: float = 50.0
    pw_limit_us: float = 350.0
    command_timeout_s: float = 0.1
    response_timeout_s: float = 0.1
    status_period_s: float = 0.1
    min_update_spacing: float = 0.75

    def __post_init__(self) -> None:
        """Check every field (ConfigError names it and the range)."""
        check_limit(self.pw_limit_us)
        if not (isinstance(self.channel, int) and 1 <= self.channel <= sm4.CHANNELS):
            raise ConfigError(f'channel={self.channel!r} is out of range: allowed 1 to 8')
        steps = self.current_ma * 2.0
        if not 1.0 <= self.current_ma <= sm4.CURRENT_MAX_MA or abs(steps - round(steps)) > 1e-9:
            raise ConfigError(f'current_ma={self.current_ma!r} is out of range: allowed 1 to '
                              '130 mA in 0.5 mA steps')
        if not 0.02 <= self.command_timeout_s <= 1.0:
            raise ConfigError(f'command_timeout_s={self.command_timeout_s!r} is out of range: '
                              '0.02 to 1.0 s')
        if not 0.02 <= self.status_period_s <= 1.5:
            raise ConfigError(f'status_period_s={self.status_period_s!r} is out of range: '
                              '0.02 to 1.5 s (the P24 stops after 2 s without keep-alive)')
        if not 0.0 <= self.min_update_spacing <= 1.0:
            raise ConfigError(f'min_update_spacing={self.min_update_spacing!r} is out of range: '
                              '0 to 1')
        self.period_ms  # checks the rate

    @property
    def period_ms(self) -> int:
        """Return the stimulation period (whole ms)."""
        if not self.frequency_hz > 0:
            raise ConfigError(f'frequency_hz={self.frequency_hz!r} is out of range: allowed '
                              'a period of whole ms, 1 to 16383 ms (e.g. 50 Hz = 20 ms)')
        period = 1000.0 / self.frequency_hz
        if abs(period - round(period)) > 1e-6 or not 1 <= round(period) <= sm4.PERIOD_MAX_MS:
            raise ConfigError(f'frequency_hz={self.frequency_hz!r} gives a period of '
                              f'{period:g} ms: allowed whole ms from 1 to 16383 (science-mode-4 '
                              'takes whole ms; 50 Hz = 20 ms, 40 Hz = 25 ms)')
        return int(round(period))

    @property
    def interval_s(self) -> float:
        """Return the stimulation period (s)."""
        return self.period_ms / 1000.0


def p24_from_settings(settings: BackendSettings, on_sample: SampleCallback,
                      on_event: EventCallback) -> 'P24Stimulator':
    """
    Build the P24 backend from the bridge's parameters.

    :raises ConfigError: without science-mode-4, or for a setting out of range.
    """
    library = load_library()
    config = P24Config(channel=settings.channel, current_ma=settings.amplitude_ma,
                       frequency_hz=settings.frequency_hz, pw_limit_us=settings.pw_limit_us,
                       command_timeout_s=settings.command_timeout_s)
    imu_port, imu_baud = settings.imu_port, settings.imu_baud

    def imu_link(on_packet, on_state) -> SerialLink:
        return SerialLink(imu_port, imu_baud, on_packet, on_state)
    return P24Stimulator(settings.port, config, on_sample, on_event, library,
                         imu_link_factory=imu_link if imu_port else None)


class SerialConnection:
    """
    science-mode-4's Connection on our own serial port, opened exclusively.

    The P24 is a USB CDC device (a virtual COM port); the port is set up as the IFU's
    table 1 and Hasomed's C library do: 3 000 000 baud, 8 data bits, no parity,
    2 stop bits, RTS/CTS. Unlike the library's SerialPortConnection, a read or write
    error raises :class:`LinkError` instead of reopening the port and writing the
    last packet again (which could be an old stimulation command).
    """

    def __init__(self, port: str) -> None:
        self.port = port
        self._ser: serial.SerialBase | None = None
        self.tx_bytes = 0
        self.rx_bytes = 0

    def open_port(self) -> None:
        """Open the port; raise LinkError naming it and the cause."""
        options = {'baudrate': BAUD, 'bytesize': serial.EIGHTBITS, 'parity': serial.PARITY_NONE,
                   'stopbits': serial.STOPBITS_TWO, 'rtscts': True, 'timeout': 0}
        try:
            if '://' in self.port:
                self._ser = serial.serial_for_url(self.port, **options)
            else:
                self._ser = serial.Serial(self.port, exclusive=True, **options)
        except (serial.SerialException, OSError, ValueError, termios_error()) as err:
            raise LinkError(f'cannot open serial port {self.port!r}: {err}') from err

    def close(self) -> None:
        """Close the port (no error if already closed)."""
        ser, self._ser = self._ser, None
        if ser is not None:
            try:
                ser.close()
            except (serial.SerialException, OSError):
                pass

    def is_open(self) -> bool:
        """Return True while the port is open."""
        return self._ser is not None

    def _port(self) -> serial.SerialBase:
        if self._ser is None:
            raise LinkError(f'{self.port}: the port is closed')
        return self._ser

    def write(self, data: bytes) -> None:
        """Write one packet; raise LinkError on failure."""
        try:
            self._port().write(data)
        except (serial.SerialException, OSError) as err:
            raise LinkError(f'{self.port}: write failed: {err}') from err
        self.tx_bytes += len(data)

    def read(self) -> bytes:
        """Return whatever has arrived (b'' if nothing); raise LinkError on failure."""
        port = self._port()
        try:
            data = port.read(port.in_waiting) if port.in_waiting else b''
        except (serial.SerialException, OSError) as err:
            raise LinkError(f'{self.port}: read failed: {err}') from err
        self.rx_bytes += len(data)
        return data

    def clear_buffer(self) -> None:
        """Drop unread input (science-mode-4 does this before each command)."""
        try:
            self._port().reset_input_buffer()
        except (serial.SerialException, OSError, termios_error()) as err:
            raise LinkError(f'{self.port}: cannot clear the input: {err}') from err


def termios_error() -> type[Exception]:
    """Return termios.error (a pty that vanished raises it from tcflush)."""
    import termios
    return termios.error


@dataclass
class _Request:
    """A command the I/O thread runs for a caller waiting on ``done``."""

    kind: str  # 'arm', 'disarm', 'stop', 'off'
    reason: str = ''
    ok: bool = False
    message: str = ''

    def __post_init__(self) -> None:
        self.done = threading.Event()


class _DeviceFault(Exception):
    """The device reported or showed a fault: disarm, named ``name``."""

    def __init__(self, name: str, text: str) -> None:
        super().__init__(text)
        self.name = name


class P24Stimulator:
    """
    One P24 session (ScienceMode4 mid level) with the IMU on its own protocol v1 link.

    :param port: the P24's serial port (USB CDC, e.g. /dev/ttyACM0) or a pty link.
    :param config: the settings.
    :param on_sample: called with each StampedSample of the IMU link.
    :param on_event: called with (level, text) for the log.
    :param library: the science_mode_4 module (:func:`load_library`).
    :param imu_link_factory: builds the IMU's SerialLink; None = no IMU here.
    :param clock: monotonic clock (s).
    :param wall_clock: host clock (s) that anchors IMU stamps.
    """

    def __init__(self, port: str, config: P24Config, on_sample: SampleCallback,
                 on_event: EventCallback, library: Any,
                 imu_link_factory: LinkFactory | None = None,
                 clock: Callable[[], float] = time.monotonic,
                 wall_clock: Callable[[], float] = time.time) -> None:
        self.config = config
        self._port = port
        self._sm = library
        self._on_sample = on_sample
        self._on_event = on_event
        self._clock = clock
        self._timeout = CommandTimeout(config.command_timeout_s)
        self._last_command_s: float | None = None
        self._stamper = SampleStamper(wall_clock)
        self._lock = threading.Lock()
        self._requests: deque[_Request] = deque()
        self._latest: SanitizedCommand | None = None
        self._loop: asyncio.AbstractEventLoop | None = None
        self._wake: asyncio.Event | None = None
        self._stop_thread = threading.Event()
        self._thread: threading.Thread | None = None
        self._armed = False
        self._maybe_running = False  # Ml_init sent and no Ml_stop acknowledged since
        self.connected = False  # the device answered science-mode-4's initialize
        self._closing = False
        self.fault = 'NONE'
        self.device_id = ''
        self.firmware = ''
        self.last_error = ''
        self.connects = 0
        self.disconnects = 0
        self._last_tx = -1e9
        self._last_update = -1e9
        self._last_status = -1e9
        self._last_response_s = -1e9
        self.applied_pw_us = 0  # the width acknowledged with current > 0 (0 = none)
        self.imu_status: Status | None = None
        self.samples = 0
        self.updates_sent = 0
        self.updates_unanswered = 0
        self.status_polls = 0
        self.missed_in_row = 0
        self.response_ms: deque[float] = deque(maxlen=500)
        self.imu_link = (imu_link_factory(self._on_imu_packet, self._on_imu_state)
                         if imu_link_factory is not None else None)

    # --- interface --------------------------------------------------------------
    @property
    def armed(self) -> bool:
        """Return True while the mid level stimulates on our request."""
        return self._armed

    @property
    def port(self) -> str:
        """Return the stimulator's port."""
        return self._port

    def describe(self) -> str:
        """Return the start-up log line."""
        c = self.config
        imu = self.imu_link.port if self.imu_link is not None else 'none (sensor_msgs/Imu driver)'
        return (f'P24 (ScienceMode4 mid level through {LIBRARY}) on {self._port}, IMU {imu}: '
                f'channel {c.channel}, {c.current_ma:g} mA, {c.period_ms} ms period, limit '
                f'{c.pw_limit_us:g} us per phase, command timeout {c.command_timeout_s} s, '
                f'keep-alive every {c.status_period_s} s (device timeout '
                f'{sm4.ML_TIMEOUT_MS / 1000:g} s)')

    def start(self) -> None:
        """Start the I/O thread (it opens the port and connects) and the IMU link."""
        self._thread = threading.Thread(target=self._run_thread, name='p24-io', daemon=True)
        self._thread.start()
        if self.imu_link is not None:
            self.imu_link.start()

    def close(self) -> None:
        """Stop stimulation (Ml_stop) first, then close the links."""
        if self._thread is not None and self._thread.is_alive():
            self._on_event('WARN', 'stimulation off: bridge shutting down')
            self._call(_Request('off', 'bridge shutting down'), 0.5)
        self._closing = True
        self._stop_thread.set()
        self._poke()
        if self._thread is not None:
            self._thread.join(timeout=1.0)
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
            with self._lock:
                self._latest = command
            self._poke()
        return command

    def command_age(self) -> float | None:
        """Return seconds since the newest pulse-width command, or None if none came yet."""
        return None if self._last_command_s is None else self._clock() - self._last_command_s

    def arm(self, on: bool) -> tuple[bool, str]:
        """
        Arm with Ml_init and an Ml_update at 0 mA, or disarm with Ml_stop; wait for the device.

        Arming is refused (``backend.NO_WRITER``) unless a pulse-width command arrived
        within the command timeout; disarming is always allowed.
        """
        if on and not self.connected:
            return False, (f'arm refused: the P24 on {self._port} has not answered since the '
                           f'port opened ({self.last_error or "connecting"})')
        problem = writer_problem(self.command_age(), self.config.command_timeout_s) if on \
            else ''
        if problem:
            return False, problem
        return self._call(_Request('arm' if on else 'disarm'), ARM_TIMEOUT_S + 0.5)

    def stop(self) -> tuple[bool, str]:
        """Emergency stop: Ml_stop at once (the P24 has no stop of its own); latched."""
        self._armed = False
        self.fault = 'ESTOP'
        self._timeout.clear()
        return self._call(_Request('stop'), STOP_TIMEOUT_S + 0.7)

    def safe_off(self, reason: str) -> None:
        """Disarm now; the I/O thread sends Ml_stop (no waiting)."""
        self._armed = False
        self._timeout.clear()
        self._on_event('WARN', f'stimulation off: {reason}')
        with self._lock:
            self._latest = None
            self._requests.append(_Request('off', reason))
        self._poke()

    def check_command_timeout(self) -> str | None:
        """If armed and no fresh command came for the timeout, go safe; return why."""
        if not self._armed:
            return None
        now = self._clock()
        if not self._timeout.expired(now):
            return None
        age = self._timeout.age(now)
        reason = (f'no pulse-width command for {age:.3f} s (timeout '
                  f'{self.config.command_timeout_s:.3f} s)' if age is not None
                  else 'armed without any pulse-width command')
        self.safe_off(reason)
        return reason

    def diagnostics(self) -> BackendDiagnostics:
        """Return ERROR while not connected or after a device fault."""
        level, message = 'OK', 'link up'
        if not self.connected:
            level, message = 'ERROR', f'P24 not connected: {self.last_error or "connecting"}'
        elif self.fault not in ('NONE', 'ESTOP'):
            level, message = 'ERROR', f'device fault {self.fault}: disarmed until stim/arm'
        imu = self.imu_link.stats() if self.imu_link is not None else None
        values = {
            'device': 'p24', 'link': 'up' if self.connected else 'down', 'port': self._port,
            'state': 'ARMED' if self._armed else 'DISARMED', 'fault': self.fault,
            'device_id': self.device_id, 'firmware': self.firmware,
            'connects': self.connects, 'disconnects': self.disconnects,
            'updates_sent': self.updates_sent, 'updates_unanswered': self.updates_unanswered,
            'status_polls': self.status_polls,
            'response_ms_max': f'{max(self.response_ms):.1f}' if self.response_ms else '',
            'pw_limit_us': self.config.pw_limit_us, 'current_ma': self.config.current_ma,
            'period_ms': self.config.period_ms, 'channel': self.config.channel,
            'last_error': self.last_error,
            'imu_link': 'none' if imu is None else ('up' if imu.connected else 'down'),
            'imu_frames_bad': '' if imu is None else imu.decoder.bad,
        }
        if imu is not None and not imu.connected and level == 'OK':
            level, message = 'ERROR', f'IMU link down: {imu.last_error}'
        return BackendDiagnostics(level, message, values)

    # --- IMU --------------------------------------------------------------------------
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

    # --- caller <-> I/O thread ------------------------------------------------------
    def _poke(self) -> None:
        loop, wake = self._loop, self._wake
        if loop is not None and wake is not None:
            try:
                loop.call_soon_threadsafe(wake.set)
            except RuntimeError:  # the loop has closed
                pass

    def _call(self, request: _Request, timeout_s: float) -> tuple[bool, str]:
        with self._lock:
            if request.kind in ('stop', 'off', 'disarm'):
                self._latest = None
            self._requests.append(request)
        self._poke()
        if not request.done.wait(timeout_s):
            return False, f'{request.kind}: the I/O thread did not finish within {timeout_s} s'
        return request.ok, request.message

    def _run_thread(self) -> None:
        try:
            asyncio.run(self._main())
        except Exception as err:  # noqa: B902 - the I/O thread must never die silently
            self._armed = False
            self.connected = False
            self.fault = 'IO_THREAD'
            self._on_event('ERROR', f'the P24 I/O thread ended: {type(err).__name__}: {err}; '
                                    'the P24 stops by its 2 s timeout; restart the bridge')
            self._finish_requests('the I/O thread ended')

    async def _main(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._wake = asyncio.Event()
        while not self._stop_thread.is_set():
            connection = SerialConnection(self._port)
            try:
                device = await self._connect(connection)
            except Exception as err:  # noqa: B902 - any failure to connect is retried
                self._connect_failed(connection, err)
                await self._idle(RECONNECT_S)
                continue
            try:
                await self._serve(device)
            except (LinkError, OSError) as err:
                self._stop_directly(connection)
                self._link_lost(str(err))
            except Exception as err:  # noqa: B902 - a library failure must end stimulation
                stopped = self._stop_directly(connection)
                self._link_lost(f'{LIBRARY} failed ({type(err).__name__}: {err})'
                                + ("; Ml_stop sent by wrist_fes's own codec" if stopped else ''),
                                'LIBRARY_ERROR')
            finally:
                connection.close()
        self._finish_requests('the backend is closing')

    def _stop_directly(self, connection: SerialConnection) -> bool:
        """If the mid level may run, write Ml_stop with our own codec (no wait); True if sent."""
        if not self._maybe_running:
            return False
        try:
            connection.write(sm4.encode(0, sm4.Command.ML_STOP))
        except LinkError:
            return False
        return True

    async def _connect(self, connection: SerialConnection) -> Any:
        connection.open_port()
        device = self._sm.DeviceP24(connection)
        await asyncio.wait_for(device.initialize(), CONNECT_TIMEOUT_S)
        general = device.get_layer_general()
        self.device_id = str(general.device_id or '').strip('\x00 ')
        self.firmware = f'{general.firmware_version} (ScienceMode {general.science_mode_version})'
        self._maybe_running = False  # initialize() stops a mid level that still runs
        self.connected = True
        self.connects += 1
        self.last_error = ''
        self._last_tx = self._last_response_s = self._clock()
        self._on_event('INFO', f'P24 {self.device_id} connected on {self._port}: firmware '
                               f'{self.firmware}; no stimulation running; staying disarmed')
        return device

    def _connect_failed(self, connection: SerialConnection, err: BaseException) -> None:
        connection.close()
        text = str(err) or type(err).__name__
        if isinstance(err, asyncio.TimeoutError):
            text = (f'no answer to Get_stim_status/Get_device_id within {CONNECT_TIMEOUT_S} s '
                    '(is it a P24, switched on, on this port?)')
        if text != self.last_error:
            self._on_event('ERROR', f'P24 on {self._port}: {text}; arming refused, retrying '
                                    f'every {RECONNECT_S} s')
        self.last_error = text

    def _link_lost(self, text: str, fault: str = 'LINK_DOWN') -> None:
        was_armed = self._armed
        self.connected = False
        self.disconnects += 1
        self.last_error = text
        self._armed = False
        self.applied_pw_us = 0
        self._timeout.clear()
        if was_armed:
            self.fault = fault
        self._on_event('INFO' if self._closing else 'ERROR',
                       f'link down: {text}' + ('; the P24 stops by its 2 s timeout' if was_armed
                                               else ''))

    def _finish_requests(self, why: str) -> None:
        with self._lock:
            requests, self._requests = list(self._requests), deque()
        for request in requests:
            request.ok, request.message = False, f'{request.kind}: {why}'
            request.done.set()

    async def _idle(self, seconds: float) -> None:
        wake = self._wake
        assert wake is not None
        wake.clear()
        try:
            await asyncio.wait_for(wake.wait(), seconds)
        except asyncio.TimeoutError:
            pass
        if not self.connected:
            self._finish_requests(f'no connection to the P24 ({self.last_error})')

    # --- I/O loop ------------------------------------------------------------------------
    async def _serve(self, device: Any) -> None:
        ml = device.get_layer_mid_level()
        general = device.get_layer_general()
        while not self._stop_thread.is_set():
            self.check_command_timeout()
            with self._lock:
                request = self._requests.popleft() if self._requests else None
                command = None
                if request is None and self._update_due():
                    command, self._latest = self._latest, None
            now = self._clock()
            if request is not None:
                await self._run_request(request, ml)
            elif command is not None:
                await self._guarded(self._send_update(ml, command))
            elif self._armed and now - self._last_status >= self.config.status_period_s:
                await self._guarded(self._poll_status(ml))
            elif not self._armed and now - self._last_tx >= KEEPALIVE_S:
                await self._ping(general)
            else:
                await self._idle(0.01)

    def _update_due(self) -> bool:
        spacing = self.config.min_update_spacing * self.config.interval_s
        return (self._armed and self._latest is not None
                and self._clock() - self._last_update >= spacing)

    async def _call_device(self, coroutine: Any, timeout_s: float) -> Any:
        """Await one science-mode-4 call; count its response time."""
        sent = self._clock()
        self._last_tx = sent
        result = await asyncio.wait_for(coroutine, timeout_s)
        self._last_response_s = self._clock()
        self.response_ms.append((self._last_response_s - sent) * 1000.0)
        return result

    def _points(self, pw_us: int) -> list[Any]:
        current = self.config.current_ma if pw_us > 0 else 0.0
        point = self._sm.ChannelPoint
        return [point(int(pw_us), current), point(int(pw_us), -current)]

    def _channels(self, pw_us: int) -> list[Any]:
        config = self._sm.MidLevelChannelConfiguration(True, 0, self.config.period_ms,
                                                       self._points(pw_us))
        return [None] * (self.config.channel - 1) + [config]

    async def _guarded(self, coroutine: Any) -> None:
        """Run an update or a status poll; a device fault disarms with ERROR."""
        try:
            await coroutine
        except _DeviceFault as fault:
            if self._armed:
                self._device_fault(fault.name, str(fault))

    async def _send_update(self, ml: Any, command: SanitizedCommand) -> None:
        if not self._armed:
            return
        self._last_update = self._clock()
        self.updates_sent += 1
        try:
            await self._call_device(ml.update(self._channels(command.pw_us)),
                                    self.config.response_timeout_s)
        except asyncio.TimeoutError:
            self._missed('pulse-width update')
            return
        except self._sm.ProtocolError as err:
            raise _DeviceFault('UPDATE_REFUSED', f'pulse-width update refused: {err}') from None
        self.missed_in_row = 0
        self.applied_pw_us = sm4.delivered_time_us(command.pw_us) if command.pw_us > 0 else 0

    async def _poll_status(self, ml: Any) -> None:
        self._last_status = self._clock()
        self.status_polls += 1
        try:
            data = await self._call_device(ml.get_current_data(), self.config.response_timeout_s)
        except asyncio.TimeoutError:
            self._missed('Ml_get_current_data')
            return
        except self._sm.ProtocolError as err:
            raise _DeviceFault('DEVICE_ERROR', f'Ml_get_current_data reports {err}') from None
        self.missed_in_row = 0
        index = self.config.channel - 1
        error = data.channel_error[index]
        if error != self._sm.ResultAndError.NO_ERROR:
            raise _DeviceFault(error.name, f'the P24 reports {error.name} on channel '
                                           f'{self.config.channel}: it stopped stimulating')
        if not data.is_stimulation_active_per_channel[index]:
            raise _DeviceFault('NOT_STIMULATING', f'the P24 reports channel '
                                                  f'{self.config.channel} not stimulating '
                                                  '(its 2 s timeout, or a reset)')

    def _missed(self, what: str) -> None:
        self.updates_unanswered += 1
        self.missed_in_row += 1
        silent = self._clock() - self._last_response_s
        if silent < SILENT_DEVICE_S:
            if self.missed_in_row == 1:
                self._on_event('WARN', f'{what}: no response from the P24 within '
                                       f'{self.config.response_timeout_s * 1000:.0f} ms; the '
                                       'next command follows')
            return
        raise _DeviceFault('NO_RESPONSE', f'no response from the P24 for {silent:.2f} s '
                                          f'({self.missed_in_row} commands in a row unanswered)')

    def _device_fault(self, name: str, text: str) -> None:
        self._armed = False
        self.fault = name
        self.applied_pw_us = 0
        self._timeout.clear()
        self._on_event('ERROR', f'{text}; disarmed, re-arm only with stim/arm after fixing '
                                'the cause')
        with self._lock:
            self._latest = None
            self._requests.appendleft(_Request('off', name))

    async def _ping(self, general: Any) -> None:
        try:
            await self._call_device(general.get_stim_status(), self.config.response_timeout_s
                                    * 3)
        except (asyncio.TimeoutError, self._sm.ProtocolError) as err:
            raise LinkError(f'the P24 did not answer Get_stim_status ({err or "timeout"})') \
                from None

    async def _run_request(self, request: _Request, ml: Any) -> None:
        try:
            if request.kind == 'arm':
                request.ok, request.message = await self._do_arm(ml)
            elif request.kind == 'disarm':
                self._armed = False
                request.ok, request.message = await self._do_off(ml, 'disarm')
            elif request.kind == 'stop':
                request.ok, request.message = await self._do_off(ml, 'stop')
            else:
                request.ok, request.message = await self._do_off(ml, f'off ({request.reason})')
        finally:
            request.done.set()

    async def _do_arm(self, ml: Any) -> tuple[bool, str]:
        self.fault = 'NONE'
        self.missed_in_row = 0
        self._maybe_running = True
        try:
            await self._call_device(ml.init(True), ARM_TIMEOUT_S)
            await self._call_device(ml.update(self._channels(0)), self.config.response_timeout_s
                                    * 3)
        except (asyncio.TimeoutError, self._sm.ProtocolError) as err:
            await self._do_off(ml, 'arm failed')
            return False, f'arm: the P24 refused or did not answer ({err or "timeout"})'
        with self._lock:
            self._latest = None
        self._timeout.feed(self._clock())
        self._last_status = self._clock()
        self._armed = True
        return True, (f'arm: ok (channel {self.config.channel}, {self.config.period_ms} ms, '
                      'mid level running at 0 mA until the first command)')

    async def _do_off(self, ml: Any, what: str) -> tuple[bool, str]:
        """Send Ml_stop; if it is not acknowledged, send 0 mA (the P24 stops after 2 s)."""
        self.applied_pw_us = 0
        try:
            await self._call_device(ml.stop(), STOP_TIMEOUT_S)
            self._maybe_running = False
            return True, f'{what}: ok'
        except self._sm.ProtocolError as err:
            if 'NOT_INITIALIZED' in str(err):  # the mid level was not running: nothing to stop
                self._maybe_running = False
                return True, f'{what}: ok (the mid level was not initialised)'
            stop_text = f'Ml_stop: {err}'
        except asyncio.TimeoutError:
            stop_text = 'Ml_stop: no response'
        try:
            await self._call_device(ml.update(self._channels(0)), self.config.response_timeout_s)
        except (asyncio.TimeoutError, self._sm.ProtocolError) as err:
            return False, (f'{what}: {stop_text}; 0 mA: {err or "no response"} (the P24 stops '
                           'by its 2 s timeout)')
        return False, f'{what}: {stop_text}; 0 mA sent and acknowledged'
