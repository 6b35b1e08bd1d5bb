# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Where a busy host's stalls come from, and what real-time scheduling does about them.

Part 1, scheduling alone: a Python process wakes every 20 ms (the control period) and
records how late each wake-up is, with and without two CPU-bound competitors at normal
priority, under the default time-sharing policy and under SCHED_FIFO
(:mod:`wrist_fes.scheduling`). No ROS, no DDS: what this part shows is the scheduler's
share of a stall.

Part 2, the graph: the closed loop (virtual device, stim_bridge, angle_filter,
wiener_pid) tracks a reference changing every 10 s, with and without the two
competitors, with the nodes' ``realtime_priority`` at 0 (normal) and at its default.
Counted on the device clock: watchdog trips, host disarms (bridge timeout, controller
guard), missed control periods (> 30 ms), latency sample -> command p50/p99.

Run: ``.venv/bin/python benchmarks/bench_load.py [--probe-seconds S] [--graph-minutes M]``
(``--graph-minutes 0``: part 1 only).
"""

import argparse
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import _harness_path  # noqa: F401 (test/ on sys.path: the shared harness)
from harness.rig import GraphRig, S1_STEADY, TRACKING_CONTROL
import numpy as np

from wrist_fes.sim import realtime

PERIOD_S = 0.02
REFERENCES = (30.0, 45.0, 20.0, 40.0, 25.0, 50.0)
NODE_PRIORITY = 10  # the nodes' default realtime_priority (wrist_fes.nodes.runtime)
DEVICE_PRIORITY = 20  # the virtual device's default (it stands for a microcontroller)
BURNER = 'while True: pass'
PROBE = r"""
import sys, time
from wrist_fes.scheduling import request_realtime
print(request_realtime(int(sys.argv[1])), file=sys.stderr)
period, seconds = float(sys.argv[2]), float(sys.argv[3])
late = []
next_t = time.monotonic() + period
end = next_t + seconds
while next_t < end:
    time.sleep(max(0.0, next_t - time.monotonic()))
    late.append(time.monotonic() - next_t)
    next_t += period
print(' '.join(f'{x:.6f}' for x in late))
"""


def start_burners(n: int) -> list[subprocess.Popen]:
    """Start ``n`` CPU-bound Python processes at normal priority."""
    return [subprocess.Popen([sys.executable, '-c', BURNER]) for _ in range(n)]


def stop(procs: list[subprocess.Popen]) -> None:
    """End the processes."""
    for proc in procs:
        proc.kill()
        proc.wait(timeout=10)


def probe(priority: int, seconds: float) -> dict[str, float]:
    """Run the wake-up probe; return lateness percentiles (ms) and the share > 10 ms."""
    result = subprocess.run([sys.executable, '-c', PROBE, str(priority), str(PERIOD_S),
                             str(seconds)], capture_output=True, text=True,
                            timeout=seconds + 60)
    if result.returncode != 0:
        raise RuntimeError(result.stderr)
    late = np.asarray([float(x) for x in result.stdout.split()]) * 1e3
    return {'policy': result.stderr.strip().splitlines()[-1], 'n': float(late.size),
            'p50': float(np.percentile(late, 50)), 'p99': float(np.percentile(late, 99)),
            'max': float(late.max()), 'over10': float(np.mean(late > 10.0) * 100.0),
            'over80': float(np.sum(late > 80.0))}


def part1(seconds: float) -> None:
    """Print the wake-up lateness table for the four conditions, interleaved."""
    rows = []
    for load in (0, 2):
        burners = start_burners(load)
        try:
            for priority in (0, 10):
                rows.append((load, priority, probe(priority, seconds)))
        finally:
            stop(burners)
    print(f'## Part 1: wake-up lateness of a 20 ms periodic Python loop, {seconds:g} s each\n')
    print('| competitors | policy | wake-ups | late p50 (ms) | late p99 (ms) | late max (ms) '
          '| > 10 ms (%) | > 80 ms (count) |')
    print('|---|---|---|---|---|---|---|---|')
    for load, _priority, r in rows:
        print(f'| {load} CPU-bound | {r["policy"]} | {r["n"]:.0f} | {r["p50"]:.2f} | '
              f'{r["p99"]:.2f} | {r["max"]:.1f} | {r["over10"]:.2f} | {r["over80"]:.0f} |')
    print()


def _rig_class(priority: int) -> type:
    """Return a GraphRig whose nodes and device run at ``priority`` (0: all normal)."""
    node_args = ('-p', f'realtime_priority:={priority}')

    class PriorityRig(GraphRig):

        def start(self, name, wait=True, extra=()):
            if name in ('stim_bridge', 'angle_filter', 'wiener_pid'):
                extra = (*extra, *node_args)
            return super().start(name, wait, extra)
    return PriorityRig


def _trips(rig: GraphRig, start_us: int, stop_us: int) -> dict[str, int]:
    """Count the unrequested disarms in [start_us, stop_us] by the layer that acted."""
    rig.log.update()
    counts = {'watchdog': 0, 'disarm': 0, 'other': 0}
    for event in rig.log.states():
        if start_us <= event['t_us'] <= stop_us and event['state'] == 'DISARMED':
            reason = event.get('reason', '')
            key = reason if reason in counts else 'other'
            counts[key] += 1
    return counts


def run_graph(root: Path, label: str, load: int, priority: int,
              seconds: float) -> dict[str, float]:
    """Track a changing reference for ``seconds`` with ``load`` competitors; return figures."""
    device_priority = DEVICE_PRIORITY if priority else 0
    rig = _rig_class(priority).isolated(
        root / label, {**S1_STEADY, **TRACKING_CONTROL},
        device_args=('--realtime-priority', str(device_priority)))
    burners: list[subprocess.Popen] = []
    try:
        rig.stimulate(reference=REFERENCES[0], steady=False)
        burners = start_burners(load)
        start_us = rig.log.update().last_t_us()
        end = time.monotonic() + seconds
        k, rearms = 1, 0
        next_ref = time.monotonic() + 10.0
        while time.monotonic() < end:
            if time.monotonic() >= next_ref:
                rig.node.reference(REFERENCES[k % len(REFERENCES)])
                k += 1
                next_ref += 10.0
            if not rig.log.update().armed():  # a trip: re-arm as an operator would
                rearms += 1
                rig.stimulate(reference=REFERENCES[(k - 1) % len(REFERENCES)], steady=False)
            time.sleep(0.2)
        stop_us = rig.log.update().last_t_us()
        rig.node.arm(False)
    finally:
        stop(burners)
        rig.stop()
    commands = rig.log.pw_command_times_us()
    commands = commands[(commands >= start_us) & (commands <= stop_us)]
    samples, _ = rig.log.samples()
    samples = samples[(samples >= start_us) & (samples <= stop_us)]
    periods = realtime.period_stats(commands)
    latency = realtime.latency_stats(samples, commands)
    trips = _trips(rig, start_us, stop_us)
    return {'minutes': seconds / 60.0, 'periods': float(periods.count),
            'missed': float(periods.missed), 'period_p99_ms': periods.p99_s * 1e3,
            'period_max_ms': periods.max_s * 1e3, 'latency_p50_ms': latency.p50_s * 1e3,
            'latency_p99_ms': latency.p99_s * 1e3, 'watchdog_trips': float(trips['watchdog']),
            'host_disarms': float(trips['disarm']), 'other_trips': float(trips['other']),
            'rearms': float(rearms)}


GRAPH_ROWS = (('minutes', 'tracking (min)', 1), ('periods', 'control periods (device clock)', 0),
              ('missed', 'missed periods (> 30 ms)', 0),
              ('period_p99_ms', 'period p99 (ms)', 2), ('period_max_ms', 'period max (ms)', 1),
              ('latency_p50_ms', 'latency sample -> command p50 (ms)', 2),
              ('latency_p99_ms', 'latency sample -> command p99 (ms)', 2),
              ('watchdog_trips', 'device watchdog trips', 0),
              ('host_disarms', 'host disarms (bridge timeout, controller guard)', 0),
              ('other_trips', 'other unrequested disarms', 0),
              ('rearms', 're-arms needed', 0))


def part2(root: Path, minutes: float, baseline_minutes: float) -> None:
    """Run the graph in three conditions and print them side by side."""
    conditions = (('2 CPU-bound, realtime_priority 10', 2, NODE_PRIORITY, minutes),
                  ('no competitors, realtime_priority 10', 0, NODE_PRIORITY, minutes),
                  ('2 CPU-bound, realtime_priority 0 (before)', 2, 0, baseline_minutes))
    results = []
    for i, (label, load, priority, m) in enumerate(conditions):
        if m <= 0:
            continue
        results.append((label, run_graph(root, f'graph_{i}', load, priority, m * 60.0)))
        print(f'  {label}: {results[-1][1]}', flush=True)
    print('\n## Part 2: the closed-loop graph (virtual S1, reference changing every 10 s)\n')
    print('| figure | ' + ' | '.join(label for label, _ in results) + ' |')
    print('|---|' + '---|' * len(results))
    for key, text, digits in GRAPH_ROWS:
        print(f'| {text} | ' + ' | '.join(f'{r[key]:.{digits}f}' for _, r in results) + ' |')
    print()


def main(argv=None) -> int:
    """Run the parts and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--probe-seconds', type=float, default=60.0)
    parser.add_argument('--graph-minutes', type=float, default=30.0,
                        help='minutes of tracking per real-time condition (0: part 1 only)')
    parser.add_argument('--baseline-minutes', type=float, default=5.0,
                        help='minutes of the normal-priority baseline under load')
    args = parser.parse_args(argv)
    root = Path(tempfile.mkdtemp(prefix='bench_load_'))
    print(f'bench_load: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start; '
          f'logs in {root}\n', flush=True)
    if args.probe_seconds > 0:
        part1(args.probe_seconds)
    if args.graph_minutes > 0:
        part2(root, args.graph_minutes, args.baseline_minutes)
    return 0


if __name__ == '__main__':
    sys.exit(main())
