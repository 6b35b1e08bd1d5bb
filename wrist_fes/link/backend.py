# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The stimulator backend interface: what ``stim_bridge`` needs of any stimulator.

Three implementations: :class:`~wrist_fes.link.stimulator.Stimulator` (protocol v1,
the custom STM32 board with its own IMU),
:class:`~wrist_fes.link.rehastim2.Rehastim2Stimulator` (Hasomed RehaStim2 over
ScienceMode2, with a separate IMU) and :class:`~wrist_fes.link.p24.P24Stimulator`
(Hasomed P24 over ScienceMode4 through the optional science-mode-4 package, with a
separate IMU). Every backend keeps the same safety contract
(docs/safety.md): it starts disarmed and never arms by itself, refuses to arm
without a live writer (:data:`NO_WRITER`: no pulse-width command within its command
timeout, so an armed device would be left to its watchdog), sanitises every
command, sends 0 us (no current) and disarms when no fresh command comes for
``command_timeout_s``, and its ``close()`` commands 0 us before anything else.
"""

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, Protocol

from wrist_fes.errors import ConfigError
from wrist_fes.protocol.command_guard import SanitizedCommand

DEVICES = ('protocol_v1', 'rehastim2', 'p24')
# the bridge's log line once a device answered
READY_PATTERN = r'configure: ok|InitAck sent|P24 \S* ?connected'
NO_WRITER = 'arm refused: no live writer'  # the refusal a caller may retry (discovery)
EventCallback = Callable[[str, str], None]
SampleCallback = Callable[[Any], None]


def writer_problem(age_s: float | None, limit_s: float, limit_text: str = '') -> str:
    """
    Return why arming now would leave the device to its watchdog (no live writer), or ''.

    :param age_s: seconds since the newest pulse-width command (None: none came yet).
    :param limit_s: the oldest command that still counts as a live writer (s).
    :param limit_text: how ``limit_s`` comes about, for the message (default: none).
    """
    if age_s is not None and age_s <= limit_s:
        return ''
    since = 'no pulse-width command has arrived yet' if age_s is None else \
        f'the newest pulse-width command is {age_s:.3f} s old'
    return (f'{NO_WRITER}: {since} (allowed {limit_s:g} s{limit_text}); start the controller '
            '(or the writer of stim/pulse_width) and wait until it is connected, then arm: '
            'armed without commands the device would stop at its watchdog')


@dataclass(frozen=True)
class BackendDiagnostics:
    """One diagnostic status of the link: level 'OK'|'WARN'|'ERROR', message, key values."""

    level: str
    message: str
    values: dict[str, Any] = field(default_factory=dict)


class StimulatorBackend(Protocol):
    """One stimulator session, as the bridge drives it."""

    @property
    def armed(self) -> bool:
        """Return True while the device may deliver current."""

    @property
    def port(self) -> str:
        """Return the stimulator's port."""

    def start(self) -> None:
        """Open the link(s) in the background; stay disarmed."""

    def close(self) -> None:
        """Command 0 us and disarm first, then close the link(s)."""

    def set_pulse_width(self, value: float) -> SanitizedCommand:
        """Sanitise and forward one fresh pulse-width command (us)."""

    def arm(self, on: bool) -> tuple[bool, str]:
        """Arm or disarm on request; return (ok, message); arming refused without a writer."""

    def stop(self) -> tuple[bool, str]:
        """Emergency stop: no current at once; latched until the next arm."""

    def safe_off(self, reason: str) -> None:
        """Send 0 us and disarm without waiting."""

    def check_command_timeout(self) -> str | None:
        """If armed and no fresh command came for the timeout, go safe; return why."""

    def diagnostics(self) -> BackendDiagnostics:
        """Return the link's diagnostic status."""

    def describe(self) -> str:
        """Return one line for the start-up log (port, limits, timeouts)."""


@dataclass(frozen=True)
class BackendSettings:
    """The bridge's parameters that choose and configure a backend."""

    device: str = 'protocol_v1'
    port: str = '/tmp/wrist_fes/ttyVFES0'
    baud: int = 921600
    imu_port: str = ''
    imu_baud: int = 921600
    channel: int = 1
    amplitude_ma: float = 25.0
    frequency_hz: float = 50.0
    pw_limit_us: float = 350.0
    watchdog_ms: int = 100
    command_timeout_s: float = 0.1

    def __post_init__(self) -> None:
        """Check the device name (the backends check their own values)."""
        if self.device not in DEVICES:
            raise ConfigError(f'device={self.device!r} is unknown: allowed '
                              + ', '.join(DEVICES))


def open_backend(settings: BackendSettings, on_sample: SampleCallback,
                 on_event: EventCallback) -> StimulatorBackend:
    """
    Build the backend ``settings.device`` names (its links are not opened yet).

    :raises ConfigError: for a setting out of the backend's range.
    """
    if settings.device == 'rehastim2':
        from wrist_fes.link.rehastim2 import rehastim2_from_settings
        return rehastim2_from_settings(settings, on_sample, on_event)
    if settings.device == 'p24':  # science-mode-4 is imported only here (optional)
        from wrist_fes.link.p24 import p24_from_settings
        return p24_from_settings(settings, on_sample, on_event)
    from wrist_fes.link.serial_link import SerialLink
    from wrist_fes.link.stimulator import StimConfig, Stimulator
    config = StimConfig(amplitude_ma=settings.amplitude_ma, frequency_hz=settings.frequency_hz,
                        pw_limit_us=settings.pw_limit_us, watchdog_ms=settings.watchdog_ms,
                        command_timeout_s=settings.command_timeout_s)
    port, baud = settings.port, settings.baud
    return Stimulator(lambda on_packet, on_state: SerialLink(port, baud, on_packet, on_state),
                      config, on_sample, on_event)
