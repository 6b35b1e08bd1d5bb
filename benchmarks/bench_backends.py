# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The stimulator backends side by side: protocol v1, RehaStim2 and P24, same virtual subject.

For each backend the closed-loop graph (virtual device, ``stim_bridge``,
``angle_filter``, ``wiener_pid``, all processes) tracks steps alternating between
30 and 50 deg every 10 s on the virtual S1, with the soak's control law. Measured
on the device's event log (device clock):

* command-to-delivery latency: from the device receiving a pulse-width command to
  the first pulse that carries it (p50 / p99). Protocol v1 applies a command from
  the next pulse; a RehaStim2 executes it 10-24 ms after it arrives and the channel
  list uses it from the next main interval; a P24 applies an Ml_update when it
  arrives and uses it from the wrist channel's next pulse;
* updates dropped: commands overwritten before any pulse carried them;
* control latency: IMU sample emitted -> the command computed from it received by
  the device (p50 / p99), and missed control periods (> 30 ms);
* tracking on the true angle per 10 s step (30 -> 50 -> 30 ... deg): settling (5 %),
  overshoot, steady-state RMSE (last 5 s), medians per reference over the steps without
  a trip; a host stall that trips a watchdog or guard is re-armed as an operator would
  (counted).

Backends alternate within each repetition, so all see the same machine load.
Run: ``.venv/bin/python benchmarks/bench_backends.py [--seconds S] [--reps N]
[--backends protocol_v1,p24]`` (defaults: 120 s of tracking per backend, 1 repetition,
every backend; p24 needs science-mode-4).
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

from wrist_fes.control import tracking
from wrist_fes.sim import realtime

BACKENDS = ('protocol_v1', 'rehastim2', 'p24')
NAMES = {'protocol_v1': 'protocol v1', 'rehastim2': 'RehaStim2', 'p24': 'P24'}
REFERENCES = (30.0, 50.0)
STEP_S = 10.0


def delivery_v1(events: dict[str, list[dict]], window: tuple) -> tuple:
    """Return (latencies us, dropped, commands) for protocol v1 in ``window``."""
    commands = sorted((int(e['t_us']), e['value']) for e in events.get('command', [])
                      if e.get('msg') == 'SET_PULSE_WIDTH' and window[0] <= e['t_us'] <= window[1])
    pulses = np.asarray(sorted(int(e['t_us']) for e in events.get('pulse', [])))
    latencies, dropped = [], 0
    for k, (t, _) in enumerate(commands):
        i = np.searchsorted(pulses, t, side='left')
        if i >= pulses.size:
            continue
        if k + 1 < len(commands) and commands[k + 1][0] <= pulses[i]:
            dropped += 1  # the next command arrived before this one reached a pulse
            continue
        latencies.append(int(pulses[i]) - t)
    return latencies, dropped, len(commands)


def delivery_updates(events: dict[str, list[dict]], window: tuple) -> tuple:
    """Return (latencies us, dropped, updates) for the RehaStim2 or the P24 in ``window``."""
    applied = [e for e in events.get('command', []) if e.get('msg') == 'APPLIED'
               and window[0] <= e['received_us'] <= window[1]]
    first_pulse: dict[int, int] = {}
    for e in events.get('pulse', []):
        first_pulse.setdefault(int(e.get('update', -1)), int(e['t_us']))
    dropped_ids = {int(e['update']) for e in events.get('dropped', [])}
    latencies = [first_pulse[int(e['update'])] - int(e['received_us']) for e in applied
                 if int(e['update']) in first_pulse and int(e['update']) not in dropped_ids]
    dropped = sum(1 for e in applied if int(e['update']) in dropped_ids)
    return latencies, dropped, len(applied)


def run_once(root: Path, backend: str, rep: int, seconds: float) -> dict[str, float]:
    """Track for ``seconds`` through ``backend``; return the figures."""
    rig = GraphRig.isolated(root / f'{backend}_{rep}', {**S1_STEADY, **TRACKING_CONTROL},
                            device=backend, operator='bench_backends_operator')
    refs = []
    rearms = 0
    try:
        rig.stimulate(reference=REFERENCES[0], steady=False)
        time.sleep(3.0)
        start_us = rig.log.update().last_t_us()
        end = time.monotonic() + seconds
        k = 1
        while time.monotonic() < end:
            value = REFERENCES[k % len(REFERENCES)]
            if not rig.log.armed():  # a host stall tripped a watchdog: re-arm, as an operator
                rearms += 1
                rig.stimulate(reference=value, steady=False)
            refs.append((rig.clock.earliest(time.monotonic()), value))
            rig.node.reference(value)
            k += 1
            time.sleep(max(0.0, min(STEP_S, end - time.monotonic())))
        stop_us = rig.log.update().last_t_us()
        armed = rig.log.armed()
        rig.node.arm(False)
    finally:
        rig.stop()
    events = realtime.read_event_log(rig.log.path)
    window = (start_us, stop_us)
    delivery = delivery_v1 if backend == 'protocol_v1' else delivery_updates
    latencies, dropped, updates = delivery(events, window)
    commands = realtime.command_times_us(events, window)
    samples = realtime.sample_times_us(events, window)
    periods = realtime.period_stats(commands)
    control = realtime.latency_stats(samples, commands)
    out = {'armed_at_end': float(armed), 'rearms': float(rearms), 'updates': float(updates),
           'dropped': float(dropped), 'dropped_pct': 100.0 * dropped / max(updates, 1),
           'delivery_p50_ms': float(np.percentile(latencies, 50)) / 1e3 if latencies else np.nan,
           'delivery_p99_ms': float(np.percentile(latencies, 99)) / 1e3 if latencies else np.nan,
           'control_p50_ms': control.p50_s * 1e3, 'control_p99_ms': control.p99_s * 1e3,
           'missed': float(periods.missed), 'periods': float(periods.count)}
    out.update(_tracking(events, refs, window))
    return out


def _tracking(events: dict[str, list[dict]], refs: list, window: tuple) -> dict[str, float]:
    samples = [e for e in events.get('sample', []) if window[0] <= e['t_us'] <= window[1]]
    t = np.asarray([e['t_us'] for e in samples]) * 1e-6
    angle = np.asarray([e['true_angle_deg'] for e in samples])
    ref_t = np.asarray([r[0] for r in refs]) * 1e-6
    trials = tracking.find_tracking_trials(ref_t, [r[1] for r in refs], t, angle, STEP_S)
    offs = [e['t_us'] * 1e-6 for e in events.get('state', []) if e['state'] == 'DISARMED']
    trials = [tr for tr in trials  # only steps stimulated throughout (no trip inside)
              if not any(tr.start_s <= x <= tr.start_s + STEP_S for x in offs)]
    out: dict[str, float] = {}
    for ref in REFERENCES:
        metrics = [tracking.trial_metrics(tr.t_s, tr.reference_deg, tr.angle_deg,
                                          step_time_s=0.0, start_deg=tr.start_deg)
                   for tr in trials if tr.complete and tr.reference_deg == ref]
        for key in ('settling_time_s', 'overshoot_pct', 'ss_rmse_deg'):
            values = [getattr(m, key) for m in metrics if np.isfinite(getattr(m, key))]
            out[f'{key}_{ref:g}'] = statistics.median(values) if values else np.nan
        out[f'trials_{ref:g}'] = float(len(metrics))
    return out


ROWS = (('delivery_p50_ms', 'command -> delivery p50 (ms)', 2),
        ('delivery_p99_ms', 'command -> delivery p99 (ms)', 2),
        ('updates', 'commands received', 0),
        ('dropped', 'commands dropped (overwritten before a pulse)', 0),
        ('dropped_pct', 'commands dropped (%)', 1),
        ('control_p50_ms', 'IMU sample -> command at the device p50 (ms)', 2),
        ('control_p99_ms', 'IMU sample -> command at the device p99 (ms)', 2),
        ('missed', 'missed control periods (> 30 ms)', 0),
        ('rearms', 'watchdog/guard trips re-armed (host stalls)', 0),
        ('periods', 'control periods measured', 0),
        ('settling_time_s_30', '30 deg: settling 5 % (s)', 2),
        ('overshoot_pct_30', '30 deg: overshoot (%)', 2),
        ('ss_rmse_deg_30', '30 deg: steady-state RMSE (deg)', 3),
        ('settling_time_s_50', '50 deg: settling 5 % (s)', 2),
        ('overshoot_pct_50', '50 deg: overshoot (%)', 2),
        ('ss_rmse_deg_50', '50 deg: steady-state RMSE (deg)', 3),
        ('trials_30', '30 deg trials', 0),
        ('trials_50', '50 deg trials', 0))


def print_table(results: dict[str, list[dict[str, float]]], seconds: float) -> None:
    """Print medians per backend and each backend's ratio to protocol v1 (Markdown)."""
    backends = list(results)
    reps = len(results[backends[0]])
    others = [b for b in backends if b != 'protocol_v1' and 'protocol_v1' in results]
    print(f'## Backends, {reps} repetition(s) x {seconds:g} s of tracking each, alternating; '
          'medians\n')
    print('| figure | ' + ' | '.join(NAMES[b] for b in backends) + ''.join(
        f' | {NAMES[b]} / v1' for b in others) + ' |')
    print('|---|' + '---|' * (len(backends) + len(others)))
    for key, label, digits in ROWS:
        med = {b: statistics.median(r[key] for r in results[b]) for b in backends}
        cells = [f'{med[b]:.{digits}f}' for b in backends]
        for b in others:
            v1, value = med['protocol_v1'], med[b]
            cells.append(f'{value / v1:.2f}' if v1 and np.isfinite(v1) and np.isfinite(value)
                         else '-')
        print(f'| {label} | ' + ' | '.join(cells) + ' |')
    print('\nTracking: medians over the 10 s steps stimulated throughout (a step with a trip '
          'is left out; the trial counts say how many remained).')


def main(argv=None) -> int:
    """Run the backends and print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--seconds', type=float, default=120.0,
                        help='tracking seconds per backend and repetition (default 120)')
    parser.add_argument('--reps', type=int, default=1, help='repetitions (default 1)')
    parser.add_argument('--backends', default=','.join(BACKENDS),
                        help='comma-separated backends (default: all of ' + ', '.join(BACKENDS)
                        + ')')
    args = parser.parse_args(argv)
    chosen = tuple(b.strip() for b in args.backends.split(',') if b.strip())
    unknown = [b for b in chosen if b not in BACKENDS]
    if unknown or not chosen:
        parser.error(f'--backends {args.backends!r}: allowed ' + ', '.join(BACKENDS))
    root = Path(tempfile.mkdtemp(prefix='bench_backends_'))
    print(f'bench_backends: {args.reps} repetition(s) x {args.seconds:g} s per backend; logs '
          f'in {root}; {os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f} at start\n',
          flush=True)
    results: dict[str, list[dict[str, float]]] = {b: [] for b in chosen}
    for rep in range(args.reps):
        for backend in (chosen if rep % 2 == 0 else tuple(reversed(chosen))):
            results[backend].append(run_once(root, backend, rep, args.seconds))
            r = results[backend][-1]
            print(f'  rep {rep + 1} {backend}: delivery p50 {r["delivery_p50_ms"]:.1f} ms, '
                  f'dropped {r["dropped"]:.0f}, missed {r["missed"]:.0f}', flush=True)
    print()
    print_table(results, args.seconds)
    print(f'\nload average at the end: {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
