# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Host-side session with one stimulator over a :class:`SerialLink` (no rclpy).

It configures the device on every (re)connect and leaves it disarmed (retrying a
lost or refused CONFIGURE ACK, and refusing to arm until one came), turns
SAMPLE frames into SI readings stamped from the device clock
(:mod:`wrist_fes.link.device_clock`: jitter-free, never after their reception),
sanitises every pulse-width command, waits for ACKs, and drops the output
to 0 us and disarms when no fresh command comes for ``command_timeout_s``. It
refuses to arm unless a command came within ``command_timeout_s`` (a writer is
connected and commanding, 0 us while disarmed): a controller that DDS has not
matched yet would otherwise leave the armed device to its watchdog.
"""

from collections.abc import Callable
from dataclasses import dataclass
import threading
import time

from wrist_fes.errors import ConfigError
from wrist_fes.estimation.imu import ImuReading, ImuScale
from wrist_fes.link.backend import BackendDiagnostics, writer_problem
from wrist_fes.link.device_clock import DeviceClock
from wrist_fes.link.serial_link import SerialLink
from wrist_fes.protocol.command_guard import check_limit, CommandTimeout, sanitize_pulse_width
from wrist_fes.protocol.command_guard import SanitizedCommand
from wrist_fes.protocol.v1 import Ack, AckResult, Arm, Configure, Fault, Packet, Sample
from wrist_fes.protocol.v1 import SetPulseWidth, State, Status, Stop

CONFIGURE_ATTEMPTS = 3  # CONFIGURE tries per connect; after that, arming stays refused


@dataclass(frozen=True)
class StimConfig:
    """Stimulation settings sent with CONFIGURE on every connect."""

    amplitude_ma: float = 25.0
    frequency_hz: float = 50.0
    pw_limit_us: float = 350.0
    watchdog_ms: int = 100
    command_timeout_s: float = 0.1
    ack_timeout_s: float = 0.5

    def __post_init__(self) -> None:
        """Check every field against protocol v1's ranges (ConfigError names it)."""
        check_limit(self.pw_limit_us)
        if not 1.0 <= self.amplitude_ma <= 65.0:
            raise ConfigError(f'amplitude_ma={self.amplitude_ma!r} is out of range: 1 to 65 mA')
        if not 1.0 <= self.frequency_hz <= 100.0:
            raise ConfigError(f'frequency_hz={self.frequency_hz!r} is out of range: 1 to 100 Hz')
        if not 20 <= self.watchdog_ms <= 1000:
            raise ConfigError(f'watchdog_ms={self.watchdog_ms!r} is out of range: 20 to 1000 ms')
        if not 0.02 <= self.command_timeout_s <= 1.0:
            raise ConfigError(f'command_timeout_s={self.command_timeout_s!r} is out of range: '
                              '0.02 to 1.0 s')

    def configure_message(self) -> Configure:
        """Return the CONFIGURE message for these settings."""
        return Configure(amplitude_ua=int(round(self.amplitude_ma * 1000)),
                         frequency_hz=int(round(self.frequency_hz)),
                         pw_limit_us=int(self.pw_limit_us), watchdog_ms=int(self.watchdog_ms))


@dataclass(frozen=True)
class DeviceSettings:
    """What the device reports it runs with (its STATUS after the CONFIGURE ACK)."""

    amplitude_ma: float
    frequency_hz: int
    pw_limit_us: int
    watchdog_ms: int

    @classmethod
    def from_status(cls, status: Status) -> 'DeviceSettings':
        """Return the settings a STATUS reports (amplitude from uA to mA)."""
        return cls(amplitude_ma=status.amplitude_ua / 1000.0, frequency_hz=status.frequency_hz,
                   pw_limit_us=status.pw_limit_us, watchdog_ms=status.watchdog_ms)

    @classmethod
    def from_configure(cls, message: Configure) -> 'DeviceSettings':
        """Return the settings a CONFIGURE message asks for."""
        return cls(amplitude_ma=message.amplitude_ua / 1000.0,
                   frequency_hz=message.frequency_hz, pw_limit_us=message.pw_limit_us,
                   watchdog_ms=message.watchdog_ms)

    def text(self) -> str:
        """Describe the settings with their units."""
        return (f'{self.amplitude_ma:g} mA, {self.frequency_hz} Hz, pulse-width limit '
                f'{self.pw_limit_us} us, watchdog {self.watchdog_ms} ms')


@dataclass(frozen=True)
class StampedSample:
    """One IMU sample in SI with its host stamp (s) and the delivered pulse width (us)."""

    reading: ImuReading
    device_t_us: int
    pw_us: int
    armed: bool


class SampleStamper:
    """Turn SAMPLE frames into SI readings stamped from the device clock."""

    def __init__(self, wall_clock: Callable[[], float] = time.time) -> None:
        self._wall = wall_clock
        self.clock = DeviceClock()

    def reading(self, sample: Sample, status: Status | None) -> tuple[ImuReading, int]:
        """Return (reading in SI with its host stamp, unwrapped device time us)."""
        scale = (ImuScale(status.accel_fs_g, status.gyro_fs_dps) if status is not None
                 else ImuScale())
        dev_us, stamp = self.clock.stamp(sample.t_us, self._wall())
        reading = ImuReading(t_s=stamp, accel=scale.accel_to_si((sample.ax, sample.ay, sample.az)),
                             gyro=scale.gyro_to_si((sample.gx, sample.gy, sample.gz)))
        return reading, dev_us


def fault_name(fault: int) -> str:
    """Return the name of a protocol v1 fault code (or the number)."""
    return Fault(fault).name if fault in Fault._value2member_map_ else str(fault)


class Stimulator:
    """
    One stimulator session.

    :param link_factory: builds the SerialLink given (on_packet, on_state).
    :param config: stimulation settings.
    :param on_sample: called (reader thread) with each StampedSample.
    :param on_event: called with (level 'INFO'|'WARN'|'ERROR', text) for the log.
    :param clock: monotonic clock (s) for timeouts.
    :param wall_clock: host clock (s) used to anchor stamps.
    """

    def __init__(self, link_factory: Callable[..., SerialLink], config: StimConfig,
                 on_sample: Callable[[StampedSample], None],
                 on_event: Callable[[str, str], None],
                 clock: Callable[[], float] = time.monotonic,
                 wall_clock: Callable[[], float] = time.time) -> None:
        self.config = config
        self._on_sample = on_sample
        self._on_event = on_event
        self._clock = clock
        self._wall = wall_clock
        self._timeout = CommandTimeout(config.command_timeout_s)
        self._last_command_s: float | None = None  # newest command (s), kept over disarms
        self._safe_off_s: float | None = None  # when safe_off last sent 0 us + disarm
        self._device_clock = DeviceClock()
        self._acks: dict = {}  # acked seq -> (result, receive time s)
        self._ack_cv = threading.Condition()
        self.status: Status | None = None
        self._statuses = 0  # STATUS frames received
        self._statuses_at_ack = 0  # ... when the last ACK came (the device sends ACK, STATUS)
        self.acknowledged: DeviceSettings | None = None  # since the last CONFIGURE ACK
        self.device_state = State.DISARMED
        self.samples = 0
        self.configured = False  # CONFIGURE acknowledged since the last connect
        self._closing = False
        self.link = link_factory(self._handle_packet, self._handle_link_state)

    @property
    def armed(self) -> bool:
        """Return True if the device last reported ARMED."""
        return self.device_state == State.ARMED

    @property
    def port(self) -> str:
        """Return the stimulator's port."""
        return self.link.port

    def describe(self) -> str:
        """Return the start-up log line."""
        c = self.config
        return (f'protocol v1 on {self.link.port}: from the subject file {c.amplitude_ma:g} mA, '
                f'{c.frequency_hz:g} Hz, limit {c.pw_limit_us:g} us; watchdog '
                f'{c.watchdog_ms} ms, command timeout {c.command_timeout_s} s')

    def diagnostics(self) -> BackendDiagnostics:
        """Return the link status: ERROR while down or faulted, WARN on bad/lost frames."""
        stats = self.link.stats()
        status = self.status
        fault = fault_name(status.fault) if status else 'unknown'
        level = 'OK'
        if not stats.connected or fault != 'NONE':
            level = 'ERROR'
        elif stats.decoder.bad or stats.decoder.lost:
            level = 'WARN'
        ack = self.acknowledged
        settings = ({'configured': False} if ack is None else {
            'configured': True, 'device_amplitude_ma': f'{ack.amplitude_ma:g}',
            'device_frequency_hz': ack.frequency_hz, 'device_pw_limit_us': ack.pw_limit_us,
            'device_watchdog_ms': ack.watchdog_ms})
        values = {
            'link': 'up' if stats.connected else 'down', 'port': self.link.port,
            'state': State(self.device_state).name, 'fault': fault,
            'frames_ok': stats.decoder.ok, 'frames_bad': stats.decoder.bad,
            'frames_lost': stats.decoder.lost, 'tx_frames': stats.tx_frames,
            'tx_errors': stats.tx_errors, 'connects': stats.connects,
            'disconnects': stats.disconnects, 'pw_limit_us': self.config.pw_limit_us,
            **settings, 'last_error': stats.last_error,
        }
        message = 'link up' if stats.connected else f'link down: {stats.last_error}'
        return BackendDiagnostics(level, message, values)

    def start(self) -> None:
        """Open the link (in the background)."""
        self.link.start()

    def close(self) -> None:
        """Send 0 us and disarm, then close the link."""
        self.safe_off('bridge shutting down')
        self._closing = True
        self.link.stop()

    def set_pulse_width(self, value: float) -> SanitizedCommand:
        """Sanitise and forward one fresh pulse-width command (us)."""
        command = sanitize_pulse_width(value, self.config.pw_limit_us)
        if command.warning:
            self._on_event('WARN', command.warning)
        now = self._clock()
        self._timeout.feed(now)
        self._last_command_s = now
        self.link.send(SetPulseWidth(command.pw_us))
        return command

    def command_age(self) -> float | None:
        """Return seconds since the newest pulse-width command, or None if none came yet."""
        return None if self._last_command_s is None else self._clock() - self._last_command_s

    def _writer_problem(self) -> str:
        """Return why arming now would trip the watchdog (no live writer), or ''."""
        return writer_problem(self.command_age(), self.config.command_timeout_s)

    def arm(self, on: bool) -> tuple[bool, str]:
        """
        Arm or disarm; wait for the ACK. Returns (ok, message).

        Arming is refused (``backend.NO_WRITER``) unless a pulse-width command arrived within
        ``command_timeout_s``; disarming is always allowed.
        """
        if not self.link.connected:
            return False, f'link to {self.link.port} is down: cannot {"arm" if on else "disarm"}'
        if on and not self.configured:
            return False, ('arm refused: the device has not acknowledged CONFIGURE since the '
                           'link came up (its limits and watchdog are unknown); wait for '
                           '"configure: ok" or reconnect the device')
        problem = self._writer_problem() if on else ''
        if problem:
            return False, problem
        if on:
            self._timeout.feed(self._clock())
            self._safe_off_s = None
        else:
            self.link.send(SetPulseWidth(0))
            self._timeout.clear()
        return self._command_with_ack(Arm(on), 'arm' if on else 'disarm')

    def stop(self) -> tuple[bool, str]:
        """Emergency stop: the device outputs 0, disarms and latches ESTOP."""
        self._timeout.clear()
        return self._command_with_ack(Stop(), 'stop')

    def safe_off(self, reason: str) -> None:
        """Send 0 us then disarm, without waiting (any doubt ends here)."""
        self.link.send(SetPulseWidth(0))
        self.link.send(Arm(False))
        self._timeout.clear()
        self._safe_off_s = self._clock()
        self._on_event('WARN', f'stimulation off: {reason}')

    def check_command_timeout(self) -> str | None:
        """If armed and no fresh command came for the timeout, go safe; return why."""
        if not self.armed:
            return None
        now = self._clock()
        if self._safe_off_s is not None and now - self._safe_off_s < self.config.ack_timeout_s:
            return None  # 0 us and disarm are on their way: the first reason stays the reason
        if not self._timeout.expired(now):
            return None
        age = self._timeout.age(now)
        reason = (f'no pulse-width command for {age:.3f} s (timeout '
                  f'{self.config.command_timeout_s:.3f} s)' if age is not None
                  else 'armed without any pulse-width command')
        self.safe_off(reason)
        return reason

    def _command_with_ack(self, message, what: str) -> tuple[bool, str]:
        sent_at = self._clock()
        seq = self.link.send(message)
        if seq is None:
            return False, f'{what}: write to {self.link.port} failed'
        with self._ack_cv:
            got = self._ack_cv.wait_for(
                lambda: self._acks.get(seq, (None, -1.0))[1] >= sent_at,
                timeout=self.config.ack_timeout_s)
            result = self._acks.pop(seq, (None, 0.0))[0] if got else None
        if result is None:
            return False, f'{what}: no ACK from the device within {self.config.ack_timeout_s} s'
        if result == AckResult.OK:
            return True, f'{what}: ok'
        name = AckResult(result).name if result in (0, 1, 2) else str(result)
        return False, f'{what}: refused by the device ({name})'

    def _handle_packet(self, packet: Packet) -> None:
        message = packet.message
        if isinstance(message, Sample):
            self._handle_sample(message)
        elif isinstance(message, Status):
            self._handle_status(message)
        elif isinstance(message, Ack):
            with self._ack_cv:
                self._acks[message.acked_seq] = (message.result, self._clock())
                self._statuses_at_ack = self._statuses
                self._ack_cv.notify_all()

    def _handle_sample(self, sample: Sample) -> None:
        status = self.status
        scale = (ImuScale(status.accel_fs_g, status.gyro_fs_dps) if status is not None
                 else ImuScale())
        dev_us, stamp = self._device_clock.stamp(sample.t_us, self._wall())
        reading = ImuReading(t_s=stamp, accel=scale.accel_to_si((sample.ax, sample.ay, sample.az)),
                             gyro=scale.gyro_to_si((sample.gx, sample.gy, sample.gz)))
        self.device_state = State(sample.state) if sample.state in (0, 1) else State.DISARMED
        self.samples += 1
        self._on_sample(StampedSample(reading=reading, device_t_us=dev_us, pw_us=sample.pw_us,
                                      armed=sample.state == State.ARMED))

    def _handle_status(self, status: Status) -> None:
        previous = self.status
        with self._ack_cv:
            self.status = status
            self._statuses += 1
            self._ack_cv.notify_all()
        self.device_state = State(status.state) if status.state in (0, 1) else State.DISARMED
        if previous is None or previous.fault != status.fault:
            if status.fault != Fault.NONE:
                name = Fault(status.fault).name if status.fault in Fault._value2member_map_ \
                    else str(status.fault)
                self._on_event('ERROR', f'device fault {name}: output is 0 and disarmed')
        if status.protocol_version != 1 and (previous is None or
                                             previous.protocol_version != status.protocol_version):
            self._on_event('ERROR', f'device speaks protocol v{status.protocol_version}, '
                                    'this host speaks v1')

    def _handle_link_state(self, connected: bool, reason: str) -> None:
        self.configured = False
        self.acknowledged = None
        if connected:
            self._device_clock.reset()
            self._on_event('INFO', f'link up: {reason}; configuring, staying disarmed')
            threading.Thread(target=self.configure, daemon=True).start()
        else:
            self.device_state = State.DISARMED
            self._timeout.clear()
            self._on_event('INFO' if self._closing else 'ERROR', f'link down: {reason}')

    def _check_reported(self, sent: DeviceSettings) -> tuple[bool, str]:
        """
        Wait for the STATUS that follows the CONFIGURE ACK; compare it with what was sent.

        :returns: (True, 'configure: ok; the device acknowledged ...') if the device
            reports exactly the settings sent, else (False, why).
        """
        with self._ack_cv:
            baseline = self._statuses_at_ack
            got = self._ack_cv.wait_for(lambda: self._statuses > baseline,
                                        timeout=self.config.ack_timeout_s)
            status = self.status
        if not got or status is None:
            return False, (f'configure: acknowledged, but no STATUS within '
                           f'{self.config.ack_timeout_s} s to confirm the settings')
        reported = DeviceSettings.from_status(status)
        if reported != sent:
            return False, (f'configure: the device reports {reported.text()}, not the '
                           f'{sent.text()} sent: arming stays refused')
        self.acknowledged = reported
        return True, f'configure: ok; the device acknowledged {reported.text()}'

    def configure(self, attempts: int = CONFIGURE_ATTEMPTS) -> bool:
        """
        Send 0 us, disarm, then CONFIGURE; retry on a lost or refused ACK; log the outcome.

        Blocks on the ACKs (at most ``attempts`` x 2 x ack_timeout_s). Until one
        CONFIGURE is acknowledged, :meth:`arm` refuses to arm.

        :returns: True once the device acknowledged CONFIGURE.
        """
        for attempt in range(1, attempts + 1):
            if not self.link.connected:
                self._on_event('WARN', 'configure: link down, not configured')
                return False
            self.link.send(SetPulseWidth(0))
            ok, text = self._command_with_ack(Arm(False), 'disarm after connect')
            if not ok:
                self._on_event('WARN', text)
            message = self.config.configure_message()
            ok, text = self._command_with_ack(message, 'configure')
            if ok:
                ok, text = self._check_reported(DeviceSettings.from_configure(message))
            if ok:
                self.configured = True
                self._on_event('INFO', text)
                return True
            self._on_event('WARN', f'{text} (attempt {attempt} of {attempts})')
        self._on_event('ERROR', f'configure failed {attempts} times: arming is refused until '
                                'the link reconnects')
        return False
