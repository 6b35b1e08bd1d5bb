# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The device's view of a run: its JSON-lines event log, and its clock seen from the host.

The virtual device logs every delivered pulse, IMU sample (with the true angle),
received command and state change on its own clock (us) and flushes the log at
least every 50 ms, in device-time order. :class:`EventTail` reads what was appended
since it last looked (complete lines only), keeping the high-rate kinds (pulses,
samples, pulse-width commands) as columns, so that a 30-minute soak stays small.

Host events (a kill, a service call) are placed on the device clock with
:class:`DeviceClock`: a command logged at device time ``d``, sent at host time
``h0`` and answered at ``h1``, puts the offset device - host in ``[d - h1, d - h0]``
(both clocks are CLOCK_MONOTONIC).
"""

from collections.abc import Callable
import json
import math
from pathlib import Path

from harness.waiting import NotReady, wait_until
import numpy as np

PULSE_WIDTH_COMMANDS = ('SET_PULSE_WIDTH',)  # protocol v1's pulse-width command


class EventTail:
    """
    The device's event log, read incrementally; every event kept, by kind.

    ``normalise`` (a :class:`harness.devices.Device`'s) rewrites each entry first.
    """

    def __init__(self, path: Path, pw_commands: tuple[str, ...] = PULSE_WIDTH_COMMANDS,
                 normalise: Callable[[dict], dict] | None = None) -> None:
        self.path = path
        self.pw_commands = pw_commands
        self.normalise = normalise
        self._offset = 0
        self._rest = b''
        self.pulse_t: list[int] = []
        self.pulse_pw: list[float] = []
        self.pulse_armed: list[bool] = []
        self.sample_t: list[int] = []
        self.sample_deg: list[float] = []
        self.pw_command_t: list[int] = []
        self.pw_command_msg: list[str] = []
        self.pw_command_value: list[float] = []
        self._commands: list[dict] = []
        self._states: list[dict] = []
        self.other: dict[str, list[dict]] = {}

    def update(self) -> 'EventTail':
        """Read what was appended since the last call; return self."""
        try:
            with open(self.path, 'rb') as handle:
                handle.seek(self._offset)
                data = handle.read()
        except FileNotFoundError:
            return self
        self._offset += len(data)
        lines = (self._rest + data).split(b'\n')
        self._rest = lines.pop()
        for line in lines:
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(event, dict):
                self._add(event if self.normalise is None else self.normalise(event))
        return self

    def _add(self, event: dict) -> None:
        kind = event.get('kind', '')
        if kind == 'pulse':
            self.pulse_t.append(int(event['t_us']))
            self.pulse_pw.append(float(event.get('pw_us', 0.0)))
            self.pulse_armed.append(bool(event.get('armed', False)))
        elif kind == 'sample':
            self.sample_t.append(int(event['t_us']))
            self.sample_deg.append(float(event['true_angle_deg']))
        elif kind == 'command' and event.get('msg') in self.pw_commands:
            self.pw_command_t.append(int(event['t_us']))
            self.pw_command_msg.append(str(event['msg']))
            self.pw_command_value.append(float(event.get('value', 0.0)))
        elif kind == 'command':
            self._commands.append(event)
        elif kind == 'state':
            self._states.append(event)
        else:
            self.other.setdefault(str(kind), []).append(event)

    def pulses(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (t_us, pw_us) of every delivered pulse so far."""
        self.update()
        return (np.asarray(self.pulse_t, dtype=np.int64),
                np.asarray(self.pulse_pw, dtype=np.float64))

    def samples(self) -> tuple[np.ndarray, np.ndarray]:
        """Return (t_us, true angle deg) of every IMU sample so far."""
        self.update()
        return (np.asarray(self.sample_t, dtype=np.int64),
                np.asarray(self.sample_deg, dtype=np.float64))

    def pw_command_times_us(self) -> np.ndarray:
        """Return the receipt times (us) of every pulse-width command so far."""
        self.update()
        return np.asarray(self.pw_command_t, dtype=np.int64)

    def commands(self, msg: str) -> list[dict]:
        """Return the logged commands of one type (SET_PULSE_WIDTH, ARM, STOP, CONFIGURE)."""
        self.update()
        if msg in self.pw_commands:
            return [{'kind': 'command', 't_us': t, 'msg': m, 'value': v} for t, m, v
                    in zip(self.pw_command_t, self.pw_command_msg, self.pw_command_value)
                    if m == msg]
        return [e for e in self._commands if e.get('msg') == msg]

    def states(self) -> list[dict]:
        """Return the state changes so far."""
        self.update()
        return list(self._states)

    def armed(self) -> bool:
        """Return True if the newest state change armed the device."""
        states = self.states()
        return bool(states) and states[-1]['state'] == 'ARMED'

    def last_t_us(self) -> int:
        """Return the device time of the newest pulse (-1 if none yet)."""
        self.update()
        return self.pulse_t[-1] if self.pulse_t else -1

    def wait_past(self, t_us: int, timeout: float = 10.0) -> None:
        """Wait until the log holds a pulse at or after device time ``t_us``."""
        wait_until(lambda: self.last_t_us() >= t_us, timeout, f'device time {t_us} us')


class DeviceClock:
    """Bounds on the offset device clock - host monotonic clock (us), from command round trips."""

    def __init__(self) -> None:
        self.low = -math.inf
        self.high = math.inf

    def add(self, device_us: int, host_before_s: float, host_after_s: float) -> None:
        """Narrow the bounds with a command logged at ``device_us`` between two host times."""
        self.low = max(self.low, device_us - host_after_s * 1e6)
        self.high = min(self.high, device_us - host_before_s * 1e6)

    def earliest(self, host_s: float) -> int:
        """Return the earliest device time (us) a host event at ``host_s`` can have had."""
        if not math.isfinite(self.low):
            raise NotReady('the device clock was never calibrated')
        return int(math.floor(host_s * 1e6 + self.low))

    def latest(self, host_s: float) -> int:
        """Return the latest device time (us) a host event at ``host_s`` can have had."""
        if not math.isfinite(self.high):
            raise NotReady('the device clock was never calibrated')
        return int(math.ceil(host_s * 1e6 + self.high))

    @property
    def uncertainty_us(self) -> float:
        """Return the width of the offset interval (us)."""
        return self.high - self.low


def guard_zero_us(log: EventTail, since_us: int) -> int | None:
    """
    Return when the host first brought the output to 0 us after ``since_us`` (no fault).

    The first pulse above 0 us after ``since_us`` opens the window; the first 0 us
    pulse after it closes it, unless a state change in between carries a fault
    (a watchdog trip is another layer, not the host's guard). 0 us from the host
    side is a 0 us command while armed, or a disarm on request ('disarm', no fault).
    """
    t, pw = log.pulses()
    later = np.flatnonzero((t > since_us) & (pw > 0))
    if later.size == 0:
        return None
    zeros = np.flatnonzero(pw[later[0]:] == 0)
    if zeros.size == 0:
        return None
    zero = int(t[later[0] + zeros[0]])
    faults = [e for e in log.states() if since_us < e['t_us'] <= zero and e['fault'] != 'NONE']
    return None if faults else zero
