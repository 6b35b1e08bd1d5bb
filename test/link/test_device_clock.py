# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""DeviceClock on a fake transport: stamps converge to the true offset, never pass reception."""

import numpy as np
import pytest

from wrist_fes.link.device_clock import DeviceClock

OFFSET_S = 1_800_000_000.25  # host time at device time 0 (s)
PERIOD_US = 10_000  # 100 Hz


def _feed(clock, delays_s, start_us=0, drift=0.0):
    """Feed samples with the given transport delays; return (true, receive, stamp) arrays."""
    true, received, stamps = [], [], []
    for k, delay in enumerate(delays_s):
        t_us = start_us + k * PERIOD_US
        host_true = OFFSET_S + (1.0 + drift) * t_us * 1e-6
        _, stamp = clock.stamp(t_us % (1 << 32), host_true + delay)
        true.append(host_true)
        received.append(host_true + delay)
        stamps.append(stamp)
    return np.array(true), np.array(received), np.array(stamps)


def test_a_buffered_first_sample_does_not_push_later_stamps_into_the_future():
    # The first samples sat in a buffer (23 ms late), then the line runs at 2 ms.
    delays = [0.023, 0.013, 0.003] + [0.002] * 200
    true, received, stamps = _feed(DeviceClock(), delays)
    assert np.all(stamps <= received)
    assert stamps[3:] - true[3:] == pytest.approx(np.full(200, 0.002), abs=1e-6)


def test_the_first_anchor_alone_would_have_been_23_ms_in_the_future():
    # What the mapping replaces: stamp = first receive + device time since the first sample.
    delays = [0.023] + [0.002] * 100
    true, received, _ = _feed(DeviceClock(), delays)
    anchored = received[0] + (true - true[0])
    assert np.max(anchored - received) == pytest.approx(0.021, abs=1e-6)


def test_random_delays_converge_to_the_smallest_and_stay_before_reception():
    rng = np.random.default_rng(7)
    delays = 0.005 + rng.uniform(0.0, 0.020, 2000)
    true, received, stamps = _feed(DeviceClock(), delays)
    assert np.all(stamps <= received)
    error = stamps - true
    assert np.all(error[100:] >= 0.005) and np.all(error[100:] <= 0.005 + 0.001)


def test_stamps_strictly_increase_in_a_burst_read_at_one_instant():
    # Three buffered samples decoded from one read: the same reception time.
    clock = DeviceClock()
    stamps = [clock.stamp(k * PERIOD_US, 100.05)[1] for k in range(3)]
    assert stamps[0] < stamps[1] < stamps[2]
    assert stamps[0] == pytest.approx(100.05)
    assert stamps[2] - 100.05 <= 2.5e-9  # held 1 ns apart: 1 ns per sample past it at most
    _, later = clock.stamp(3 * PERIOD_US, 100.0505)  # then the line runs promptly
    assert stamps[2] < later <= 100.0505


def test_a_device_clock_slower_than_the_host_is_followed_within_one_window():
    # 100 ppm slow device: receive - device grows 1 ms every 10 s.
    delays = [0.002] * 6000  # 60 s
    true, received, stamps = _feed(DeviceClock(window_s=10.0), delays, drift=100e-6)
    assert np.all(stamps <= received)
    lag = received - stamps
    assert np.max(lag[1000:]) <= 100e-6 * 10.0 + 1e-6  # the drift over one window
    unwindowed = DeviceClock(window_s=1e9)
    _, received2, stamps2 = _feed(unwindowed, delays, drift=100e-6)
    assert np.max(received2 - stamps2) > 0.005  # without the window: 6 ms after 60 s


def test_the_u32_wrap_and_a_reconnect():
    clock = DeviceClock()
    start = (1 << 32) - 50 * PERIOD_US
    true, received, stamps = _feed(clock, [0.002] * 100, start_us=start)
    assert np.all(np.diff(stamps) > 0) and np.all(stamps <= received)
    assert stamps[-1] - stamps[0] == pytest.approx(99 * PERIOD_US * 1e-6, abs=1e-6)
    clock.reset()  # the device restarted its clock at 0
    _, after = clock.stamp(0, received[-1] + 1.0)
    assert stamps[-1] < after <= received[-1] + 1.0
    assert clock.offset_s == pytest.approx(received[-1] + 1.0)


def test_window_must_be_positive():
    with pytest.raises(ValueError, match='window_s'):
        DeviceClock(window_s=0.0)
