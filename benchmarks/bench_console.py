# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Benchmark of the operator console in headless Chromium, with the graph tracking.

The real graph on the virtual device (device, stim_bridge, angle_filter, wiener_pid,
console, each a process) and the page in the distribution's Chromium, driven by
Selenium (``test/harness/console.py``). The page is armed from its confirm step and
commands 30 deg, so the wrist is tracking while measured.

1. Per page update rate (the console's ``rate_hz``, one run each, side by side):
   updates and draws per second in the page; display latency of the newest angle
   sample in each drawn frame, from the page's own log (p50/p99): from the sample on
   the device (device clock) and from its arrival at the console; CPU of the console
   process and of all Chromium processes (% of one core, psutil).

   The device time of a drawn sample comes from its IMU stamp: the bridge stamps
   ``s = C + t_device`` with one constant C per connection. Device samples lie on a
   10 ms grid, which fixes C modulo 10 ms; the benchmark's own joint_states
   subscription (receive time on the device clock, ARM round-trip bounds) fixes the
   rest, as the C for which the fastest of thousands of samples took 0-10 ms. The
   drawn frame's time is the page's ``Date.now()`` (host wall clock) mapped to the
   monotonic clock.
2. STOP latency: ``--presses`` key presses (Space and Escape alternating), each while
   stimulating: host time just before the WebDriver key dispatch -> the first 0 us
   pulse in the device's event log, on the device clock (ARM round-trip bounds, never
   under-estimated); p50/p99/max.

Run: ``.venv/bin/python benchmarks/bench_console.py [--window-s 20] [--presses 20]
[--rates 20,25]``. Prints Markdown tables.
"""

import argparse
import math
import os
from pathlib import Path
import sys
import tempfile
import time

import numpy as np
import psutil

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO / 'test'))  # the harness shared with the tests

from harness.browser import Browser, chromium_missing  # noqa: E402, I100
from harness.console import (arm_from_page, ConsoleRig, open_console,  # noqa: E402
                             type_reference)
from harness.waiting import wait_until  # noqa: E402
from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402

REFERENCE_DEG = 30.0
SAMPLE_GRID_US = 10_000  # the device samples every 10 ms from t = 10 ms (protocol v1)


def _cpu_s(pids) -> float:
    total = 0.0
    for pid in pids:
        try:
            times = psutil.Process(pid).cpu_times()
            total += times.user + times.system
        except psutil.Error:
            continue
    return total


def stimulate(browser: Browser, graph: ConsoleRig, timeout: float = 60.0) -> None:
    """Arm from the page and type the reference until the wrist is near it, stimulated."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        count = len(graph.log.commands('ARM'))
        replies = len(browser.stats().get('replies', []))
        arm_from_page(browser)
        wait_until(lambda: len(graph.log.commands('ARM')) > count or any(
            not r['ok'] for r in browser.stats().get('replies', [])[replies:]), 10,
            'an ARM or its refusal')
        if len(graph.log.commands('ARM')) <= count:
            time.sleep(0.5)
            continue
        arm_us = int(graph.log.commands('ARM')[-1]['t_us'])
        type_reference(browser, f'{REFERENCE_DEG:g}')
        end = min(deadline, time.monotonic() + 15.0)
        while time.monotonic() < end and graph.log.armed():
            if graph.stimulating(arm_us) and abs(graph.true_angle_deg() - REFERENCE_DEG) < 5:
                return
            time.sleep(0.05)
        browser.element('disarm').click()
        time.sleep(0.5)
    raise RuntimeError('no steady stimulation from the page')


def _device_us(clock, host_s: float) -> float:
    """Return the device time (us) of a host time: the middle of the offset bounds."""
    return host_s * 1e6 + (clock.low + clock.high) / 2.0


def stamp_offset_us(pairs: list, clock) -> float:
    """
    Return C (us) with IMU stamp = C + device time, from (stamp s, host receive s) pairs.

    C is congruent to the stamps modulo the 10 ms sample grid; of those values, the one
    for which the fastest sample's transit (receive on the device clock minus sample
    time) lies in [0, 10 ms).
    """
    stamps = np.asarray([p[0] for p in pairs]) * 1e6
    received = np.asarray([_device_us(clock, p[1]) for p in pairs])
    residue = float(np.median(np.mod(stamps, SAMPLE_GRID_US)))
    fastest = float(np.min(received - stamps))  # = min transit - C
    k = math.ceil((-fastest - residue) / SAMPLE_GRID_US)
    return residue + k * SAMPLE_GRID_US


def measure_page(rate_hz: float, window_s: float, tmp: Path) -> dict:
    """Run the graph with the console at ``rate_hz``; measure the page while tracking."""
    graph = browser = None
    try:
        graph = ConsoleRig.isolated(tmp / 'rig', console_args=('-p', f'rate_hz:={rate_hz}'))
        browser = Browser()
        open_console(browser, graph)
        stimulate(browser, graph)
        pairs: list = []
        graph.node.create_subscription(
            JointState, 'joint_states',
            lambda m: pairs.append((m.header.stamp.sec + m.header.stamp.nanosec * 1e-9,
                                    time.monotonic())), qos_profile_sensor_data)
        console_pid = graph.console.popen.pid
        browser_pids = browser.browser_pids()
        first = browser.stats()
        cpu0 = (_cpu_s([console_pid]), _cpu_s(browser_pids))
        t0 = time.monotonic()
        wait_until(lambda: time.monotonic() - t0 >= window_s, window_s + 5, 'the window')
        elapsed = time.monotonic() - t0
        cpu1 = (_cpu_s([console_pid]), _cpu_s(browser_pids))
        last = browser.stats()
        still_armed = graph.log.armed()
        graph.call_arm(False)
        wall_minus_mono = time.time() - time.monotonic()
        rows = [r for r in last['draw_log'][-len(last['draw_log']) + len(first['draw_log']):]
                if None not in r] if len(last['draw_log']) > len(first['draw_log']) else []
        drawn = np.asarray(rows, dtype=float).reshape(-1, 3)
        offset_us = stamp_offset_us(pairs, graph.clock)
        sample_us = drawn[:, 0] * 1e6 - offset_us
        drawn_us = np.asarray([_device_us(graph.clock, w / 1000.0 - wall_minus_mono)
                               for w in drawn[:, 1]])
        from_device_ms = (drawn_us - sample_us) / 1000.0
        from_console_ms = drawn[:, 1] - drawn[:, 2] * 1000.0
        return {
            'from_device_p50_ms': float(np.percentile(from_device_ms, 50)),
            'from_device_p99_ms': float(np.percentile(from_device_ms, 99)),
            'from_console_p50_ms': float(np.percentile(from_console_ms, 50)),
            'from_console_p99_ms': float(np.percentile(from_console_ms, 99)),
            'clock_ms': graph.clock.uncertainty_us / 1000.0,
            'updates_hz': (last['updates'] - first['updates']) / elapsed,
            'draws_hz': (last['draws'] - first['draws']) / elapsed,
            'frames': int(drawn.shape[0]),
            'cpu_console_pct': 100.0 * (cpu1[0] - cpu0[0]) / elapsed,
            'cpu_browser_pct': 100.0 * (cpu1[1] - cpu0[1]) / elapsed,
            'browser_processes': len(browser_pids), 'armed_at_end': still_armed,
            'window_s': elapsed,
        }
    finally:
        if browser is not None:
            browser.close()
        if graph is not None:
            graph.stop()


def measure_stop(presses: int, tmp: Path) -> dict:
    """Press Space/Escape ``presses`` times while stimulating; return the reactions (ms)."""
    from selenium.webdriver.common.keys import Keys
    graph = browser = None
    reactions, uncertainty, stages = [], [], []
    try:
        graph = ConsoleRig.isolated(tmp / 'rig')
        browser = Browser()
        open_console(browser, graph)
        for k in range(presses):
            stimulate(browser, graph)
            key = Keys.SPACE if k % 2 == 0 else Keys.ESCAPE
            stops_before = len(graph.log.commands('STOP'))
            pressed = browser.press(key)
            pressed_us = graph.clock.earliest(pressed)
            reactions.append(graph.reaction_us(pressed_us) / 1000.0)
            uncertainty.append(graph.clock.uncertainty_us / 1000.0)
            wall_minus_mono = time.time() - time.monotonic()
            keydown_us = _device_us(graph.clock, browser.stats()['stops'][-1]['t_wall_ms']
                                    / 1000.0 - wall_minus_mono)
            stop_us = int(graph.log.commands('STOP')[stops_before]['t_us'])
            stages.append(((keydown_us - pressed_us) / 1000.0, (stop_us - keydown_us) / 1000.0,
                           pressed_us / 1000.0 + reactions[-1] - stop_us / 1000.0))
            graph.call_arm(False)
            print(f'  press {k + 1}/{presses}: {reactions[-1]:.1f} ms (key dispatch '
                  f'{stages[-1][0]:.1f}, page -> STOP at the device {stages[-1][1]:.1f}, '
                  f'STOP -> 0 us pulse {stages[-1][2]:.1f})', flush=True)
    finally:
        if browser is not None:
            browser.close()
        if graph is not None:
            graph.stop()
    values = np.asarray(reactions)
    parts = np.asarray(stages)
    return {'n': len(values), 'p50': float(np.percentile(values, 50)),
            'p99': float(np.percentile(values, 99)), 'max': float(values.max()),
            'min': float(values.min()), 'clock_ms': float(np.median(uncertainty)),
            'stages_p50': np.percentile(parts, 50, axis=0).tolist(),
            'stages_max': parts.max(axis=0).tolist()}


def main() -> int:
    """Run the benchmark and print its tables."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n')[1])
    parser.add_argument('--window-s', type=float, default=20.0)
    parser.add_argument('--presses', type=int, default=20)
    parser.add_argument('--rates', default='20,25', help='console rate_hz values, comma list')
    args = parser.parse_args()
    missing = chromium_missing()
    if missing:
        print(f'bench_console: {missing}', file=sys.stderr)
        return 2
    rates = [float(r) for r in args.rates.split(',')]
    start = time.monotonic()
    load0 = os.getloadavg()[0]
    print(f'{time.strftime("%Y-%m-%d")}, {os.cpu_count()} CPUs, load average {load0:.2f} '
          f'at start; window {args.window_s:g} s per rate, {args.presses} presses', flush=True)
    results = {}
    for rate in rates:
        with tempfile.TemporaryDirectory() as tmp:
            results[rate] = measure_page(rate, args.window_s, Path(tmp))
    with tempfile.TemporaryDirectory() as tmp:
        stop = measure_stop(args.presses, Path(tmp))
    rows = [('page updates per second', 'updates_hz', '{:.1f}'),
            ('frames drawn per second', 'draws_hz', '{:.1f}'),
            ('display latency p50, sample at the device -> drawn (ms)',
             'from_device_p50_ms', '{:.1f}'),
            ('display latency p99, sample at the device -> drawn (ms)',
             'from_device_p99_ms', '{:.1f}'),
            ('display latency p50, sample at the console -> drawn (ms)',
             'from_console_p50_ms', '{:.1f}'),
            ('display latency p99, sample at the console -> drawn (ms)',
             'from_console_p99_ms', '{:.1f}'),
            ('device clock offset bound, width (ms; latency +- half)', 'clock_ms', '{:.2f}'),
            ('frames measured', 'frames', '{}'),
            ('CPU console node (% of one core)', 'cpu_console_pct', '{:.1f}'),
            ('CPU Chromium, all processes (% of one core)', 'cpu_browser_pct', '{:.1f}'),
            ('Chromium processes', 'browser_processes', '{}'),
            ('still armed at the end of the window', 'armed_at_end', '{}')]
    print('\n| figure | ' + ' | '.join(f'rate_hz {r:g}' for r in rates) + ' |')
    print('|---|' + '---|' * len(rates))
    for label, key, fmt in rows:
        print(f'| {label} | ' + ' | '.join(fmt.format(results[r][key]) for r in rates) + ' |')
    print(f'\nSTOP latency, key press -> 0 us at the device ({stop["n"]} presses, Space and '
          'Escape alternating, console at rate_hz 25):\n')
    print('| p50 (ms) | p99 (ms) | max (ms) | min (ms) | clock offset bound, median (ms) |')
    print('|---|---|---|---|---|')
    print(f'| {stop["p50"]:.1f} | {stop["p99"]:.1f} | {stop["max"]:.1f} | {stop["min"]:.1f} '
          f'| {stop["clock_ms"]:.2f} |')
    print('\n| stage | p50 (ms) | max (ms) |\n|---|---|---|')
    for name, p50, worst in zip(('WebDriver key dispatch -> keydown in the page',
                                 'keydown -> STOP command at the device',
                                 'STOP at the device -> first 0 us pulse'),
                                stop['stages_p50'], stop['stages_max']):
        print(f'| {name} | {p50:.1f} | {worst:.1f} |')
    print(f'\nran {time.monotonic() - start:.0f} s; load average {load0:.2f} at start, '
          f'{os.getloadavg()[0]:.2f} at the end')
    return 0


if __name__ == '__main__':
    sys.exit(main())
