# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Real-time figures from the device's own clock: control period and loop latency.

Inputs are the device-side times (us) at which SET_PULSE_WIDTH commands were
received and IMU samples were emitted, e.g. from the virtual device's event
log. Latency is the time from a sample's emission to the receipt of the next
command; with a controller that steps on each new sample, that command is the
one computed from it as long as the latency stays below the sample period
(10 ms), which the reported maximum lets the reader check.
"""

from collections.abc import Iterable
from dataclasses import dataclass
import json
from pathlib import Path

import numpy as np

from wrist_fes.hardware import CONTROL_PERIOD_S

NOMINAL_PERIOD_S = CONTROL_PERIOD_S


@dataclass(frozen=True)
class PeriodStats:
    """Interval between commands as the device received them (s)."""

    count: int
    mean_s: float
    p99_s: float
    max_s: float
    missed: int
    missed_threshold_s: float


@dataclass(frozen=True)
class LatencyStats:
    """Sample emission -> next command receipt, device clock (s)."""

    count: int
    p50_s: float
    p99_s: float
    max_s: float


def read_event_log(path: str | Path) -> dict[str, list[dict]]:
    """Read a JSON-lines device event log, grouped by event kind (bad lines skipped)."""
    groups: dict[str, list[dict]] = {}
    with open(path, encoding='utf-8') as handle:
        for line in handle:
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                continue
            if isinstance(event, dict) and 'kind' in event:
                groups.setdefault(str(event['kind']), []).append(event)
    return groups


PULSE_WIDTH_COMMANDS = ('SET_PULSE_WIDTH', 'START_CHANNEL_LIST_MODE', 'ML_UPDATE')


def command_times_us(events: dict[str, list[dict]],
                     window_us: tuple[int, int] | None = None) -> np.ndarray:
    """
    Return receipt times (us) of pulse-width commands, optionally in a window.

    Protocol v1's SET_PULSE_WIDTH, ScienceMode2's START_CHANNEL_LIST_MODE or
    ScienceMode4's ML_UPDATE.
    """
    times = [int(e['t_us']) for e in events.get('command', [])
             if str(e.get('type', e.get('msg', ''))).upper() in PULSE_WIDTH_COMMANDS]
    return _window(np.asarray(times, dtype=np.int64), window_us)


def sample_times_us(events: dict[str, list[dict]],
                    window_us: tuple[int, int] | None = None) -> np.ndarray:
    """Return emission times (us) of SAMPLE frames, optionally in a window."""
    times = [int(e['t_us']) for e in events.get('sample', [])]
    return _window(np.asarray(times, dtype=np.int64), window_us)


def _window(times: np.ndarray, window_us: tuple[int, int] | None) -> np.ndarray:
    times = np.sort(times)
    if window_us is None:
        return times
    return times[(times >= window_us[0]) & (times <= window_us[1])]


def period_stats(command_us: np.ndarray, nominal_s: float = NOMINAL_PERIOD_S,
                 gap_break_s: float = 1.0) -> PeriodStats:
    """
    Return interval statistics; a period longer than 1.5 x nominal is missed.

    Intervals longer than ``gap_break_s`` are pauses between trials, not periods.
    """
    intervals = np.diff(np.asarray(command_us, dtype=np.float64)) * 1e-6
    intervals = intervals[intervals < gap_break_s]
    threshold = 1.5 * nominal_s
    if intervals.size == 0:
        return PeriodStats(0, float('nan'), float('nan'), float('nan'), 0, threshold)
    return PeriodStats(count=int(intervals.size), mean_s=float(intervals.mean()),
                       p99_s=float(np.percentile(intervals, 99)), max_s=float(intervals.max()),
                       missed=int(np.sum(intervals > threshold)), missed_threshold_s=threshold)


def latency_stats(sample_us: np.ndarray, command_us: np.ndarray,
                  max_pair_s: float = 0.02) -> LatencyStats:
    """Return emission -> next-command latency over samples followed by a command."""
    samples = np.sort(np.asarray(sample_us, dtype=np.int64))
    commands = np.sort(np.asarray(command_us, dtype=np.int64))
    if samples.size == 0 or commands.size == 0:
        return LatencyStats(0, float('nan'), float('nan'), float('nan'))
    index = np.searchsorted(commands, samples, side='left')
    valid = index < commands.size
    delays = (commands[index[valid]] - samples[valid]) * 1e-6
    # Only the newest sample before each command is the one it was computed from.
    last_before = np.r_[index[valid][1:] != index[valid][:-1], True]
    delays = delays[last_before]
    delays = delays[delays <= max_pair_s]
    if delays.size == 0:
        return LatencyStats(0, float('nan'), float('nan'), float('nan'))
    return LatencyStats(count=int(delays.size), p50_s=float(np.median(delays)),
                        p99_s=float(np.percentile(delays, 99)), max_s=float(delays.max()))


def delivered_pulses(events: dict[str, list[dict]]) -> tuple[np.ndarray, np.ndarray]:
    """Return (t_us, pw_us) of every delivered pulse."""
    pulses = events.get('pulse', [])
    t = np.asarray([int(e['t_us']) for e in pulses], dtype=np.int64)
    pw = np.asarray([float(e.get('pw_us', 0.0)) for e in pulses], dtype=np.float64)
    return t, pw


def time_to_zero_us(t_us: Iterable[int], pw_us: Iterable[float], after_us: int) -> int | None:
    """Return the delay (us) from ``after_us`` to the first pulse of 0 us, or None."""
    for t, pw in zip(t_us, pw_us):
        if t >= after_us and pw == 0:
            return int(t - after_us)
    return None
