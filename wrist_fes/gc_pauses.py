# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Python's garbage collector on the safety path: fewer and visible pauses (no rclpy).

A collection of the oldest generation stops every thread of the process while it
walks all tracked objects; in a node that has built up a session's worth of
samples (the identification node) that can exceed one 20 ms control period and,
beyond 100 ms, trips the bridge's command timeout. :func:`freeze_startup` moves
what the node built at start (rclpy, numpy, parameters) out of the collector's
reach (``gc.freeze``), so later collections walk only what came after;
:class:`PauseWatch` times every collection (``gc.callbacks``) so a long one is
logged with its duration instead of showing up only as a guard trip.
"""

from collections.abc import Callable
from dataclasses import dataclass
import gc
import time

LONG_PAUSE_S = 0.02  # one 50 Hz control period


@dataclass(frozen=True)
class PauseReport:
    """Collections since the last report: how many, the longest (s), and those > threshold."""

    collections: int
    longest_s: float
    long_ones: int
    generation: int  # generation of the longest


def freeze_startup() -> int:
    """Collect once, then freeze every surviving object (``gc.freeze``); return how many."""
    gc.collect()
    gc.freeze()
    return gc.get_freeze_count()


class PauseWatch:
    """
    Time each garbage collection through ``gc.callbacks``.

    :param threshold_s: a collection at least this long counts as long (s).
    :param clock: monotonic clock (s), injected for tests.
    """

    def __init__(self, threshold_s: float = LONG_PAUSE_S,
                 clock: Callable[[], float] = time.perf_counter) -> None:
        self.threshold_s = float(threshold_s)
        self._clock = clock
        self._started: float | None = None
        self._reset()

    def _reset(self) -> None:
        self._count = 0
        self._longest = 0.0
        self._long = 0
        self._generation = -1

    def __call__(self, phase: str, info: dict) -> None:
        """Take one ``gc.callbacks`` event ('start' or 'stop'); no allocation-heavy work."""
        if phase == 'start':
            self._started = self._clock()
            return
        if self._started is None:
            return
        pause = self._clock() - self._started
        self._started = None
        self._count += 1
        if pause >= self.threshold_s:
            self._long += 1
        if pause > self._longest:
            self._longest, self._generation = pause, int(info.get('generation', -1))

    def install(self) -> 'PauseWatch':
        """Register with ``gc.callbacks``; return self."""
        if self not in gc.callbacks:
            gc.callbacks.append(self)
        return self

    def remove(self) -> None:
        """Unregister from ``gc.callbacks``."""
        if self in gc.callbacks:
            gc.callbacks.remove(self)

    def take(self) -> PauseReport:
        """Return what happened since the last call, and start counting anew."""
        report = PauseReport(self._count, self._longest, self._long, self._generation)
        self._reset()
        return report


def describe(report: PauseReport, threshold_s: float = LONG_PAUSE_S) -> str:
    """Describe the long collections of a report for the log ('' if there were none)."""
    if report.long_ones == 0:
        return ''
    return (f'garbage collection paused this process {report.long_ones} time(s) for '
            f'{threshold_s * 1000:g} ms or more (longest {report.longest_s * 1000:.1f} ms, '
            f'generation {report.generation}) out of {report.collections} collection(s)')
