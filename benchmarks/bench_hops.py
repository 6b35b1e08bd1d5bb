# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Which hop of the closed loop stalls: device -> bridge -> filter -> controller -> device.

The closed loop (virtual device, stim_bridge, angle_filter, wiener_pid) tracks a
reference changing every 10 s. A probe process, under SCHED_FIFO like the nodes,
records when each ``imu/data_raw``, ``wrist/angle`` and ``stim/pulse_width``
message reaches it (its own steady clock) together with the IMU's device-clock
stamp. On the device's own log each command's arrival is known. For every command
gap longer than 30 ms (a missed control period) the table says where the gap began:

* ``device`` -- the virtual device itself reported a late loop in the gap (it
  stands for a microcontroller: such a gap is the simulator's, not the host's);
* ``imu`` -- the probe also saw no IMU message: the serial line or the bridge
  (before publishing) stalled;
* ``angle`` -- IMU messages arrived but no angle: the angle filter (or its DDS hop);
* ``command`` -- angles arrived but no command: the controller (or its DDS hop);
* ``none`` -- the probe saw all three flowing: the last hop (bridge -> device) or
  the probe missed the gap.

It also prints each stream's inter-arrival percentiles and counts of gaps.

Run: ``.venv/bin/python benchmarks/bench_hops.py [--minutes M] [--competitors N]``
"""

import argparse
import json
import os
from pathlib import Path
import subprocess
import sys
import tempfile
import time

import _harness_path  # noqa: F401 (test/ on sys.path: the shared harness)
from harness.rig import GraphRig, S1_STEADY, TRACKING_CONTROL
import numpy as np

REFERENCES = (30.0, 45.0, 20.0, 40.0, 25.0, 50.0)
GAP_S = 0.03  # a command interval above this is a missed period (1.5 x 20 ms)
STREAMS = ('imu', 'angle', 'command')
PROBE = r"""
import sys, time
import rclpy
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import Imu
from std_msgs.msg import Float64
from wrist_fes.scheduling import request_realtime
out = open(sys.argv[1], 'w')
rclpy.init()
node = rclpy.create_node('hop_probe')
def rec(kind, stamp=0.0):
    out.write(f'{kind} {time.monotonic():.6f} {time.time():.6f} {stamp:.6f}\n')
node.create_subscription(Imu, 'imu/data_raw', lambda m: rec('imu', m.header.stamp.sec
                         + m.header.stamp.nanosec * 1e-9), qos_profile_sensor_data)
node.create_subscription(Float64, 'wrist/angle', lambda m: rec('angle'),
                         qos_profile_sensor_data)
node.create_subscription(Float64, 'stim/pulse_width', lambda m: rec('command'), 100)
print(request_realtime(10), flush=True)
print('probe ready', flush=True)
try:
    rclpy.spin(node)
except BaseException:
    pass
out.close()
"""


def _burners(n: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, '-c', 'while True: pass']) for _ in range(n)]


def _read_probe(path: Path) -> dict[str, np.ndarray]:
    """Return each stream's wall-clock receive times (s) from the probe's file."""
    rows: dict[str, list[float]] = {k: [] for k in STREAMS}
    for line in path.read_text().splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[0] in rows:
            rows[parts[0]].append(float(parts[2]))
    return {k: np.asarray(v) for k, v in rows.items()}


def _device_commands(events: Path, wall_at_zero: float) -> np.ndarray:
    """Return the wall times (s) at which SET_PULSE_WIDTH commands reached the device."""
    times = []
    with events.open() as handle:
        for line in handle:
            if '"SET_PULSE_WIDTH"' in line:
                times.append(json.loads(line)['t_us'] * 1e-6 + wall_at_zero)
    return np.asarray(times)


def _silent(stream: np.ndarray, start: float, end: float) -> bool:
    """Return True if ``stream`` has no message in [start, end]."""
    i = np.searchsorted(stream, start, side='left')
    return i >= stream.size or stream[i] > end


def device_late(log_text: str) -> list[tuple[float, float]]:
    """Return (wall time s, lateness s) of each late loop the virtual device reported."""
    out = []
    for line in log_text.splitlines():
        if 'loop woke' in line and 'at wall time' in line:
            late_ms = float(line.split('loop woke ')[1].split(' ms')[0])
            wall = float(line.split('at wall time ')[1].split()[0])
            out.append((wall, late_ms * 1e-3))
    return out


def classify(commands: np.ndarray, streams: dict[str, np.ndarray],
             window: tuple[float, float],
             late: list[tuple[float, float]] = ()) -> list[tuple[float, float, str]]:
    """Return (wall time, gap s, first silent stream) for each missed period in ``window``."""
    out = []
    for a, b in zip(commands[:-1], commands[1:]):
        gap = b - a
        if not (window[0] <= a <= window[1]) or gap <= GAP_S or gap > 1.0:
            continue
        # the stretch in which a command was due but none came: from a + 25 ms to b - 5 ms
        lo, hi = a + 0.025, b - 0.005
        if any(a <= wall <= b + 0.01 for wall, _ in late):
            out.append((a, gap, 'device'))
            continue
        where = next((k for k in STREAMS if _silent(streams[k], lo, hi)), 'none')
        out.append((a, gap, where))
    return out


def _intervals(stream: np.ndarray, window: tuple[float, float]) -> np.ndarray:
    s = stream[(stream >= window[0]) & (stream <= window[1])]
    return np.diff(s) * 1e3


def run(root: Path, minutes: float, competitors: int) -> None:
    """Run the loop with the probe; print the tables."""
    rig = GraphRig.isolated(root / 'graph', {**S1_STEADY, **TRACKING_CONTROL})
    probe_file = root / 'probe.txt'
    burners: list[subprocess.Popen] = []
    try:
        probe = rig.graph.start('hop_probe', [sys.executable, '-c', PROBE, str(probe_file)])
        probe.wait_for('probe ready', 30)
        rig.stimulate(reference=REFERENCES[0], steady=False)
        burners = _burners(competitors)
        t0 = time.time()
        end = time.monotonic() + minutes * 60.0
        k, rearms, next_ref = 1, 0, time.monotonic() + 10.0
        while time.monotonic() < end:
            if time.monotonic() >= next_ref:
                rig.node.reference(REFERENCES[k % len(REFERENCES)])
                k, next_ref = k + 1, next_ref + 10.0
            if not rig.log.update().armed():
                rearms += 1
                rig.stimulate(reference=REFERENCES[(k - 1) % len(REFERENCES)], steady=False)
            time.sleep(0.2)
        t1 = time.time()
        rig.node.arm(False)
    finally:
        for proc in burners:
            proc.kill()
            proc.wait(timeout=10)
        rig.stop()
    device_log = rig.device.output()
    wall_zero = float(device_log.split('t_us 0 at wall time ')[1].split()[0])
    commands = _device_commands(rig.log.path, wall_zero)
    streams = _read_probe(probe_file)
    window = (t0, t1)
    late = device_late(device_log)
    missed = classify(commands, streams, window, late)
    print(f'## Hops: {minutes:g} min of tracking, {competitors} CPU-bound competitor(s), '
          f'load average {os.getloadavg()[0]:.2f} at the end; re-arms {rearms}\n')
    print('| stream | messages | interval p50 (ms) | p99 (ms) | max (ms) | gaps > 30 ms | '
          'gaps > 60 ms |')
    print('|---|---|---|---|---|---|---|')
    named = {'device commands': commands, **{f'probe: {k}': v for k, v in streams.items()}}
    for name, stream in named.items():
        d = _intervals(stream, window)
        if d.size == 0:
            print(f'| {name} | 0 | - | - | - | - | - |')
            continue
        print(f'| {name} | {d.size + 1} | {np.percentile(d, 50):.2f} | '
              f'{np.percentile(d, 99):.2f} | {d.max():.1f} | {int(np.sum(d > 30))} | '
              f'{int(np.sum(d > 60))} |')
    print('\n| missed period at (s into the run) | command gap (ms) | first silent stream |')
    print('|---|---|---|')
    for a, gap, where in missed:
        print(f'| {a - t0:.2f} | {gap * 1e3:.1f} | {where} |')
    counts = {k: sum(1 for _, _, w in missed if w == k) for k in ('device', *STREAMS, 'none')}
    in_run = [x for w, x in late if t0 <= w <= t1]
    print(f'\nvirtual device late loops (> 10 ms): {len(in_run)}'
          + (f', longest {max(in_run) * 1e3:.1f} ms' if in_run else ''))
    print(f'\nmissed periods: {len(missed)}; where the gap began: {counts}\n')


def main(argv=None) -> int:
    """Parse the arguments and run."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--minutes', type=float, default=5.0)
    parser.add_argument('--competitors', type=int, default=0)
    args = parser.parse_args(argv)
    root = Path(tempfile.mkdtemp(prefix='bench_hops_'))
    print(f'bench_hops: {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at '
          f'start; logs in {root}\n', flush=True)
    run(root, args.minutes, args.competitors)
    return 0


if __name__ == '__main__':
    sys.exit(main())
