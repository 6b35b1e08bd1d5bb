# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The device's sample clock mapped onto host time (pure: the host time is passed in).

Every SAMPLE carries the device time ``t_us`` (u32 microseconds, wrapping after
71.6 minutes). A sample reaches the host some transport delay after it was taken,
``receive = device + offset + delay`` with ``delay >= 0``. So the smallest
``receive - device`` seen is the best estimate of ``offset``: it converges to the
offset plus the smallest delay as soon as one sample comes through promptly, and
stamping ``device + that minimum`` can never put a stamp after its own reception.
(Anchoring on the first sample instead, as a buffered sample at port open is, shifts
every later stamp into the future by that sample's extra delay.)

The minimum is taken over a sliding window of device time (``window_s``), so a device
clock that runs slower than the host's (crystal drift) is followed within one window
instead of letting the stamps fall behind without bound. Stamps are strictly
increasing: a stamp that would not be later than the previous one is held 1 ns after
it (this happens only for samples decoded from one read, which share one reception
time; they then end at most 1 ns per sample after it).
"""

from collections import deque

WRAP_US = 1 << 32
WINDOW_S = 10.0  # s of device time over which the minimum offset is taken
STEP_S = 1e-9  # the least increase between two stamps


class DeviceClock:
    """Unwrap the u32 microsecond device clock and map it onto host time (s)."""

    def __init__(self, window_s: float = WINDOW_S) -> None:
        if not window_s > 0.0:
            raise ValueError(f'window_s={window_s!r} is out of range: allowed > 0 s')
        self.window_s = float(window_s)
        self._last_raw: int | None = None
        self._total_us = 0
        self._offsets: deque[tuple[float, float]] = deque()  # (device s, receive - device s)
        self._last_stamp = 0.0

    @property
    def offset_s(self) -> float | None:
        """Return the current estimate of host time minus device time (s), if any."""
        return self._offsets[0][1] if self._offsets else None

    def reset(self) -> None:
        """Start a new mapping (after a reconnect: the device clock may restart)."""
        self._last_raw = None
        self._offsets.clear()

    def stamp(self, t_us: int, host_now_s: float) -> tuple[int, float]:
        """
        Return (unwrapped device time in us, host stamp in s) for one sample.

        :param t_us: the sample's raw device time (u32 us).
        :param host_now_s: when the host received it (s, the clock the stamps are in).
        """
        if self._last_raw is None:
            self._total_us = t_us
        else:
            self._total_us += (t_us - self._last_raw) % WRAP_US
        self._last_raw = t_us
        device_s = self._total_us * 1e-6
        offset = host_now_s - device_s
        # A monotonic deque: the front holds the window's smallest offset.
        while self._offsets and self._offsets[-1][1] >= offset:
            self._offsets.pop()
        self._offsets.append((device_s, offset))
        while self._offsets[0][0] < device_s - self.window_s:
            self._offsets.popleft()
        stamp = device_s + self._offsets[0][1]
        if stamp <= self._last_stamp:
            stamp = self._last_stamp + STEP_S
        self._last_stamp = stamp
        return self._total_us, stamp
