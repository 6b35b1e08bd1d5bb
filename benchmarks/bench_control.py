# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Control benchmark: the tuned Wiener-inverse PID on the paper's models and on the virtual S1/S2.

Part 1, the paper's own models (Table 2 of docs/paper.md exactly, no noise): the
gains are tuned on each model (wrist_fes.control.tuner, nominal: the model alone,
unconstrained, as the paper did) and the 10 s steps to 30 and 50 deg are measured on the same
model, beside the paper's Table 5 and the time-optimal bound (full stimulation
until the 5 % band; no controller can settle sooner). The controller is
saturated at the hard 350 us (the bound's limit) and, in a second row, at the
subject's pw_max (Table 1's saturation pulse width) with its own bound.
Target: settling <= 1.2 x the 350 us bound and overshoot <= 1 % at 30 and 50 deg.

Part 2, the virtual persons (wrist_fes.sim.rig.VirtualRig: delay, fatigue,
trial-to-trial variation, noise, the MPU6050; the complementary filter in the
loop): a ramp identification session is simulated and fitted
(wrist_fes.identification.fit, the kept structure), the controllers are tuned
on the identified model as ``wrist-fes tune`` tunes them (its plants,
:func:`wrist_fes.cli.tune.plants_for`: muscle-like surrogates, and its
constraints: overshoot and robustness margins over the surrogates and the prior
corners; ``--no-margins``: unconstrained on the surrogates, the pipeline before
the margins), then run on a fresh person of the
same subject (seed + 1): 5 trials x 10 s per reference (30 deg first, then 50
deg), 0 us and 10 s rest between trials, a controller reset at each trial (the
node resets on disarm). Controllers: the Wiener-inverse PID with feedforward (the
node's default), the same without feedforward but with a tuned dead-zone offset
(``control.offset_us``), a plain PID on degrees without the inverse with a tuned
offset, and the plain PID without the offset. ``wrist-fes tune`` (``--mode auto``)
compares the first three and keeps the lowest tuning cost; that choice is marked.
Metrics on the filtered angle (what ``wrist-fes metrics`` reads from a bag): mean +-
sd per reference, beside the paper's Table 4.
Target, for the kept law: steady-state RMSE <= 0.5 deg, overshoot <= 3 %,
settling <= 1.5 s at both angles and both subjects.

Every steady-state RMSE is over the last 5 s of each 10 s trial.

Run: ``.venv/bin/python benchmarks/bench_control.py [--quick] [--seed N]``.
"""

import argparse
from dataclasses import dataclass, replace
import math
import statistics
import sys
import time

from bench_identification import record_session  # the same simulated session
import numpy as np

from wrist_fes.cli.tune import plants_for, SETPOINT_WEIGHT
from wrist_fes.control.plants import NOMINAL, PlantVariant
from wrist_fes.control.tracking import ReferenceSummary, SS_NOTE, summarize_by_reference
from wrist_fes.control.tracking import TrackingMetrics, trial_metrics
from wrist_fes.control.tuner import DEFAULT_CONSTRAINTS, time_optimal_settling_s, tune
from wrist_fes.control.tuner import TuneResult
from wrist_fes.control.wiener_pid import WienerPid, WienerPidConfig
from wrist_fes.estimation.complementary import FilterConfig, FilterState, update
from wrist_fes.estimation.rest import apply_calibration, BiasCalibrator
from wrist_fes.identification.export import subject_values
from wrist_fes.identification.fit import identify
from wrist_fes.model.wiener import PW_HARD_MAX_US, WienerModel
from wrist_fes.paper import TABLE4, TABLE5
from wrist_fes.sim.rig import VirtualRig
from wrist_fes.storage.subject import paper_subject, Subject, validate

SUBJECTS = ('S1', 'S2')
REFERENCES = (30.0, 50.0)
DT = 0.02
TRIAL_S = 10.0
# label, mode, feedforward, tune the dead-zone offset; the first three are the laws
# `wrist-fes tune --mode auto` compares, the last is the plain PID without the offset
CONTROLLERS = (('wiener + ff', 'wiener', True, False),
               ('wiener + offset', 'wiener', False, True),
               ('plain PID + offset', 'plain', False, True),
               ('plain PID', 'plain', False, False))
AUTO_LAWS = ('wiener + ff', 'wiener + offset', 'plain PID + offset')
TARGET_BOUND_RATIO = 1.2
TARGET_OS1_PCT = 1.0
TARGET_RMSE_DEG = 0.5
TARGET_OS2_PCT = 3.0
TARGET_SETTLE_S = 1.5


def _f(value: float, digits: int = 2) -> str:
    return f'{value:.{digits}f}' if math.isfinite(value) else 'n/a'


# --------------------------------------------------------------------------- part 1

@dataclass(frozen=True)
class Part1Row:
    """One tuned controller on one paper model at one pulse-width limit."""

    subject: str
    limit_us: float
    tuned: TuneResult
    bounds: tuple[float, ...]
    bounds_350: tuple[float, ...]


def part1(evaluations: int) -> list[Part1Row]:
    """Tune on each paper model (350 us and pw_max) and measure on the same model."""
    rows = []
    for code in SUBJECTS:
        model = WienerModel.paper(code)
        values = paper_subject(code)
        bound_350 = tuple(time_optimal_settling_s(model, r, PW_HARD_MAX_US) for r in REFERENCES)
        for limit in (PW_HARD_MAX_US, values['stimulation.pw_max_us']):
            result = tune(model, limit, REFERENCES, variants=NOMINAL,
                          angle_max_deg=values['safety.angle_max_deg'],
                          max_evaluations=evaluations, constraints=None)
            bounds = tuple(time_optimal_settling_s(model, r, limit) for r in REFERENCES)
            rows.append(Part1Row(code, limit, result, bounds, bound_350))
    return rows


def print_part1(rows: list[Part1Row]) -> bool:
    """Print part 1; return True if its targets are met (at the 350 us limit)."""
    print("## Part 1: the paper's models (Table 2, no noise), tuned and measured on the model\n")
    print(f'10 s steps from rest; {SS_NOTE}. "bound": time-optimal 5 % settling under the '
          'limit (full stimulation until the band).\n')
    print('| subject | limit (us) | ref (deg) | rise (s) | settling (s) | bound (s) | '
          'settling / 350 us bound | overshoot (%) | ss RMSE (deg) | paper T5 rise | '
          'paper T5 settling | paper T5 RMSE | paper T5 OS (%) |')
    print('|---' * 13 + '|')
    ok = True
    for row in rows:
        for m, bound, b350 in zip(row.tuned.metrics, row.bounds, row.bounds_350):
            paper = TABLE5[row.subject][m.reference_deg]
            ratio = m.settling_time_s / b350
            print(f'| {row.subject} | {row.limit_us:g} | {m.reference_deg:g} | '
                  f'{_f(m.rise_time_s, 3)} | {_f(m.settling_time_s, 3)} | {_f(bound, 3)} | '
                  f'{_f(ratio)} | {_f(m.overshoot_pct, 3)} | {_f(m.ss_rmse_deg, 4)} | '
                  f'{paper["rise_s"]:.2f} | {paper["settle_s"]:.2f} | '
                  f'{paper["rmse_deg"]:.2f} | {paper["overshoot_pct"]:.2f} |')
            if row.limit_us == PW_HARD_MAX_US:
                ok &= ratio <= TARGET_BOUND_RATIO and m.overshoot_pct <= TARGET_OS1_PCT
    print('\n| subject | limit (us) | kp | ki | kd | N | tuning time (s) | evaluations |')
    print('|---' * 8 + '|')
    for row in rows:
        g = row.tuned.gains
        print(f'| {row.subject} | {row.limit_us:g} | {g.kp:.4g} | {g.ki:.4g} | {g.kd:.4g} | '
              f'{g.n:.4g} | {row.tuned.elapsed_s:.1f} | {row.tuned.evaluations} |')
    print()
    return ok


# --------------------------------------------------------------------------- part 2

class Person:
    """A virtual person with the IMU and the calibrated complementary filter."""

    def __init__(self, code: str, seed: int) -> None:
        """Create the rig and calibrate the filter at rest (as the node does at start)."""
        self.rig = VirtualRig(code, seed)
        # the rig's MPU6050 offsets need the looser rest threshold (bench_identification)
        self.config = FilterConfig(rest_accel_threshold_g=0.15)
        self.state = FilterState()
        calibrator = BiasCalibrator(self.config, 2.0)
        for _ in range(30):
            for reading in self.rig.rest(1.0):
                calibrator.add(reading)
                self.state, _ = update(self.config, self.state, reading)
            result = calibrator.evaluate()
            if result.ok:
                break
        else:
            raise RuntimeError(f'rest calibration refused for 30 s: {result.reason}')
        self.state = apply_calibration(self.state, result)
        self.angle = self.state.angle_deg

    def period(self, pw_us: float) -> float:
        """Deliver one 20 ms pulse period; return the newest filtered angle (deg)."""
        for reading in self.rig.pulse(pw_us):
            self.state, out = update(self.config, self.state, reading)
            if out.valid:
                self.angle = out.angle_deg
        return self.angle


def track(code: str, seed: int, config: WienerPidConfig, model: WienerModel, trials: int,
          rest_s: float) -> list[TrackingMetrics]:
    """Run the tracking trials on a fresh person; return the metrics per trial."""
    person = Person(code, seed)
    controller = WienerPid(config, model)
    out = []
    n = int(round(TRIAL_S / DT))
    for ref in [r for r in REFERENCES for _ in range(trials)]:
        controller.reset()
        y0 = person.angle
        t, ys, pw = [], [], 0.0
        for k in range(n):
            pw = controller.update(ref, person.angle, DT).output_us
            ys.append(person.period(pw))
            t.append((k + 1) * DT)
        out.append(trial_metrics(np.array(t), ref, np.array(ys), step_time_s=0.0,
                                 start_deg=y0))
        for _ in range(int(round((0.5 + rest_s) / DT))):
            person.period(0.0)
    return out


@dataclass(frozen=True)
class Part2Row:
    """One controller on one virtual subject."""

    subject: str
    label: str
    kept: str
    fit_percent: float
    tuned: TuneResult
    summaries: tuple[ReferenceSummary, ...]


def part2(args: argparse.Namespace) -> list[Part2Row]:
    """Identify, tune and track on each virtual subject."""
    rows = []
    for code in SUBJECTS:
        filtered, _ = record_session(code, args.seed, 10, args.ident_rest)
        report = identify(filtered, seed=args.seed)
        values = subject_values(report, f'virtual_{code}')
        model = WienerModel.from_subject(values)
        plants = plants_for(Subject(values=validate(values)), model)
        if not args.margins:  # the pipeline before the margins: the surrogates only
            plants = replace(plants, nominal=PlantVariant(label='model'))
        fit = report.kept_result.held_out[0]
        for label, mode, feedforward, offset in CONTROLLERS:
            base = WienerPidConfig.from_subject(values, mode=mode, feedforward=feedforward)
            tuned = tune(model, base.pw_max_us, REFERENCES, mode=mode, feedforward=feedforward,
                         angle_max_deg=base.angle_max_deg, variants=plants.cost,
                         max_evaluations=args.evaluations, offset=offset,
                         nominal=plants.nominal, uncertainty=plants.uncertainty,
                         constraints=DEFAULT_CONSTRAINTS if args.margins else None,
                         setpoint_weight=SETPOINT_WEIGHT if args.margins else 1.0)
            config = WienerPidConfig(gains=tuned.gains, pw_max_us=base.pw_max_us,
                                     angle_max_deg=base.angle_max_deg, feedforward=feedforward,
                                     mode=mode, offset_us=tuned.offset_us,
                                     setpoint_weight=tuned.setpoint_weight)
            metrics = track(code, args.seed + 1, config, model, args.trials, args.rest)
            rows.append(Part2Row(code, label, report.kept, fit, tuned,
                                 tuple(summarize_by_reference(metrics))))
    return rows


def _pm(summary: ReferenceSummary, name: str, digits: int = 2) -> str:
    return f'{_f(summary.mean[name], digits)} +- {_f(summary.sd[name], digits)}'


def chosen_rows(rows: list[Part2Row]) -> list[Part2Row]:
    """Return, per subject, the law ``wrist-fes tune --mode auto`` keeps (lowest cost)."""
    return [min((r for r in rows if r.subject == code and r.label in AUTO_LAWS),
                key=lambda r: r.tuned.cost)
            for code in SUBJECTS if any(r.subject == code for r in rows)]


def print_part2(rows: list[Part2Row], args: argparse.Namespace) -> bool:
    """Print part 2; return True if the laws ``wrist-fes tune`` keeps meet the targets."""
    chosen = chosen_rows(rows)
    print('## Part 2: virtual S1 and S2 (delay, fatigue, variation, noise, filter in the loop)\n')
    print(f'{args.trials} trials x 10 s per reference, mean +- sd; {SS_NOTE}; metrics on the '
          'filtered angle. Gains tuned on the identified (kept) model by the same tuner '
          '(robust surrogates); (chosen): the law `wrist-fes tune` keeps (lowest cost).\n')
    print('| subject | controller | ref (deg) | rise (s) | settling (s) | overshoot (%) | '
          'ss RMSE (deg) | unsettled | paper T4 rise | paper T4 settling | paper T4 RMSE | '
          'paper T4 OS (%) |')
    print('|---' * 12 + '|')
    ok = True
    for row in rows:
        label = row.label + (' (chosen)' if row in chosen else '')
        for s in row.summaries:
            paper = TABLE4[row.subject][s.reference_deg]
            print(f'| {row.subject} | {label} | {s.reference_deg:g} | '
                  f'{_pm(s, "rise_time_s")} | {_pm(s, "settling_time_s")} | '
                  f'{_pm(s, "overshoot_pct", 1)} | {_pm(s, "ss_rmse_deg", 3)} | '
                  f'{s.n_unsettled}/{s.n} | {paper["rise_s"]:.2f} | {paper["settle_s"]:.2f} | '
                  f'{paper["rmse_deg"]:.2f} | {paper["overshoot_pct"]:.2f} |')
            if row in chosen:
                ok &= (s.mean['ss_rmse_deg'] <= TARGET_RMSE_DEG
                       and s.mean['overshoot_pct'] <= TARGET_OS2_PCT
                       and s.mean['settling_time_s'] <= TARGET_SETTLE_S
                       and s.n_unsettled == 0)
    print('\n| subject | kept model (held-out fit %) | controller | kp | ki | kd | N | '
          'offset (us) | tuning cost | tuning time (s) |')
    print('|---' * 10 + '|')
    for row in rows:
        g = row.tuned.gains
        print(f'| {row.subject} | {row.kept} ({row.fit_percent:.1f}) | {row.label} | '
              f'{g.kp:.4g} | {g.ki:.4g} | {g.kd:.4g} | {g.n:.4g} | {row.tuned.offset_us:.1f} | '
              f'{row.tuned.cost:.2f} | {row.tuned.elapsed_s:.1f} |')
    print()
    return ok


def _met(ok) -> str:
    return 'not run' if ok is None else ('yes' if ok else 'no')


def print_targets(ok1, ok2, rows2: list[Part2Row]) -> None:
    """Print the target table (None: that part was not run)."""
    times = [r.tuned.elapsed_s for r in rows2]
    print('## Targets\n')
    print('| target | met |')
    print('|---|---|')
    print(f'| part 1: settling <= {TARGET_BOUND_RATIO:g} x the 350 us bound and overshoot <= '
          f'{TARGET_OS1_PCT:g} % at 30 and 50 deg (S1, S2) | {_met(ok1)} |')
    print(f'| part 2 (the law wrist-fes tune keeps): ss RMSE <= {TARGET_RMSE_DEG:g} deg, '
          f'overshoot <= '
          f'{TARGET_OS2_PCT:g} %, settling <= {TARGET_SETTLE_S:g} s, both angles and subjects '
          f'(means) | {_met(ok2)} |')
    if times:
        print(f'| robust tuning well under a minute (median {statistics.median(times):.1f} s, '
              f'max {max(times):.1f} s) | {"yes" if max(times) < 60.0 else "no"} |')


def main() -> int:
    """Run the benchmark; return 0 if every target is met, 1 otherwise."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true',
                        help='short run: 2 trials per reference, shorter rests, '
                        'smaller tuning budget')
    parser.add_argument('--seed', type=int, default=0, help='seed of the persons and splits')
    parser.add_argument('--part', choices=('1', '2', 'both'), default='both')
    parser.add_argument('--no-margins', dest='margins', action='store_false',
                        help='part 2 unconstrained, as before the margins (the baseline)')
    args = parser.parse_args()
    args.trials = 2 if args.quick else 5
    args.rest = 5.0 if args.quick else 10.0
    args.ident_rest = 10.0 if args.quick else 30.0
    args.evaluations = 120 if args.quick else 300
    started = time.perf_counter()
    ok1 = ok2 = None
    rows2: list[Part2Row] = []
    if args.part in ('1', 'both'):
        ok1 = print_part1(part1(args.evaluations))
    if args.part in ('2', 'both'):
        rows2 = part2(args)
        ok2 = print_part2(rows2, args)
    print_targets(ok1, ok2, rows2)
    print(f'\n(run time {time.perf_counter() - started:.0f} s, seed {args.seed}'
          f'{", quick" if args.quick else ""})')
    return 0 if ok1 is not False and ok2 is not False else 1


if __name__ == '__main__':
    np.seterr(all='ignore')
    sys.exit(main())
