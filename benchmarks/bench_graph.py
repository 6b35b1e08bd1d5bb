# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Real-time cost of the closed-loop graph per rclpy executor (issue "main job").

The graph of the main job's tracking phase runs as processes against the virtual
device: ``stim_bridge``, ``angle_filter``, ``wiener_pid`` and ``recorder`` (all
topics to an MCAP bag), with the reference alternating between 30 and 50 deg every
10 s. Each repetition runs the graph once with rclpy's EventsExecutor and once with
the SingleThreadedExecutor (``WRIST_FES_EXECUTOR``, wrist_fes/nodes/spinning.py),
alternating, so both see the same machine load. Measured over the tracking window:

* CPU of each process (% of one core, psutil) and their sum;
* control period as the device receives commands (mean, p99, max, missed > 30 ms);
* latency from the device emitting an IMU sample to the device receiving the
  command computed from it (p50, p99), on the device clock (wrist_fes.sim.realtime).

Medians over the repetitions, and the ratio events / single per figure.
Targets (issue "main job"): no missed period, latency p99 <= 5 ms, the whole graph
under 30 % of one core.

Run: ``.venv/bin/python benchmarks/bench_graph.py [--quick] [--reps N] [--seconds S]``
(``--quick``: 1 repetition of 20 s).
"""

import argparse
import os
from pathlib import Path
import statistics
import sys
import tempfile
import time

import _harness_path  # noqa: F401 (test/ on sys.path: the shared harness)
from harness.rig import GraphRig, S1_STEADY, TRACKING_CONTROL
import numpy as np

from wrist_fes.sim import realtime

KINDS = ('events', 'single')
NODES = ('stim_bridge', 'angle_filter', 'wiener_pid', 'recorder')
GRAPH = ('stim_bridge', 'angle_filter', 'wiener_pid')
REFERENCES = (30.0, 50.0)
TARGET_LATENCY_P99_MS = 5.0
TARGET_CPU_PCT = 30.0


def run_once(root: Path, kind: str, rep: int, seconds: float) -> dict[str, float]:
    """Run the graph with executor ``kind`` for ``seconds`` of tracking; return figures."""
    os.environ['WRIST_FES_EXECUTOR'] = kind
    rig = GraphRig.isolated(root / f'{kind}_{rep}', {**S1_STEADY, **TRACKING_CONTROL},
                            operator='bench_graph_operator')  # bench_safety's soak graph
    try:
        bag = rig.workdir / 'bag'
        rig.graph.start('recorder', ['recorder', '--ros-args', '-p', f'output:={bag}'])
        rig.graph.wait_for('recorder', 'recording', 30)
        rig.stimulate(reference=REFERENCES[0], steady=False)
        time.sleep(2.0)  # past the first rise and the recorder's start-up burst
        for name in NODES:
            rig.graph.sample_cpu(name)
        cpu0 = {name: dict(rig.graph.cpu[name]) for name in NODES}
        start_us = rig.log.update().last_t_us()
        end = time.monotonic() + seconds
        k = 1
        while time.monotonic() < end:
            rig.node.reference(REFERENCES[k % len(REFERENCES)])
            k += 1
            time.sleep(max(0.0, min(10.0, end - time.monotonic())))
        for name in NODES:
            rig.graph.sample_cpu(name)
        stop_us = rig.log.update().last_t_us()
        armed = rig.log.armed()
        rig.node.arm(False)
    finally:
        rig.graph.stop('recorder')
        rig.stop()
    out: dict[str, float] = {'armed_throughout': float(armed)}
    for name in NODES:
        c0, c1 = cpu0[name], rig.graph.cpu[name]
        out[f'cpu_{name}'] = 100.0 * (c1['cpu_s'] - c0['cpu_s']) / (c1['wall_s'] - c0['wall_s'])
    out['cpu_graph'] = sum(out[f'cpu_{n}'] for n in GRAPH)
    out['cpu_graph_recorder'] = out['cpu_graph'] + out['cpu_recorder']
    commands = np.asarray([t for t in rig.log.pw_command_t if start_us <= t <= stop_us])
    samples = np.asarray([t for t in rig.log.sample_t if start_us <= t <= stop_us])
    periods = realtime.period_stats(commands)
    latency = realtime.latency_stats(samples, commands)
    out.update({'period_mean_ms': periods.mean_s * 1e3, 'period_p99_ms': periods.p99_s * 1e3,
                'period_max_ms': periods.max_s * 1e3, 'missed': float(periods.missed),
                'periods': float(periods.count), 'latency_p50_ms': latency.p50_s * 1e3,
                'latency_p99_ms': latency.p99_s * 1e3})
    return out


ROWS = (('cpu_stim_bridge', 'CPU stim_bridge (% of one core)', 1),
        ('cpu_angle_filter', 'CPU angle_filter (%)', 1),
        ('cpu_wiener_pid', 'CPU wiener_pid (%)', 1),
        ('cpu_graph', 'CPU graph: bridge + filter + controller (%)', 1),
        ('cpu_recorder', 'CPU recorder (%)', 1),
        ('cpu_graph_recorder', 'CPU graph + recorder (%)', 1),
        ('period_mean_ms', 'control period mean (ms)', 2),
        ('period_p99_ms', 'control period p99 (ms)', 2),
        ('period_max_ms', 'control period max (ms)', 2),
        ('missed', 'missed periods (> 30 ms)', 0),
        ('periods', 'periods measured', 0),
        ('latency_p50_ms', 'latency sample -> command p50 (ms)', 2),
        ('latency_p99_ms', 'latency sample -> command p99 (ms)', 2))


def print_table(results: dict[str, list[dict[str, float]]], seconds: float) -> None:
    """Print medians per executor and their ratio (Markdown)."""
    reps = len(results['events'])
    print(f'## Closed-loop graph, {reps} repetition(s) x {seconds:g} s per executor, '
          'alternating; medians\n')
    print('| figure | EventsExecutor | SingleThreadedExecutor | events / single |')
    print('|---|---|---|---|')
    for key, label, digits in ROWS:
        med = {kind: statistics.median(r[key] for r in results[kind]) for kind in KINDS}
        ratio = med['events'] / med['single'] if med['single'] else float('nan')
        print(f'| {label} | {med["events"]:.{digits}f} | {med["single"]:.{digits}f} | '
              f'{ratio:.2f} |')
    armed = {kind: sum(r['armed_throughout'] for r in results[kind]) for kind in KINDS}
    print(f'\nStill armed at the end (no guard or watchdog trip): events {armed["events"]:.0f}'
          f'/{reps}, single {armed["single"]:.0f}/{reps}.')
    print(f'Targets: no missed period, latency p99 <= {TARGET_LATENCY_P99_MS:g} ms, graph '
          f'under {TARGET_CPU_PCT:g} % of one core.')


def main(argv=None) -> int:
    """Run the repetitions and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true', help='1 repetition of 20 s')
    parser.add_argument('--reps', type=int, default=None, help='repetitions (default 3)')
    parser.add_argument('--seconds', type=float, default=None,
                        help='tracking seconds per run (default 60)')
    args = parser.parse_args(argv)
    reps = args.reps or (1 if args.quick else 3)
    seconds = args.seconds or (20.0 if args.quick else 60.0)
    root = Path(tempfile.mkdtemp(prefix='bench_graph_'))
    print(f'bench_graph: {reps} repetition(s) x {seconds:g} s per executor; logs in {root}; '
          f'{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start\n',
          flush=True)
    results: dict[str, list[dict[str, float]]] = {kind: [] for kind in KINDS}
    for rep in range(reps):
        for kind in (KINDS if rep % 2 == 0 else tuple(reversed(KINDS))):
            results[kind].append(run_once(root, kind, rep, seconds))
            print(f'  rep {rep + 1} {kind}: graph CPU {results[kind][-1]["cpu_graph"]:.1f} %, '
                  f'latency p99 {results[kind][-1]["latency_p99_ms"]:.2f} ms', flush=True)
    print()
    print_table(results, seconds)
    return 0


if __name__ == '__main__':
    sys.exit(main())
