# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Calibration of the virtual subjects against the paper's Table 1, and simulation speed.

Runs the paper's ramp protocol (ramp_profile at 50 Hz, each pulse held 20 ms,
ten trials from rest with 30 s rest between them) on the TRUE angle of each
virtual subject and prints mean +- sd beside Table 1 with the % difference.
Then times the person alone, the rig (person + MPU6050) and the full device
model (firmware + rig, armed, commanded every 20 ms) and prints their median
speed as multiples of real time.

Run: ``.venv/bin/python benchmarks/bench_virtual_subject.py [--quick] [--seed N]``.
"""

import argparse
from collections.abc import Callable
import statistics
import time

from wrist_fes.identification.characteristics import ramp_characteristics, summarize
from wrist_fes.identification.ramp import run_ramp_trials
from wrist_fes.protocol.v1 import Arm, encode_frame, SetPulseWidth
from wrist_fes.sim.device_model import VirtualStimulator
from wrist_fes.sim.physiology import SUBJECTS, VirtualWrist
from wrist_fes.sim.rig import VirtualRig

TABLE_1 = {  # docs/paper.md, Table 1
    'S1': (64.5, 2.48, 153.0, 277.0),
    'S2': (60.91, 2.14, 164.0, 271.0),
}
NAMES = ('max flexion (deg)', 'rise time (s)', 'pw_thresh (us)', 'saturation from (us)')


def calibration_table(trials: int, seed: int) -> list[str]:
    """Return the Markdown rows of the Table 1 comparison."""
    rows = ['| subject | characteristic | ours (mean +- sd) | paper | difference |',
            '|---|---|---|---|---|']
    for code, paper in TABLE_1.items():
        records = run_ramp_trials(VirtualWrist(SUBJECTS[code], seed), trials=trials,
                                  rest_s=30.0)
        summary = summarize([ramp_characteristics(r.t_s, r.pw_us, r.angle_deg)
                             for r in records])
        for name, (mean, sd), ref in zip(NAMES, summary.values(), paper):
            rows.append(f'| {code} | {name} | {mean:.2f} +- {sd:.2f} | {ref:g} | '
                        f'{100.0 * (mean - ref) / ref:+.1f} % |')
    return rows


def _person(seconds: float) -> None:
    wrist = VirtualWrist(SUBJECTS['S1'], 0)
    for _ in range(int(seconds * 50)):
        wrist.step(200.0, 0.01)
        wrist.step(200.0, 0.01)


def _rig(seconds: float) -> None:
    rig = VirtualRig('S1', 0)
    for _ in range(int(seconds * 50)):
        rig.pulse(200.0)


def _device(seconds: float) -> None:
    device = VirtualStimulator('S1', 0)
    device.receive(encode_frame(Arm(True), 0))
    for k in range(int(seconds * 50)):
        device.receive(encode_frame(SetPulseWidth(200), k + 1))
        device.advance_to(device.t_us + 20000)


def speed_table(seconds: float, repeats: int) -> list[str]:
    """Return the Markdown rows of the simulation-speed comparison (median of repeats)."""
    cases: list[tuple] = [('VirtualWrist (person only)', _person),
                          ('VirtualRig (person + MPU6050)', _rig),
                          ('VirtualStimulator (firmware + rig, wire bytes)', _device)]
    rows = ['| simulation | simulated s per run | median wall s | x real time |',
            '|---|---|---|---|']
    for name, fn in cases:
        runs = [_timed(fn, seconds) for _ in range(repeats)]
        wall = statistics.median(runs)
        rows.append(f'| {name} | {seconds:g} | {wall:.3f} | {seconds / wall:.0f} |')
    return rows


def _timed(fn: Callable[[float], None], seconds: float) -> float:
    start = time.perf_counter()
    fn(seconds)
    return time.perf_counter() - start


def main() -> None:
    """Print both tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true', help='3 trials, short speed runs')
    parser.add_argument('--seed', type=int, default=0, help='seed of the virtual subjects')
    args = parser.parse_args()
    trials, seconds, repeats = (3, 5.0, 3) if args.quick else (10, 30.0, 5)
    print(f'## Virtual subjects vs Table 1 ({trials} ramp trials, 30 s rest, seed {args.seed}, '
          'true angle)\n')
    print('\n'.join(calibration_table(trials, args.seed)))
    print(f'\n## Simulation speed (median of {repeats} runs)\n')
    print('\n'.join(speed_table(seconds, repeats)))


if __name__ == '__main__':
    main()
