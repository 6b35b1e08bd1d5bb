# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Tests of wrist_fes.gc_pauses: timing collections, reporting the long ones, freezing."""

import gc

from wrist_fes.gc_pauses import describe, freeze_startup, PauseWatch


class Clock:

    def __init__(self):
        self.t = 0.0

    def __call__(self):
        return self.t


def test_each_collection_is_timed_and_the_long_ones_counted():
    clock = Clock()
    watch = PauseWatch(threshold_s=0.02, clock=clock)
    for pause, generation in ((0.001, 0), (0.035, 2), (0.021, 1)):
        watch('start', {'generation': generation})
        clock.t += pause
        watch('stop', {'generation': generation})
    report = watch.take()
    assert (report.collections, report.long_ones, report.generation) == (3, 2, 2)
    assert abs(report.longest_s - 0.035) < 1e-12
    text = describe(report)
    assert '2 time(s) for 20 ms or more' in text and 'longest 35.0 ms' in text
    assert watch.take().collections == 0  # counting starts anew


def test_short_collections_say_nothing_and_a_stray_stop_is_ignored():
    watch = PauseWatch(clock=Clock())
    watch('stop', {'generation': 0})
    watch('start', {'generation': 0})
    watch('stop', {'generation': 0})
    report = watch.take()
    assert report.collections == 1 and describe(report) == ''


def test_installed_watch_sees_a_real_collection_and_can_be_removed():
    watch = PauseWatch().install()
    try:
        assert watch in gc.callbacks
        gc.collect()
        assert watch.take().collections >= 1
    finally:
        watch.remove()
    assert watch not in gc.callbacks


def test_freeze_moves_the_survivors_out_of_the_collectors_reach():
    try:
        kept = [[k] for k in range(1000)]
        assert freeze_startup() >= len(kept)
    finally:
        gc.unfreeze()
