# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Identification across the family of virtual subjects: identified delay and step response vs truth.

For every member of :func:`wrist_fes.sim.family.family` (S1, S2, F01-F20) one whole
identification session runs offline, faster than real time, through the code the
node runs (:func:`wrist_fes.sim.offline_session.record_session`: the node's
:class:`~wrist_fes.identification.session.RampSession`, the complementary filter
calibrated at rest, the session bag written with the node's writer), and the bag is
fitted with :func:`wrist_fes.identification.pipeline.fit_bags`, the node's fit: the
paper's ramp fit (kept structure) and the dynamics fit on the excitation block.

Truth comes from the simulator itself, on a quiet copy of the member (no tremor,
drift, burst variation or fatigue):

* ``EMD``: its electromechanical delay parameter; ``oracle``: the dynamics fit on
  that quiet copy's true angle for the same excitation pulse widths, i.e. the
  simulator's delay in the model's own terms (its 5 ms integration step answers
  about 10 ms earlier than the parameter says);
* the step response from the member's low to its high excitation level (4 s
  settled at the low level first), on the true angle: delay to 5 % of the step,
  10-90 % rise, overshoot, 5 % settling. The same step is predicted by the
  identified dynamics (``dyn``) and by the ramp-only kept model (``ramp``, today's
  pipeline), from their own steady state at the low level.

Printed (Markdown): per member the delays and limb figures, the step-response
figures side by side, then the medians and worst cases of the errors.

Run: ``.venv/bin/python benchmarks/bench_family.py [--quick] [--members S1,F05]``.
"""

import argparse
import dataclasses
import os
from pathlib import Path
import statistics
import sys
import tempfile
import time

import numpy as np

from wrist_fes.control.tracking import trial_metrics
from wrist_fes.identification.dynamics import fit_dynamics
from wrist_fes.identification.excitation import excitation_profile
from wrist_fes.identification.fit import DEFAULT_STRUCTURES
from wrist_fes.identification.pipeline import fit_bags
from wrist_fes.identification.session import SessionConfig
from wrist_fes.identification.trials import Trial
from wrist_fes.model.wiener import WienerModel
from wrist_fes.sim.family import family, limb_linearisation, VirtualSubject
from wrist_fes.sim.offline_session import record_session, TRUE_ANGLE_TOPIC
from wrist_fes.sim.physiology import SubjectProfile, VirtualWrist

HOLD_S = 4.0
STEP_S = 4.0


def quiet(profile: SubjectProfile) -> SubjectProfile:
    """Return the profile without tremor, drift, burst variation and fatigue."""
    return dataclasses.replace(profile, tremor_deg=0.0, drift_nm=0.0, gain_sd=0.0,
                               threshold_sd_us=0.0, saturation_sd_us=0.0,
                               fatigue_time_s=1e9, emd_fatigue_s=0.0)


def true_response(profile: SubjectProfile, pw_us: np.ndarray) -> np.ndarray:
    """Return the quiet wrist's true angle above rest (deg) at 50 Hz for ``pw_us``."""
    wrist = VirtualWrist(quiet(profile), 0)
    rest = wrist.rest_angle_deg
    out = [0.0]
    for pw in pw_us[:-1]:
        wrist.step(float(pw), 0.02)
        out.append(wrist.angle_deg - rest)
    return np.asarray(out)


def step_figures(y: np.ndarray, start: int) -> dict:
    """Return delay to 5 %, rise, overshoot, settling of the step at sample ``start`` (50 Hz)."""
    t = np.arange(y.size) * 0.02
    y0 = float(np.mean(y[start - 25:start]))
    final = float(np.mean(y[-25:]))
    seg_t, seg_y = t[start:] - t[start], y[start:]
    m = trial_metrics(seg_t, final, seg_y, step_time_s=0.0, start_deg=y0)
    s = (seg_y - y0) / (final - y0)
    k = int(np.argmax(s >= 0.05))  # interpolated between the two samples around 5 %
    delay = float(np.interp(0.05, s[k - 1:k + 1], seg_t[k - 1:k + 1])) if k > 0 else 0.0
    return {'delay_s': delay, 'rise_s': m.rise_time_s, 'overshoot_pct': m.overshoot_pct,
            'settling_s': m.settling_time_s, 'step_deg': final - y0}


def oracle(profile: SubjectProfile, levels, model: WienerModel, seed: int):
    """Fit the dynamics to the quiet wrist's true angle for two excitation trials."""
    trials = []
    for k in range(2):
        pw = np.r_[np.zeros(50), excitation_profile(levels, 6.0, 50.0, seed + k), np.zeros(50)]
        y = true_response(profile, pw)
        trials.append(Trial(f'oracle{k + 1}', np.arange(pw.size) * 0.02, pw, y))
    return fit_dynamics(trials, model).dynamics


def run_member(member: VirtualSubject, args: argparse.Namespace, tmp: Path) -> dict:
    """Run one member's session and fits; return its figures."""
    config = SessionConfig(trials=args.trials, rest_s=args.rest, excitation_trials=2,
                           excitation_s=6.0, seed=args.seed)
    start = time.perf_counter()
    recording = record_session(member.name, args.seed, config, tmp / member.name / 'bag')
    recorded = time.perf_counter()
    out = fit_bags([recording.bag], tmp / member.name / f'{member.name}.yaml', args.seed,
                   member.name, structures=args.structures)
    fitted = time.perf_counter()
    on_truth = fit_bags([recording.bag], None, args.seed, member.name,
                        angle_topic=TRUE_ANGLE_TOPIC, structures=args.structures)
    model = out.report.kept_model
    levels = recording.levels
    row = {'name': member.name, 'kept': out.report.kept, 'record_s': recorded - start,
           'fit_s': fitted - recorded, 'dynamics': out.dynamics, 'note': out.dynamics_note,
           'emd_s': member.profile.emd_s, 'profile': member.profile,
           'on_truth': on_truth.dynamics}
    if member.design is not None:
        row['wn'], row['zeta'] = (member.design.natural_frequency_rad_s,
                                  member.design.damping_ratio)
    else:
        flexion = float(model.static_curve(levels.levels_us[1]) - model.rest_angle_deg)
        row['wn'], row['zeta'] = limb_linearisation(member.profile, flexion)
    row['oracle'] = oracle(member.profile, levels, model, args.seed + 100)
    pw = np.r_[np.full(int(HOLD_S * 50), levels.low_us),
               np.full(int(STEP_S * 50), levels.high_us)]
    step_at = int(HOLD_S * 50)
    row['true'] = step_figures(true_response(member.profile, np.r_[0.0, pw]), step_at + 1)
    if out.dynamics is not None:
        d = out.dynamics.dynamics
        v = np.r_[0.0, np.asarray(model.static_curve(pw)) - model.rest_angle_deg]
        row['dyn'] = step_figures(d.simulate(v), step_at + 1)
    row['ramp'] = step_figures(np.asarray(model.simulate(np.r_[0.0, pw])), step_at + 1)
    return row


def _ms(value: float) -> str:
    return f'{1000 * value:.0f}'


def _step_cells(figures: dict | None) -> list:
    if figures is None:
        return ['-'] * 4
    return [_ms(figures['delay_s']), f'{figures["rise_s"]:.2f}',
            f'{figures["overshoot_pct"]:.1f}', f'{figures["settling_s"]:.2f}']


def print_tables(rows: list, args: argparse.Namespace, wall_s: float) -> None:
    """Print the Markdown tables."""
    print(f'## Identification across the family ({len(rows)} members, seed {args.seed}, '
          f'{args.trials} ramps, {args.rest:g} s rest, 2 excitation trials of 6 s; '
          'filtered angle)\n')
    print('| member | EMD (ms) | oracle delay (ms) | identified delay (ms) | delay on the true '
          'angle (ms) | rise tau true / id (ms) | fall tau true / id (ms) | wn true / id '
          '(rad/s) | zeta true / id | held-out (%) | kept ramp model |')
    print('|---' * 11 + '|')
    for r in rows:
        d = r['dynamics'].dynamics if r['dynamics'] is not None else None
        p = r['profile']
        if d is None:
            print(f'| {r["name"]} | {_ms(r["emd_s"])} | {_ms(r["oracle"].delay_s)} | '
                  f'no fit: {r["note"]} | | | | | | | {r["kept"]} |')
            continue
        truth_fit = r['on_truth']
        on_truth = _ms(truth_fit.dynamics.delay_s) if truth_fit is not None else '-'
        print(f'| {r["name"]} | {_ms(r["emd_s"])} | {_ms(r["oracle"].delay_s)} | '
              f'{_ms(d.delay_s)} | {on_truth} | {_ms(p.tau_rise_s)} / '
              f'{_ms(d.activation_tau_s)} | '
              f'{_ms(p.tau_fall_s)} / {_ms(d.deactivation_tau_s)} | {r["wn"]:.2f} / '
              f'{d.natural_frequency_rad_s:.2f} | {r["zeta"]:.2f} / {d.damping_ratio:.2f} | '
              f'{r["dynamics"].score_percent:.1f} | {r["kept"]} |')
    print("\nEMD: the simulator's electromechanical delay parameter; oracle: the dynamics fit "
          "on a quiet copy's true angle (the simulator's delay in the model's terms); "
          'identified: the pipeline on the filtered angle (what the controller sees); on the '
          "true angle: the same session fitted on the rig's true angle; wn, zeta true: the "
          'design values (F..) or the linearisation at the middle excitation level (S1, '
          'S2).\n')
    print('## Step low -> high excitation level: truth vs identified dynamics vs ramp-only '
          'model\n')
    print('| member | step (deg) | delay 5 % (ms) true / dyn / ramp | rise (s) true / dyn / '
          'ramp | overshoot (%) true / dyn / ramp | settling 5 % (s) true / dyn / ramp |')
    print('|---' * 6 + '|')
    for r in rows:
        cells = [_step_cells(r['true']), _step_cells(r.get('dyn')), _step_cells(r['ramp'])]
        joined = [' / '.join(c[i] for c in cells) for i in range(4)]
        print(f'| {r["name"]} | {r["true"]["step_deg"]:.1f} | ' + ' | '.join(joined) + ' |')
    print()
    fitted = [r for r in rows if r.get('dyn') is not None]
    print('## Errors against the truth (median and worst over the members with a dynamics '
          f'fit: {len(fitted)} of {len(rows)})\n')
    print('| figure | identified dynamics: median abs error | worst (member) | ramp-only '
          'model: median abs error | worst (member) |')
    print('|---|---|---|---|---|')
    errors = (('delay to 5 % (ms)', 'delay_s', 1000.0), ('rise 10-90 % (s)', 'rise_s', 1.0),
              ('overshoot (percentage points)', 'overshoot_pct', 1.0),
              ('settling 5 % (s)', 'settling_s', 1.0))
    for label, key, scale in errors:
        cells = []
        for model in ('dyn', 'ramp'):
            err = [(abs(r[model][key] - r['true'][key]) * scale, r['name']) for r in fitted]
            worst = max(err)
            cells += [f'{statistics.median(e for e, _ in err):.2f}',
                      f'{worst[0]:.2f} ({worst[1]})']
        print(f'| {label} | ' + ' | '.join(cells) + ' |')
    for label, key in (('identified delay - oracle delay (ms)', 'dynamics'),
                       ('delay on the true angle - oracle delay (ms)', 'on_truth')):
        err = [(abs(r[key].dynamics.delay_s - r['oracle'].delay_s) * 1000, r['name'])
               for r in fitted if r[key] is not None]
        if err:
            print(f'| {label} | {statistics.median(e for e, _ in err):.1f} | '
                  f'{max(err)[0]:.1f} ({max(err)[1]}) | - | - |')
    times = [r['record_s'] + r['fit_s'] for r in rows]
    print(f'\nWall time {wall_s:.0f} s for {len(rows)} members (session median '
          f'{statistics.median(r["record_s"] for r in rows):.1f} s, fit median '
          f'{statistics.median(r["fit_s"] for r in rows):.1f} s, member max {max(times):.1f} s);'
          f' load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs at the end.')


def main() -> int:
    """Run the benchmark over the family; return 0."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true',
                        help='5 ramps with 10 s rest, two ramp structures (wiener1, '
                        'wiener1_delay)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the people and the fits')
    parser.add_argument('--members', default='', help='comma-separated names (default all)')
    args = parser.parse_args()
    args.trials = 5 if args.quick else 10
    args.rest = 10.0 if args.quick else 30.0
    args.structures = ('wiener1', 'wiener1_delay') if args.quick else DEFAULT_STRUCTURES
    wanted = [m for m in args.members.split(',') if m]
    members = [m for m in family() if not wanted or m.name in wanted]
    start = time.perf_counter()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for member in members:
            rows.append(run_member(member, args, Path(tmp)))
            print(f'<!-- {member.name}: {rows[-1]["record_s"]:.1f} s session, '
                  f'{rows[-1]["fit_s"]:.1f} s fit -->', file=sys.stderr, flush=True)
    print_tables(rows, args, time.perf_counter() - start)
    return 0


if __name__ == '__main__':
    np.seterr(all='ignore')
    sys.exit(main())
