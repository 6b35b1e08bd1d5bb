# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Benchmark of the stimulator link (issue "Stimulator/IMU link").

1. Decode throughput of the protocol code (frames/s), clean and fuzzed streams.
2. Over 60 s (``--quick``: 10 s) against the virtual device, bridge as a process:
   published IMU rate, frames lost and bad, stamp jitter, bridge CPU %.

Run: ``.venv/bin/python benchmarks/bench_link.py [--quick]``
"""

import argparse
from pathlib import Path
import random
import statistics
import sys
import tempfile
import time

import _harness_path  # noqa: F401 (test/ on sys.path: the shared harness)
from harness.devices import PROTOCOL_V1
from harness.processes import isolated_graph
import numpy as np

from wrist_fes.protocol import v1 as p


def _corpus(n_frames: int, garbage_fraction: float, flip_rate: float, seed: int) -> bytes:
    rng = random.Random(seed)
    out = bytearray()
    for i in range(n_frames):
        frame = bytearray(p.encode_frame(p.Sample(i * 10_000, 120, -35, 16370, 3, -157, 12,
                                                  i % 351, 1), i))
        if flip_rate and rng.random() < flip_rate:
            index = rng.randrange(len(frame) - 1)
            frame[index] ^= 1 << rng.randrange(8)
        out += frame
        if garbage_fraction:
            out += bytes(rng.randrange(256) for _ in range(
                int(len(frame) * garbage_fraction / (1 - garbage_fraction) + rng.random())))
    return bytes(out)


def decode_throughput(repeats: int = 5, n_frames: int = 20_000):
    """Return rows: (stream, frames/s median, ok, bad)."""
    rows = []
    cases = [('clean', 0.0, 0.0), ('10 % garbage bytes', 0.10, 0.0),
             ('10 % garbage + 5 % bit-flipped frames', 0.10, 0.05)]
    for name, garbage, flips in cases:
        data = _corpus(n_frames, garbage, flips, seed=1)
        rates = []
        for _ in range(repeats):
            decoder = p.StreamDecoder()
            start = time.perf_counter()
            for i in range(0, len(data), 4096):
                decoder.feed(data[i:i + 4096])
            rates.append(n_frames / (time.perf_counter() - start))
        rows.append((name, statistics.median(rates), decoder.ok, decoder.bad))
    return rows


def live(seconds: float):
    """Run the virtual device + bridge; return measured figures."""
    import rclpy
    from rclpy.qos import qos_profile_sensor_data
    from sensor_msgs.msg import Imu
    from diagnostic_msgs.msg import DiagnosticArray

    tmp = Path(tempfile.mkdtemp(prefix='bench_link_'))
    graph = isolated_graph(tmp)
    link = tmp / 'tty'
    graph.start('virtual_device', PROTOCOL_V1.device_argv(link))
    graph.wait_for('virtual_device', PROTOCOL_V1.device_ready, 30)
    from wrist_fes.storage.subject import write_stimulation
    stimulation = write_stimulation(tmp / 'stimulation.yaml', {
        'stimulation.amplitude_ma': 25.0, 'stimulation.frequency_hz': 50.0,
        'stimulation.pw_max_us': 350.0})
    graph.start('stim_bridge', ['stim_bridge', '--ros-args', '--params-file', str(stimulation),
                                *PROTOCOL_V1.bridge_ros_args(link)])
    graph.wait_for('stim_bridge', PROTOCOL_V1.bridge_ready, 30)
    rclpy.init()
    node = rclpy.create_node('bench_link')
    stamps, arrivals, diags = [], [], []
    node.create_subscription(Imu, 'imu/data_raw', lambda m: (
        stamps.append(m.header.stamp.sec + m.header.stamp.nanosec * 1e-9),
        arrivals.append(time.monotonic())), qos_profile_sensor_data)
    node.create_subscription(DiagnosticArray, 'diagnostics', diags.append, 10)
    try:
        warm = time.monotonic() + 2.0
        while time.monotonic() < warm:
            rclpy.spin_once(node, timeout_sec=0.05)
        stamps.clear()
        arrivals.clear()
        graph.sample_cpu('stim_bridge')
        cpu0 = graph.cpu['stim_bridge']
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        graph.sample_cpu('stim_bridge')
        cpu1 = graph.cpu['stim_bridge']
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        graph.stop_all(['stim_bridge', 'virtual_device'])
    values = {kv.key: kv.value for kv in diags[-1].status[0].values} if diags else {}
    stamp_steps = np.diff(stamps)
    arrival_steps = np.diff(arrivals)
    cpu_pct = 100 * (cpu1['cpu_s'] - cpu0['cpu_s']) / (cpu1['wall_s'] - cpu0['wall_s'])
    return {
        'messages': len(stamps),
        'rate_hz': (len(stamps) - 1) / (stamps[-1] - stamps[0]),
        'rate_hz_host': (len(arrivals) - 1) / (arrivals[-1] - arrivals[0]),
        'stamp_jitter_us': float(np.std(stamp_steps) * 1e6),
        'stamp_max_dev_us': float(np.max(np.abs(stamp_steps - 0.01)) * 1e6),
        'arrival_jitter_ms': float(np.std(arrival_steps) * 1e3),
        'arrival_p99_ms': float(np.percentile(arrival_steps, 99) * 1e3),
        'frames_lost': values.get('frames_lost', '?'), 'frames_bad': values.get('frames_bad', '?'),
        'bridge_cpu_pct': cpu_pct,
    }


def main(argv=None) -> int:
    """Print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true', help='10 s live run, fewer repeats')
    args = parser.parse_args(argv)
    print('## Protocol decode throughput (StreamDecoder.feed, 4 KiB chunks, median of 5)\n')
    print('| stream | frames/s | ok | bad |\n|---|---|---|---|')
    for name, rate, ok, bad in decode_throughput(3 if args.quick else 5):
        print(f'| {name} | {rate:,.0f} | {ok} | {bad} |')
    seconds = 10.0 if args.quick else 60.0
    result = live(seconds)
    print(f'\n## Virtual device + stim_bridge, {seconds:.0f} s\n')
    print('| figure | measured | target |\n|---|---|---|')
    print(f"| IMU messages | {result['messages']} | - |")
    print(f"| published IMU rate (stamps) | {result['rate_hz']:.3f} Hz | 100.0 Hz +- 0.5 % |")
    print(f"| IMU rate at the subscriber (host clock) | {result['rate_hz_host']:.3f} Hz | - |")
    print(f"| frames lost (bridge diagnostics) | {result['frames_lost']} | 0 |")
    print(f"| frames bad (bridge diagnostics) | {result['frames_bad']} | 0 |")
    print(f"| stamp jitter (sd of intervals) | {result['stamp_jitter_us']:.2f} us | - |")
    print(f"| stamp max deviation from 10 ms | {result['stamp_max_dev_us']:.2f} us | - |")
    print(f"| arrival jitter (sd), p99 interval | {result['arrival_jitter_ms']:.2f} ms, "
          f"{result['arrival_p99_ms']:.2f} ms | - |")
    print(f"| bridge CPU | {result['bridge_cpu_pct']:.1f} % of one core | - |")
    return 0


if __name__ == '__main__':
    sys.exit(main())
