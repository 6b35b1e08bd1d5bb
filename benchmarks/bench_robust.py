# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Robustness benchmark: the pipeline on people unlike the calibrated ones, offline.

For every member (S1, S2 and the 20 members of the virtual family,
:mod:`wrist_fes.sim.family`; ``--members`` also takes two people made here from
S1's and S2's physiology: ``late_soft`` with 85 ms of electromechanical delay,
steep recruitment and an under-damped limb, the person of the robustness issue,
and ``late_stiff`` with 100 ms and a low threshold), faster than real time
through the same code paths as the graph:

1. the identification session the node runs (10 ramps 0 -> 350 -> 0 us with 30 s
   rest, then the excitation block; the complementary filter in the loop,
   calibrated at rest; ``--quick``: 5 ramps, 10 s rest), offline
   (:func:`wrist_fes.sim.offline_session.record_session`), fitted as the node
   fits it (:func:`wrist_fes.identification.pipeline.fit_bags`: the ramp model
   and the step dynamics); hand-made members: the ramps only;
2. the references the main job uses
   (:func:`wrist_fes.control.references.references_for`: 30 / 50 deg where the
   person reaches them with margin, else 40 / 60 % of the range);
3. **baseline**, the pipeline before the margins: the three laws of
   ``wrist-fes tune --mode auto`` tuned unconstrained on the muscle-like
   surrogates of the ramp model (the identified dynamics unused), the lowest cost
   kept, no check, no oscillation guard;
4. **new**: the same laws under the constraints (``wrist-fes tune``'s plants:
   the surrogates plus the prior corners, or the identified dynamics; its
   setpoint weight 0), the conservative fallback if none meets them, then the
   tuning check on the person
   (``sim/closed_loop.run_check``: 2 steps to 40 % of the span per round, detune
   x0.6, at most 3 rounds), then tracking with the verified gains and the
   oscillation guard;
5. tracking, on a fresh person of the same member (seed + 1) for the baseline
   and on the same person after its check for the new pipeline: N trials x 10 s
   per reference from rest, 10 s rest between (``--quick``: 2 trials, 5 s),
   measured on the **true angle** (relative to the true rest angle, the filter's
   zero): overshoot (% of the step), settling (5 % band, s; "unsettled" when
   outside the band at 10 s), RMSE of the last 5 s (deg), oscillating (3 or more
   error sign changes beyond max(0.5 deg, 5 % of the step), or the guard stopped
   stimulation).

Printed: one row per member and pipeline (worst trial at each reference), then
the summary against the targets (milestone: overshoot <= 5 %, settling <= 1.5 s,
RMSE <= 0.5 deg, 0 oscillating members; goal: 2 %, 1.0 s, 0.3 deg) with the worst
member and the median (members whose check verified nothing are not tracked:
they count as outside every target and are listed), and a figure of the
distributions (``--figure``).
``--realtime``: steps 4 and 5 run on the graph, the nodes as processes in real
time against the virtual device of the member (``benchmarks/robust_graph.py``):
the tuning check is ``wrist-fes check``'s own code on the person's graph, the
tracking is the main job's trials through ``wiener_pid`` with the product's
defaults (its oscillation guard cannot be switched off, so the baseline runs with
it there), measured on the true angle from the device's event log; a trial that
a platform stall ended (a disarm with no guard line) is counted under ``trips``
and left out. Identification and tuning stay offline (the same code the nodes
run; neither depends on transport timing).

Run: ``.venv/bin/python benchmarks/bench_robust.py [--quick] [--members S1,late_soft]
[--realtime] [--trials N] [--figure robust.png]``.
"""

import argparse
from dataclasses import asdict, dataclass, replace
import json
import math
from pathlib import Path
import statistics
import sys
import tempfile
import time

import numpy as np

from wrist_fes.cli.tune import candidates, plants_for, SETPOINT_WEIGHT
from wrist_fes.control.check import check_reference_deg, CheckSettings, judge_step
from wrist_fes.control.plants import robust_variants
from wrist_fes.control.references import references_for
from wrist_fes.control.tuner import DEFAULT_CONSTRAINTS, tune, TuneResult
from wrist_fes.control.wiener_pid import WienerPidConfig
from wrist_fes.errors import TuningError
from wrist_fes.identification.export import subject_values
from wrist_fes.identification.fit import identify
from wrist_fes.identification.pipeline import fit_bags
from wrist_fes.identification.ramp import ramp_profile
from wrist_fes.identification.session import SessionConfig
from wrist_fes.identification.trials import find_trials
from wrist_fes.model.wiener import WienerModel
from wrist_fes.sim.closed_loop import make_loop, run_check, run_step, VirtualPerson
from wrist_fes.sim.family import family
from wrist_fes.sim.offline_session import record_session
from wrist_fes.sim.physiology import SubjectProfile, SUBJECTS
from wrist_fes.storage.subject import load_subject, Subject, validate

TRIAL_S = 10.0
MILESTONE = {'overshoot_pct': 5.0, 'settling_s': 1.5, 'rmse_deg': 0.5}
GOAL = {'overshoot_pct': 2.0, 'settling_s': 1.0, 'rmse_deg': 0.3}
HANDMADE = {
    'late_soft': replace(SUBJECTS['S1'], code='late_soft', emd_s=0.085,
                         pw_threshold_us=175.0, pw_saturation_us=235.0, inertia_kgm2=0.0245,
                         damping_nms_per_rad=0.13, active_damping_nms_per_rad=0.05),
    'late_stiff': replace(SUBJECTS['S2'], code='late_stiff', emd_s=0.10,
                          pw_threshold_us=120.0, pw_saturation_us=230.0, inertia_kgm2=0.012,
                          damping_nms_per_rad=0.15, active_damping_nms_per_rad=0.10),
}


def family_names() -> list[str]:
    """Return the virtual family's member names (S1, S2, F01 ...)."""
    return [m.name for m in family()]


def profile_of(name: str) -> SubjectProfile | None:
    """Return a hand-made member's profile (None: the package knows the member)."""
    return HANDMADE.get(name)


def identify_member(name: str, seed: int, ramps: int, rest_s: float, tmp: Path) -> dict:
    """
    Identify a member as the node does; return the fitted subject values.

    Package members (S1, S2, F01 ...): the node's session offline
    (:func:`wrist_fes.sim.offline_session.record_session`: the ramps, then the
    excitation block) fitted by :func:`wrist_fes.identification.pipeline.fit_bags`
    (the ramp model and, from the block, the step dynamics). Hand-made members: the
    ramps alone, fitted with :func:`wrist_fes.identification.fit.identify` (no dynamics).
    """
    if name not in HANDMADE:
        config = SessionConfig(trials=ramps, rest_s=rest_s, excitation_trials=2,
                               excitation_s=6.0, seed=seed)
        recording = record_session(name, seed, config, tmp / name / 'bag')
        fit_bags([recording.bag], tmp / name / f'{name}.yaml', seed, name)
        return dict(load_subject(tmp / name / f'{name}.yaml').values)
    person = VirtualPerson('S1', seed, profile_of(name))
    pw_t, pw_v, ang_t, ang_v = [], [], [], []
    for _ in range(ramps):
        for pw in [0.0] * int(round(rest_s * 50)) + [float(p) for p in ramp_profile()]:
            pw_t.append(person.rig.t_s)
            pw_v.append(pw)
            for _ in range(2):
                ang_v.append(person.sample(pw))
                ang_t.append(person.rig.t_s)
    report = identify(find_trials(pw_t, pw_v, ang_t, ang_v), seed=seed)
    return validate(subject_values(report, f'virtual_{name}'))


def references_of(model: WienerModel, pw_max_us: float) -> tuple[float, ...]:
    """Return the step references the main job uses (:func:`references_for`)."""
    return references_for(model, pw_max_us).references_deg


def tune_pipeline(values: dict, model: WienerModel, refs: tuple, evaluations: int,
                  constrained: bool) -> TuneResult:
    """Tune the three laws of ``wrist-fes tune --mode auto``; keep the lowest cost."""
    base = WienerPidConfig.from_subject(values)
    if constrained:
        plants = plants_for(Subject(values=values), model)
        cost, nominal, uncertainty = plants.cost, plants.nominal, plants.uncertainty
    else:
        cost = robust_variants(model)
        nominal, uncertainty = robust_variants(model)[0], None
    results, fallbacks = [], []
    for mode, ff, offset in candidates('auto', base.feedforward):
        try:
            results.append(tune(model, base.pw_max_us, refs, mode=mode, feedforward=ff,
                                angle_max_deg=base.angle_max_deg, max_evaluations=evaluations,
                                variants=cost, offset=offset, nominal=nominal,
                                uncertainty=uncertainty,
                                constraints=DEFAULT_CONSTRAINTS if constrained else None,
                                setpoint_weight=SETPOINT_WEIGHT if constrained else 1.0))
        except TuningError as err:
            fallbacks.append(err.fallback)
    if results:
        return min(results, key=lambda r: r.cost)
    return next((f for f in fallbacks if f.mode == 'plain'), fallbacks[0])


def with_design(values: dict, result: TuneResult) -> dict:
    """Return the subject values with the tuned law and gains."""
    g = result.gains
    return validate({**values, 'control.mode': result.mode,
                     'control.feedforward': result.feedforward,
                     'control.offset_us': result.offset_us,
                     'control.setpoint_weight': result.setpoint_weight, 'control.kp': g.kp,
                     'control.ki': g.ki, 'control.kd': g.kd, 'control.n': g.n})


@dataclass(frozen=True)
class Trial:
    """One tracking trial on the true angle."""

    reference_deg: float
    overshoot_pct: float
    settling_s: float
    rmse_deg: float
    oscillating: bool


def track(person: VirtualPerson, values: dict, model: WienerModel, refs: tuple,
          trials: int, rest_s: float, guard: bool) -> list[Trial]:
    """Run the tracking trials; return each trial's figures on the true angle."""
    loop = make_loop(values, model, oscillation_guard=guard)
    out = []
    for ref in [r for r in refs for _ in range(trials)]:
        trace = run_step(person, loop, ref, TRIAL_S)
        step = judge_step(trace.t_s, trace.true_deg, ref, 0.0,
                          CheckSettings(step_s=TRIAL_S))
        t = np.asarray(trace.t_s)
        late = np.asarray(trace.true_deg)[t >= t[-1] - 5.0]
        rmse = float(np.sqrt(np.mean((ref - late) ** 2)))
        out.append(Trial(ref, step.overshoot_pct, step.settling_s, rmse,
                         step.sign_changes >= 3 or trace.first_stop_s is not None))
        person.rest(rest_s)
    return out


@dataclass(frozen=True)
class Row:
    """One member through one pipeline."""

    member: str
    pipeline: str
    refs: tuple
    law: str
    status: str
    trials: tuple
    seconds: float
    check: str = ''
    trips: int = 0

    def worst(self, name: str, ref: float | None = None) -> float:
        """Return the worst value of a figure over the trials (at ``ref``); NaN settling = inf."""
        values = [getattr(t, name) for t in self.trials if ref is None or t.reference_deg == ref]
        values = [math.inf if not math.isfinite(v) else v for v in values]
        return max(values) if values else math.nan

    @property
    def oscillating(self) -> bool:
        """Return True if any trial oscillated."""
        return any(t.oscillating for t in self.trials)


def run_member(name: str, args: argparse.Namespace, tmp: Path) -> list[Row]:
    """Identify, tune (baseline and new), check, and track one member."""
    started = time.perf_counter()
    values = identify_member(name, args.seed, args.ramps, args.ident_rest, tmp)
    model = WienerModel.from_subject(values)
    refs = references_of(model, values['stimulation.pw_max_us'])
    rows = []
    for pipeline in ('baseline', 'new'):
        t0 = time.perf_counter()
        tuned = tune_pipeline(values, model, refs, args.evaluations, pipeline == 'new')
        design = with_design(values, tuned)
        law = (f'{tuned.mode}' + (' + ff' if tuned.feedforward else '')
               + (f' + offset {tuned.offset_us:.0f}' if tuned.offset_us > 0 else ''))
        if tuned.check is not None:
            b = tuned.check.binding
            law += f'; binding {b.name} {b.value:.3g} {b.unit} ({b.where})'
        if args.realtime:
            rows.append(graph_row(name, pipeline, refs, law, tuned.status, design, args, tmp,
                                  t0))
            continue
        person = VirtualPerson('S1' if name in HANDMADE else name, args.seed + 1,
                               profile_of(name))
        check_text = ''
        if pipeline == 'new':
            reach = float(model.static_curve(values['stimulation.pw_max_us'])) \
                - model.rest_angle_deg
            check = run_check(person, design, model,
                              check_reference_deg(reach, values['safety.angle_max_deg']))
            check_text = check.summary()
            if check.verified is None:
                rows.append(Row(name, pipeline, refs, law, tuned.status, (),
                                time.perf_counter() - t0, check_text))
                continue
            g = check.verified.gains
            design = validate({**design, 'control.kp': g.kp, 'control.ki': g.ki,
                               'control.kd': g.kd,
                               'control.offset_us': check.verified.offset_us})
        trials = track(person, design, model, refs, args.trials, args.rest, pipeline == 'new')
        rows.append(Row(name, pipeline, refs, law, tuned.status, tuple(trials),
                        time.perf_counter() - t0, check_text))
    print(f'<!-- {name}: {time.perf_counter() - started:.0f} s -->', flush=True)
    return rows


def graph_row(name: str, pipeline: str, refs: tuple, law: str, status: str, design: dict,
              args: argparse.Namespace, tmp: Path, t0: float) -> Row:
    """Check (new) and track one member on the real-time graph (``--realtime``)."""
    from robust_graph import run_member_graph
    run = run_member_graph(tmp / name / f'graph_{pipeline}', name, args.seed + 1, design, refs,
                           args.trials, TRIAL_S, args.rest, check=pipeline == 'new')
    check_text = '' if run.check is None else run.check.summary()
    trials = tuple(Trial(t.reference_deg, t.overshoot_pct, t.settling_s, t.rmse_deg,
                         t.oscillating) for t in run.trials if not t.trip)
    return Row(name, pipeline, refs, law, status, trials, time.perf_counter() - t0,
               check_text, run.trips)


def save_rows(rows: list[Row], path: Path) -> None:
    """Write the rows as JSON (NaN and inf as strings)."""
    def clean(value):
        return value if not isinstance(value, float) or math.isfinite(value) else repr(value)
    data = [{**{k: clean(v) for k, v in asdict(r).items() if k != 'trials'},
             'refs': list(r.refs),
             'trials': [{k: clean(v) for k, v in asdict(t).items()} for t in r.trials]}
            for r in rows]
    path.write_text(json.dumps(data, indent=1))


def load_rows(path: Path) -> list[Row]:
    """Read rows written by :func:`save_rows`."""
    def num(value):
        return float(value) if isinstance(value, str) else value
    rows = []
    for d in json.loads(path.read_text()):
        trials = tuple(Trial(**{k: num(v) if k != 'oscillating' else v
                                for k, v in t.items()}) for t in d['trials'])
        rows.append(Row(d['member'], d['pipeline'], tuple(d['refs']), d['law'], d['status'],
                        trials, num(d['seconds']), d['check'], d['trips']))
    return rows


def _f(value: float, digits: int = 2) -> str:
    if value == math.inf:
        return 'unsettled'
    return f'{value:.{digits}f}' if math.isfinite(value) else 'n/a'


def print_rows(rows: list[Row]) -> None:
    """Print one line per member and pipeline (worst trial per reference)."""
    print('| member | pipeline | refs (deg) | law (tuning status) | overshoot (%) | '
          'settling (s) | RMSE last 5 s (deg) | oscillating | trips | check |')
    print('|---' * 10 + '|')
    for r in rows:
        if not r.trials:
            print(f'| {r.member} | {r.pipeline} | {r.refs[0]:g} / {r.refs[1]:g} | {r.law} '
                  f'({r.status}) | - | - | - | not tracked | {r.trips} | {r.check} |')
            continue
        cells = [' / '.join(_f(r.worst(n, ref), d) for ref in r.refs)
                 for n, d in (('overshoot_pct', 1), ('settling_s', 2), ('rmse_deg', 3))]
        print(f'| {r.member} | {r.pipeline} | {r.refs[0]:g} / {r.refs[1]:g} | {r.law} '
              f'({r.status}) | ' + ' | '.join(cells)
              + f' | {"yes" if r.oscillating else "no"} | {r.trips} | {r.check} |')
    print()


def print_summary(rows: list[Row]) -> dict:
    """Print the targets table (worst member, median, members meeting); return the counts."""
    print('| measure | pipeline | worst member | median | members within milestone | '
          'members within goal |')
    print('|---' * 6 + '|')
    counts = {}
    for name, label in (('overshoot_pct', 'overshoot (%)'), ('settling_s', 'settling (s)'),
                        ('rmse_deg', 'RMSE last 5 s (deg)')):
        for pipeline in ('baseline', 'new'):
            sel = [r for r in rows if r.pipeline == pipeline]
            worst = [(r.worst(name), r.member) for r in sel if r.trials]
            if not worst:
                continue
            value, who = max(worst)
            median = statistics.median(v for v, _ in worst)
            ms = sum(v <= MILESTONE[name] for v, _ in worst)
            goal = sum(v <= GOAL[name] for v, _ in worst)
            counts[(name, pipeline)] = ms
            print(f'| {label} | {pipeline} | {_f(value)} ({who}) | {_f(median)} | '
                  f'{ms}/{len(sel)} | {goal}/{len(sel)} |')
    for pipeline in ('baseline', 'new'):
        sel = [r for r in rows if r.pipeline == pipeline]
        bad = [r.member for r in sel if r.oscillating]
        unverified = [r.member for r in sel if not r.trials and r.check.startswith('not')]
        stalled = [r.member for r in sel if not r.trials and not r.check.startswith('not')]
        print(f'| oscillating members | {pipeline} | {", ".join(bad) or "none"} | - | '
              f'{len(bad)} oscillating | {len(unverified)} not verified: '
              f'{", ".join(unverified) or "none"}; {len(stalled)} every trial stopped by a '
              f'stall: {", ".join(stalled) or "none"} |')
    trips = {p: sum(r.trips for r in rows if r.pipeline == p) for p in ('baseline', 'new')}
    if any(trips.values()):
        print(f'| trials ended by a platform stall (left out) | baseline {trips["baseline"]}, '
              f'new {trips["new"]} | - | - | - | - |')
    print()
    return counts


def figure(rows: list[Row], path: str) -> None:
    """Save the distributions of the members' worst figures, baseline beside new."""
    from matplotlib.figure import Figure
    fig = Figure(figsize=(10, 3.6))
    for k, (name, label, limit) in enumerate((('overshoot_pct', 'overshoot (%)', 5.0),
                                              ('settling_s', 'settling 5 % (s)', 1.5),
                                              ('rmse_deg', 'RMSE last 5 s (deg)', 0.5))):
        ax = fig.add_subplot(1, 3, k + 1)
        for x, pipeline in enumerate(('baseline', 'new')):
            values = [min(r.worst(name), 10.0 * limit) for r in rows
                      if r.pipeline == pipeline and r.trials]
            jitter = np.linspace(-0.15, 0.15, len(values)) if values else []
            ax.plot(x + np.asarray(jitter), values, 'o', alpha=0.7)
        ax.axhline(limit, color='k', lw=0.8, ls='--')
        ax.set_xticks([0, 1], ['baseline', 'new'])
        ax.set_yscale('symlog', linthresh=limit)
        ax.set_title(label)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> int:
    """Run the benchmark; return 0 when the new pipeline meets the milestone everywhere."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true',
                        help='5 ramps, 2 trials per reference, 60 tuning evaluations per law')
    parser.add_argument('--seed', type=int, default=0)
    parser.add_argument('--members', help='comma-separated members (default: all)')
    parser.add_argument('--figure', help='save the distribution figure to this file')
    parser.add_argument('--realtime', action='store_true',
                        help='the check and the tracking on the graph: the nodes as processes '
                        'in real time against the virtual device (package members only)')
    parser.add_argument('--trials', type=int, help='tracking trials per reference')
    parser.add_argument('--save', help='also write the rows to this JSON file')
    parser.add_argument('--load', help='comma-separated JSON files of --save: print their '
                        'rows and summary together (runs split over processes; a member in '
                        'several files: the last one), run nothing')
    args = parser.parse_args()
    if args.load:
        latest: dict[tuple[str, str], Row] = {}  # a member run again: its later rows win
        for path in args.load.split(','):
            for row in load_rows(Path(path)):
                latest[(row.member, row.pipeline)] = row
        rows = list(latest.values())
        print(f'## Robustness benchmark (from {args.load}; {len(rows) // 2} members)\n')
        print_rows(rows)
        print_summary(rows)
        if args.figure:
            figure(rows, args.figure)
            print(f'figure: {args.figure}\n')
        return 0
    args.ramps = 5 if args.quick else 10
    args.ident_rest = 10.0 if args.quick else 30.0
    args.trials = args.trials or (2 if args.quick else 5)
    args.rest = 5.0 if args.quick else 10.0
    args.evaluations = 60 if args.quick else 120
    members = args.members.split(',') if args.members else family_names()
    if args.realtime and any(m in HANDMADE for m in members):
        parser.error(f'--realtime runs the virtual device, which knows the package members '
                     f'only, not {", ".join(m for m in members if m in HANDMADE)}')
    started = time.perf_counter()
    rows: list[Row] = []
    with tempfile.TemporaryDirectory(prefix='bench_robust_') as tmp:
        for name in members:
            rows += run_member(name, args, Path(tmp))
    where = 'real time, nodes as processes' if args.realtime else 'offline'
    print(f'## Robustness benchmark ({where}, seed {args.seed}'
          f'{", quick" if args.quick else ""}; {len(members)} members)\n')
    print_rows(rows)
    counts = print_summary(rows)
    if args.save:
        save_rows(rows, Path(args.save))
    if args.figure:
        figure(rows, args.figure)
        print(f'figure: {args.figure}\n')
    print(f'(run time {time.perf_counter() - started:.0f} s)')
    new = [r for r in rows if r.pipeline == 'new']
    met = all(counts.get((n, 'new'), 0) == len(new) for n in MILESTONE) and \
        not any(r.oscillating or not r.trials for r in new)
    return 0 if met else 1


if __name__ == '__main__':
    sys.exit(main())
