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
from typing import Dict, List

import numpy as np

PERIOD_S = 0.02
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


def start_burners(n: int) -> List[subprocess.Popen]:
    """Start ``n`` CPU-bound Python processes at normal priority."""
    return [subprocess.Popen([sys.executable, '-c', BURNER]) for _ in range(n)]


def stop(procs: List[subprocess.Popen]) -> None:
    """End the processes."""
    for proc in procs:
        proc.kill()
        proc.wait(timeout=10)


def probe(priority: int, seconds: float) -> Dict[str, float]:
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


def main(argv=None) -> int:
    """Run the parts and print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--probe-seconds', type=float, default=60.0)
    parser.add_argument('--graph-minutes', type=float, default=0.0)
    args = parser.parse_args(argv)
    root = Path(tempfile.mkdtemp(prefix='bench_load_'))
    print(f'bench_load: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start; '
          f'logs in {root}\n', flush=True)
    part1(args.probe_seconds)
    return 0


if __name__ == '__main__':
    sys.exit(main())
