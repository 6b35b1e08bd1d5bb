# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The host's last line before the wire: pulse-width sanitising and command timeout.

Every pulse-width command passes :func:`sanitize_pulse_width` before it is
encoded, so nothing that arrives on ``stim/pulse_width`` can exceed the limit
or the hard 350 us of protocol v1, and NaN, inf or negative values become 0.
"""

from dataclasses import dataclass
import math

from wrist_fes.errors import ConfigError
from wrist_fes.protocol.v1 import PW_HARD_LIMIT_US


@dataclass(frozen=True)
class SanitizedCommand:
    """A pulse width safe to send (us, integer) and why it differs from the request."""

    pw_us: int
    warning: str | None = None


def check_limit(limit_us: float) -> float:
    """
    Return ``limit_us`` if it is a valid pulse-width limit.

    :raises ConfigError: unless 0 < limit_us <= 350 us.
    """
    if not (isinstance(limit_us, (int, float)) and math.isfinite(limit_us)
            and 0 < limit_us <= PW_HARD_LIMIT_US):
        raise ConfigError(f'pulse-width limit {limit_us!r} us is out of range: '
                          f'allowed above 0 up to {PW_HARD_LIMIT_US} us')
    return float(limit_us)


def sanitize_pulse_width(value: float, limit_us: float) -> SanitizedCommand:
    """
    Turn a requested pulse width (us) into one that may go on the wire.

    NaN, inf and negative requests give 0 with a warning; requests above
    ``min(limit_us, 350)`` are clamped with a warning; the result is rounded
    to whole microseconds (the wire carries u16 us).
    """
    limit = min(float(limit_us), float(PW_HARD_LIMIT_US))
    try:
        request = float(value)
    except (TypeError, ValueError):
        return SanitizedCommand(0, f'pulse width {value!r} is not a number: sent 0 us')
    if not math.isfinite(request):
        return SanitizedCommand(0, f'pulse width {request!r} is not finite: sent 0 us')
    if request < 0.0:
        return SanitizedCommand(0, f'pulse width {request:g} us is negative: sent 0 us')
    if request > limit:
        return SanitizedCommand(int(math.floor(limit)),
                                f'pulse width {request:g} us is above the limit '
                                f'{limit:g} us: clamped')
    return SanitizedCommand(min(int(round(request)), int(math.floor(limit))))


class CommandTimeout:
    """
    Tell when no fresh command has arrived for ``timeout_s`` seconds.

    Time is injected: callers pass their clock's reading (s).
    """

    def __init__(self, timeout_s: float) -> None:
        if not (math.isfinite(timeout_s) and timeout_s > 0.0):
            raise ConfigError(f'command timeout {timeout_s!r} s must be a positive number')
        self.timeout_s = float(timeout_s)
        self._last: float | None = None

    def feed(self, now_s: float) -> None:
        """Record that a fresh command arrived at ``now_s``."""
        self._last = now_s

    def clear(self) -> None:
        """Forget the last command (after disarming)."""
        self._last = None

    def age(self, now_s: float) -> float | None:
        """Return seconds since the last command, or None if none since clear()."""
        return None if self._last is None else now_s - self._last

    def expired(self, now_s: float) -> bool:
        """Return True if a command was expected and none came for timeout_s."""
        age = self.age(now_s)
        return age is None or age > self.timeout_s
