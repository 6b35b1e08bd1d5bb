# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Identification benchmark: held-out % best fit (Eq. 3) and fit time per structure.

For each virtual subject (S1, S2) one identification session is simulated the
way the node records it: ten ramps (wrist_fes.identification.ramp.ramp_profile, 0 -> 350
-> 0 us in 1 us steps at 50 Hz) with 30 s of rest, on
``wrist_fes.sim.rig.VirtualRig``; the IMU samples go through the paper's
complementary filter (wrist_fes.estimation.complementary, calibrated at rest first),
so the fit sees the angle the node publishes. Trials are cut with
``find_trials`` and every structure is fitted on the same seeded 8/2 splits.

Printed (Markdown): held-out % best fit per iteration (mean +- sd over its two
validation trials), the mean +- sd over the three iterations, the fit time of
one fit on all ten trials (median of repeats), the kept structure, and the
paper's Table 3 values beside; the time of one wiener1 fit on eight ramps of the
paper's S2 model (the fit alone, no rig); then the same fit on the true angle (no
IMU) for comparison, and the targets (kept held-out >= 90 %, fit time < 2 s).

Run: ``.venv/bin/python benchmarks/bench_identification.py [--quick] [--seed N]``.
"""

import argparse
import os
import statistics
import sys
import time

import numpy as np

from wrist_fes.estimation.complementary import FilterConfig, FilterState, update
from wrist_fes.estimation.rest import apply_calibration, BiasCalibrator
from wrist_fes.identification.fit import DEFAULT_STRUCTURES, fit_structure, identify
from wrist_fes.identification.fit import PAPER_BEST_FIT_PERCENT
from wrist_fes.identification.ramp import ramp_profile
from wrist_fes.identification.results import IdentificationReport
from wrist_fes.identification.trials import find_trials, Trial
from wrist_fes.model.wiener import WienerModel
from wrist_fes.paper import TABLE3
from wrist_fes.sim.rig import SAMPLE_PERIOD_US, VirtualRig

SUBJECTS = ('S1', 'S2')
TARGET_PERCENT = 90.0
TARGET_FIT_S = 2.0


def record_session(subject: str, seed: int, trials: int, rest_s: float
                   ) -> tuple[list[Trial], list[Trial]]:
    """
    Simulate one ramp session; return trials on the filtered and on the true angle.

    The pulse width is stamped at the start of each 20 ms period, the angle at each
    10 ms IMU sample (rig clock, s).
    """
    rig = VirtualRig(subject, seed)
    # The rig's MPU6050 model has zero-g offsets and noise that put | |a| - 1 g | above the
    # default 0.05 g rest threshold for most seeds; 0.15 g accepts a still wrist.
    config = FilterConfig(rest_accel_threshold_g=0.15)
    calibrator = BiasCalibrator(config, 2.0)
    state = FilterState()
    pw_t: list[float] = []
    pw_v: list[float] = []
    ang_t: list[float] = []
    ang_v: list[float] = []
    true_v: list[float] = []
    for _ in range(30):  # rest until the calibration accepts (the wrist settles first)
        for reading in rig.rest(1.0):
            calibrator.add(reading)
            state, _ = update(config, state, reading)
        result = calibrator.evaluate()
        if result.ok:
            break
    else:
        raise RuntimeError(f'rest calibration refused for 30 s: {result.reason}')
    state = apply_calibration(state, result)
    true_rest = rig.true_angle_deg

    def period(pw: float) -> None:
        nonlocal state
        pw_t.append(rig.t_s)
        pw_v.append(pw)
        for _ in range(2):
            rig.advance_us(SAMPLE_PERIOD_US, pw)
            state, out = update(config, state, rig.sample())
            if out.valid:
                ang_t.append(out.t_s)
                ang_v.append(out.angle_deg)
                true_v.append(rig.true_angle_deg - true_rest)

    profile = ramp_profile()
    rest_periods = int(round(rest_s * 50))
    for _ in range(trials):
        for _ in range(rest_periods):
            period(0.0)
        for pw in profile:
            period(float(pw))
    for _ in range(rest_periods):
        period(0.0)
    filtered = find_trials(pw_t, pw_v, ang_t, ang_v)
    true = find_trials(pw_t, pw_v, ang_t, true_v)
    return filtered, true


def fit_times(trials: list[Trial], repeats: int) -> dict[str, tuple[float, float]]:
    """Return (wall, CPU) median times (s) of one fit of each structure on all usable trials."""
    out = {}
    for name in DEFAULT_STRUCTURES:
        wall, cpu = [], []
        for _ in range(repeats):
            start, start_cpu = time.perf_counter(), time.process_time()
            fit_structure(name, trials)
            wall.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
        out[name] = (statistics.median(wall), statistics.median(cpu))
    return out


def model_fit_times(repeats: int) -> dict[str, tuple[float, float]]:
    """
    Return (wall, CPU) median times (s) of one wiener1 fit on eight trials of the paper model.

    The trials are the paper's S2 Wiener model (Eq. 1-2) driven by the ramp, with 0.5 deg
    of white noise (seed 4): no rig and no filter, so the figure is the fit alone.
    """
    model = WienerModel.paper('S2')
    rng = np.random.default_rng(4)
    pw = np.concatenate([np.zeros(50), ramp_profile(350.0, 2.0), np.zeros(200)])
    t = np.arange(pw.size) * 0.02
    y = model.simulate(pw)
    trials = [Trial(f'trial{i + 1:02d}', t, pw, y + rng.normal(0.0, 0.5, pw.size))
              for i in range(8)]
    wall, cpu = [], []
    for _ in range(repeats):
        start, start_cpu = time.perf_counter(), time.process_time()
        fit_structure('wiener1', trials)
        wall.append(time.perf_counter() - start)
        cpu.append(time.process_time() - start_cpu)
    return {'wiener1': (statistics.median(wall), statistics.median(cpu))}


def _cell(mean: float, sd: float) -> str:
    return f'{mean:.2f} +- {sd:.2f}'


def print_tables(reports: dict[str, IdentificationReport],
                 true_reports: dict[str, IdentificationReport],
                 times: dict[str, dict[str, tuple[float, float]]],
                 args: argparse.Namespace) -> bool:
    """Print the Markdown tables; return True if the targets are met."""
    n_it = len(next(iter(reports.values())).structures[0].iterations)
    print(f'## Identification on the virtual subjects (seed {args.seed}, '
          f'{args.trials} ramps, {args.rest:g} s rest, complementary-filter angle)\n')
    heads = []
    for code in reports:
        heads += [f'{code} it{i + 1}' for i in range(n_it)] + [f'{code} held-out']
    print('| structure | ' + ' | '.join(heads) + ' |')
    print('|---' * (len(heads) + 1) + '|')
    for name in DEFAULT_STRUCTURES:
        cells = []
        for code, report in reports.items():
            result = report.structure(name)
            cells += [_cell(it.mean_percent, it.sd_percent) for it in result.iterations]
            mark = ' (kept)' if report.kept == name else ''
            cells += [_cell(*result.held_out) + mark]
        print(f'| {name} | ' + ' | '.join(cells) + ' |')
    paper = []
    for code in reports:
        paper += [_cell(*TABLE3[code][i]) for i in range(n_it)]
        paper += [f'{PAPER_BEST_FIT_PERCENT[code]:.2f} (chosen iteration)']
    print('| paper, Table 3 | ' + ' | '.join(paper) + ' |')
    print('\nit<k>: mean +- sd of the % best fit on the two validation trials of iteration k;'
          ' held-out: mean +- sd of the three iteration means.\n')
    print(f'## Fit time: one fit on all usable trials (s), median of {args.repeats}\n')
    print('| structure | ' + ' | '.join(f'{c} wall | {c} CPU' for c in reports) + ' |')
    print('|---' * (2 * len(reports) + 1) + '|')
    for name in DEFAULT_STRUCTURES:
        cells = [f'{times[c][name][0]:.3f} | {times[c][name][1]:.3f}' for c in reports]
        print(f'| {name} | ' + ' | '.join(cells) + ' |')
    model_wall, model_cpu = times['model']['wiener1']
    print(f'\n## Fit time of the fit alone: wiener1 on 8 ramps of the paper S2 model '
          f'(0.5 deg noise, no rig), median of {max(args.repeats, 3)}\n')
    print(f'| structure | wall (s) | CPU (s) |\n|---|---|---|\n'
          f'| wiener1 | {model_wall:.3f} | {model_cpu:.3f} |')
    print(f'\nwall: perf_counter; CPU: process_time of this process (load average '
          f'{os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs at the end).\n')
    print('## Kept model: filtered angle vs true angle (same trials, same splits)\n')
    print('| subject | kept | held-out, filtered angle | held-out, true angle | '
          'best iteration (filtered) |')
    print('|---|---|---|---|---|')
    ok = True
    for code, report in reports.items():
        kept = report.kept_result
        true_kept = true_reports[code].structure(kept.name)
        print(f'| {code} | {kept.name} | {_cell(*kept.held_out)} | '
              f'{_cell(*true_kept.held_out)} | {kept.best.iteration}: '
              f'{_cell(kept.best.mean_percent, kept.best.sd_percent)} |')
        ok &= kept.held_out[0] >= TARGET_PERCENT
    slowest = max(t[0] for code in reports for t in times[code].values())
    slowest_cpu = max(t[1] for code in reports for t in times[code].values())
    ok_time = slowest < TARGET_FIT_S
    print('\n## Targets\n')
    print('| target | measured | met |')
    print('|---|---|---|')
    worst = min(r.kept_result.held_out[0] for r in reports.values())
    print(f'| kept held-out >= {TARGET_PERCENT:g} % on S1 and S2 | lowest {worst:.2f} % | '
          f'{"yes" if ok else "no"} |')
    print(f'| fit time < {TARGET_FIT_S:g} s per structure (10 trials) | slowest {slowest:.3f} s '
          f'wall, {slowest_cpu:.3f} s CPU | {"yes" if ok_time else "no"} (wall) |')
    ok_model = model_wall < TARGET_FIT_S
    print(f'| wiener1 fit < {TARGET_FIT_S:g} s on 8 paper-model trials | {model_wall:.3f} s wall, '
          f'{model_cpu:.3f} s CPU | {"yes" if ok_model else "no"} (wall) |')
    return ok and ok_time and ok_model


def main() -> int:
    """Run the benchmark; return 0 if the targets are met, 1 otherwise."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true',
                        help='short run: 10 s rest between ramps, one timing repeat')
    parser.add_argument('--seed', type=int, default=0, help='seed of the rig and the splits')
    args = parser.parse_args()
    args.trials = 10
    args.rest = 10.0 if args.quick else 30.0
    args.repeats = 1 if args.quick else 3
    reports, true_reports, times = {}, {}, {}
    for code in SUBJECTS:
        filtered, true = record_session(code, args.seed, args.trials, args.rest)
        reports[code] = identify(filtered, seed=args.seed)
        true_reports[code] = identify(true, seed=args.seed,
                                      structures=(reports[code].kept,))
        times[code] = fit_times([t for t in filtered if t.usable], args.repeats)
    times['model'] = model_fit_times(max(args.repeats, 3))
    return 0 if print_tables(reports, true_reports, times, args) else 1


if __name__ == '__main__':
    np.seterr(all='ignore')
    sys.exit(main())
