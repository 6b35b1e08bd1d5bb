# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Session benchmark: trajectories, repetition, fatigue and a whole session, offline.

Per virtual subject (S1, S2 by default; any name the rig knows) with the ``session``
fatigue preset (a 10-minute session loses 30-50 % of capacity): one person goes
through a short identification (5 ramps, 10 s rest), the fit and the same tuning
as ``wrist-fes tune`` (the three laws it compares, plus the plain PID without an
offset); then every target runs side by side with three controllers:

* ``plain PID``: PID on degrees, tuned, no offset, no feedforward;
* ``today``: the law ``wrist-fes tune --mode auto`` keeps (lowest cost), as the
  ``wiener_pid`` node ran it before profiles existed;
* ``session``: :class:`wrist_fes.control.session.SessionController` on today's
  law: the model-inverse feedforward along the profile's preview, the capacity
  estimate in the inverse and the feedforward, the fatigue policy; learning (ILC)
  on where the target says so (``session, no ILC`` shows its share).

Targets (metrics on the true angle of the virtual person minus its resting angle):

1. sine 30 +- 12 deg at 0.25 Hz for 32 s (after a 3 s minimum-jerk lead-in from
   rest): RMSE <= 1.0 deg and lag <= 100 ms over the 32 s;
2. minimum-jerk 0 -> 40 -> 0 deg in 3 s (1 s each way, 0.5 s holds), 10 repetitions
   with 2 s rests, ILC on: RMSE of repetition 5 <= 0.5 x repetition 1 and <= 1.0 deg;
3. hold 35 deg (after a 2 s minimum-jerk rise) until the controller disarms or 300 s
   (capacity falls ~40 % in 120 s): RMSE <= 0.5 deg from 5 s
   to min(120 s, the moment 35 deg stops being reachable at pw_max: the simulator's
   truth), and the first fatigue warning >= 10 s before that moment;
4. a 10-minute session: the identification person itself, after its ramps, does 20
   tasks (a 20 s hold at 30 deg or three minimum-jerk 0 -> 40 -> 0 moves with 1 s
   rests, alternating; 5 s rest after each), ILC on: the capacity estimate within
   10 % of the truth while the tasks stimulate. The truth is the simulator's torque
   multiplier (Riener fitness x the burst's gain: the trial-to-trial variation of the
   muscle) over its mean during the identification ramps (c = 1 is the muscle the
   model was fitted on).

Targets 1-3 start from the identification person after 10 minutes of rest (fitness
back to ~1), calibrated as the main job does before tracking (bias, tare and the
accelerometer offsets fitted to the ramps' arc: ``angle_filter/calibrate``); every
controller of a target meets the same person (a copy: same state, same seed).
Run: ``.venv/bin/python benchmarks/bench_session.py [--quick] [--subjects S1,S2]
[--seed N]``; ``--quick``: one subject, shorter tuning.
"""

import argparse
import copy
from dataclasses import dataclass
import math
from pathlib import Path
import sys
import time

import numpy as np
from session_sim import DT, identify_person, Law, make_person, Person, Run, run_profile
from session_sim import session_controller

from wrist_fes.cli.tune import plants_for
from wrist_fes.control.ilc import IlcConfig
from wrist_fes.control.profiles import check_profile, MinimumJerk, Move, Profile, Repeat, Sequence
from wrist_fes.control.profiles import Sine, Step
from wrist_fes.control.session import SessionSettings
from wrist_fes.control.trajectory import trajectory_metrics
from wrist_fes.control.tuner import tune, TuneResult
from wrist_fes.control.wiener_pid import WienerPid, WienerPidConfig
from wrist_fes.errors import TuningError
from wrist_fes.model.wiener import WienerModel
from wrist_fes.storage.subject import Subject, validate

# label, mode, feedforward, tune the dead-zone offset (the last three: wrist-fes tune auto)
LAWS = (('plain PID', 'plain', False, False), ('wiener + ff', 'wiener', True, False),
        ('wiener + offset', 'wiener', False, True), ('plain PID + offset', 'plain', False, True))
AUTO = ('wiener + ff', 'wiener + offset', 'plain PID + offset')
SINE_RMSE_DEG, SINE_LAG_S = 1.0, 0.100
ILC_RATIO, ILC_RMSE_DEG = 0.5, 1.0
HOLD_RMSE_DEG, WARN_LEAD_S = 0.5, 10.0
CAPACITY_TOLERANCE = 0.10


def _f(value: float, digits: int = 2) -> str:
    return f'{value:.{digits}f}' if value is not None and math.isfinite(value) else 'n/a'


def _yes(ok: bool | None) -> str:
    return 'n/a' if ok is None else ('yes' if ok else 'no')


def _log(text: str) -> None:
    print(f'[bench_session] {text}', file=sys.stderr, flush=True)


# --------------------------------------------------------------------------- set-up

@dataclass
class Prepared:
    """One subject after identification and tuning."""

    code: str
    values: dict
    mean_capacity: float
    person: Person  # the identification person, after the ramps and the calibration
    rested: Person  # the same person after 10 min of rest (targets 1-3 start from it)
    laws: dict[str, Law]
    today: Law
    ident_s: float
    tune_s: float


def prepare(code: str, seed: int, evaluations: int) -> Prepared:
    """Identify one person (session fatigue) and tune every law on the fit."""
    started = time.perf_counter()
    person = make_person(code, seed, 'session')
    identified = identify_person(person, 5, 10.0, seed, f'virtual_{code}')
    ident_s = time.perf_counter() - started
    values = identified.values
    model = WienerModel.from_subject(values)
    plants = plants_for(Subject(validate(values)), model)
    laws, met = {}, {}
    for label, mode, feedforward, offset in LAWS:
        base = WienerPidConfig.from_subject(values, mode=mode, feedforward=feedforward)
        try:
            result: TuneResult = tune(
                model, base.pw_max_us, (30.0, 50.0), mode=mode, feedforward=feedforward,
                angle_max_deg=base.angle_max_deg, max_evaluations=evaluations,
                variants=plants.cost, offset=offset, nominal=plants.nominal,
                uncertainty=plants.uncertainty)
            met[label] = True
        except TuningError as err:  # wrist-fes tune --fallback writes this design
            result, met[label] = err.fallback, False
        laws[label] = Law(label, result.mode, result.feedforward, result.gains,
                          result.offset_us, result.cost)
    kept = [k for k in AUTO if met[k]] or [k for k in AUTO if laws[k].mode == 'plain']
    today = min((laws[k] for k in kept), key=lambda law: law.cost)
    tune_s = time.perf_counter() - started - ident_s
    _log(f'{code}: identified ({values["model.structure"]}) in {ident_s:.0f} s, tuned in '
         f'{tune_s:.0f} s; today = {today.label}; {identified.calibration}')
    rested = copy.deepcopy(person)
    rested.rest(600.0)
    return Prepared(code, values, identified.mean_capacity, person, rested, laws, today,
                    ident_s, tune_s)


def _settings(prep: Prepared, ilc: bool) -> SessionSettings:
    pw_max = prep.values['stimulation.pw_max_us']
    return SessionSettings(ilc=IlcConfig(pw_max_us=pw_max) if ilc else None)


def controllers(prep: Prepared, ilc: bool, with_no_ilc: bool = False) -> list[tuple[str, object]]:
    """Return (label, controller) for one target: plain PID, today, session (+ no ILC)."""
    model = WienerModel.from_subject(prep.values)
    out: list[tuple[str, object]] = [
        ('plain PID', WienerPid(prep.laws['plain PID'].config(prep.values), model)),
        (f'today ({prep.today.label})', WienerPid(prep.today.config(prep.values), model))]
    if with_no_ilc:
        out.append(('session, no ILC', session_controller(prep.values, prep.today,
                                                          _settings(prep, False))))
    out.append(('session' + (' + ILC' if ilc else ''),
                session_controller(prep.values, prep.today, _settings(prep, ilc))))
    return out


def _window(run: Run, start: float, end: float) -> dict[str, np.ndarray]:
    a = run.arrays()
    inside = (a['t'] >= start) & (a['t'] < end)
    return {k: v[inside] for k, v in a.items() if v.size == a['t'].size}


# --------------------------------------------------------------------------- targets

SINE = Sequence((MinimumJerk(0.0, (Move(30.0, 2.0, 1.0),)), Sine(30.0, 12.0, 0.25, 32.0),
                 MinimumJerk(30.0, (Move(0.0, 1.5, 0.5),))))
TASK = MinimumJerk(0.0, (Move(40.0, 1.0, 0.5), Move(0.0, 1.0, 0.5)))
REPEATED = Repeat(TASK, 10, rest_s=2.0)
HOLD = Sequence((MinimumJerk(0.0, (Move(35.0, 2.0, 0.0),)), Step(35.0, 298.0)))


def session_tasks() -> Profile:
    """Return the 20 tasks of the session target as one profile."""
    parts: list[Profile] = []
    for k in range(20):
        parts.append(Repeat(TASK, 3, rest_s=1.0) if k % 2 == 0 else Step(30.0, 20.0))
        parts.append(Step(0.0, 5.0))
    return Sequence(tuple(parts))


@dataclass(frozen=True)
class Row:
    """One controller's result on one target: cells in table order, and the verdict."""

    subject: str
    controller: str
    cells: tuple[str, ...]
    met: bool | None


def sine_target(prep: Prepared) -> list[Row]:
    """Target 1 (see the module docstring)."""
    checked = check_profile(SINE, prep.values['safety.angle_max_deg'])
    section = next(s for s in checked.sections if 'sine' in s.label)
    rows = []
    for label, controller in controllers(prep, ilc=False):
        run = run_profile(copy.deepcopy(prep.rested), checked, controller)
        w = _window(run, section.start_s, section.end_s)
        m = trajectory_metrics(w['t'], w['reference'], w['angle'])
        ok = m.rmse_deg <= SINE_RMSE_DEG and m.lag_s <= SINE_LAG_S
        rows.append(Row(prep.code, label, (_f(m.rmse_deg), _f(m.lag_s * 1000.0, 0),
                                           _f(m.max_error_deg), _f(m.bias_deg),
                                           _f(m.rmse_without_lag_deg)),
                        ok if label.startswith('session') else None))
    return rows


def repetition_target(prep: Prepared) -> list[Row]:
    """Target 2 (see the module docstring)."""
    checked = check_profile(REPEATED, prep.values['safety.angle_max_deg'])
    reps = [s for s in checked.sections if s.repetition]
    rows = []
    for label, controller in controllers(prep, ilc=True, with_no_ilc=True):
        run = run_profile(copy.deepcopy(prep.rested), checked, controller)
        rmse = []
        for s in reps:
            w = _window(run, s.start_s, s.end_s)
            rmse.append(trajectory_metrics(w['t'], w['reference'], w['angle']).rmse_deg)
        ratio = rmse[4] / rmse[0]
        ok = ratio <= ILC_RATIO and rmse[4] <= ILC_RMSE_DEG
        rows.append(Row(prep.code, label, (_f(rmse[0]), _f(rmse[1]), _f(rmse[4]), _f(rmse[9]),
                                           _f(ratio)), ok if 'ILC' in label and 'no' not in
                        label else None))
    return rows


def hold_target(prep: Prepared) -> list[Row]:
    """Target 3 (see the module docstring)."""
    checked = check_profile(HOLD, prep.values['safety.angle_max_deg'])
    pw_max = prep.values['stimulation.pw_max_us']
    rows = []
    for label, controller in controllers(prep, ilc=False):
        person = copy.deepcopy(prep.rested)
        run = run_profile(person, checked, controller, reach_us=pw_max)
        a = run.arrays()
        reach = np.repeat(np.asarray(run.reachable), 10)[:a['t'].size]
        lost = np.nonzero(reach < 35.0)[0]
        t_lost = float(a['t'][lost[0]]) if lost.size else math.inf
        end = min(120.0, t_lost)
        w = _window(run, 5.0, end)
        rmse = trajectory_metrics(w['t'], w['reference'], w['angle']).rmse_deg
        at120 = a['fitness'][min(int(round(120.0 / DT)), a['t'].size - 1)] / a['fitness'][0]
        warns = [t for t, level, _ in run.messages if level == 'warn']
        errors = [t for t, level, _ in run.messages if level == 'error']
        first = warns[0] if warns else math.nan
        lead = t_lost - first if warns else math.nan
        stuck = np.count_nonzero((a['pw'] >= pw_max - 0.5)
                                 & (a['reference'] - a['angle'] > 1.5)) * DT
        is_session = label.startswith('session')
        ok = (rmse <= HOLD_RMSE_DEG and math.isfinite(lead) and lead >= WARN_LEAD_S) \
            if is_session else None
        rows.append(Row(prep.code, label, (
            _f(1.0 - at120), _f(t_lost, 1), _f(end, 0), _f(rmse, 3), _f(first, 1), _f(lead, 1),
            _f(errors[0], 1) if errors else 'none',
            _f(run.disarmed_at, 1) if run.disarmed_at is not None else 'no',
            _f(stuck, 1)), ok))
    return rows


def session_target(prep: Prepared) -> tuple[list[Row], dict[str, Run]]:
    """Target 4 (see the module docstring); returns the runs for the figures."""
    checked = check_profile(session_tasks(), prep.values['safety.angle_max_deg'])
    rows, runs = [], {}
    for label, controller in controllers(prep, ilc=True):
        person = copy.deepcopy(prep.person)
        start_fitness = person.fitness
        run = run_profile(person, checked, controller)
        runs[label] = run
        a = run.arrays()
        active = a['reference'] > 0.0
        rmse = float(np.sqrt(np.mean((a['reference'][active] - a['angle'][active]) ** 2)))
        loss = 1.0 - a['fitness'][-1] / 1.0
        cells = [_f(start_fitness), _f(a['fitness'][-1]), _f(loss), _f(rmse)]
        ok = None
        if label.startswith('session'):
            truth = a['torque'] / prep.mean_capacity
            judged = active & (a['t'] >= 5.0)
            err = np.abs(a['capacity'][judged] - truth[judged]) / truth[judged]
            within = float(np.mean(err <= CAPACITY_TOLERANCE))
            fatigue = a['fitness'] / prep.mean_capacity
            err_mu = np.abs(a['capacity'][judged] - fatigue[judged]) / fatigue[judged]
            cells += [_f(float(np.median(err)) * 100, 1),
                      _f(float(np.percentile(err, 95)) * 100, 1), _f(float(np.max(err)) * 100, 1),
                      _f(within * 100, 1), _f(float(np.percentile(err_mu, 95)) * 100, 1)]
            ok = bool(np.percentile(err, 95) <= CAPACITY_TOLERANCE)
        else:
            cells += ['-'] * 5
        rows.append(Row(prep.code, label, tuple(cells), ok))
    return rows, runs


# --------------------------------------------------------------------------- real time

def law_values(values: dict, law: Law) -> dict:
    """Return the subject values with ``law``'s gains, mode, feedforward and offset."""
    return {**values, 'control.kp': law.gains.kp, 'control.ki': law.gains.ki,
            'control.kd': law.gains.kd, 'control.n': law.gains.n, 'control.mode': law.mode,
            'control.feedforward': law.feedforward, 'control.offset_us': law.offset_us}


def realtime_controllers(prep: Prepared, ilc: bool,
                         with_no_ilc: bool = False) -> list[tuple[str, dict, list[str]]]:
    """Return (label, subject values, wiener_pid arguments) for one real-time target."""
    off = ['-p', 'session.enabled:=false']
    on = ['-p', 'session.enabled:=true']
    out = [('plain PID', law_values(prep.values, prep.laws['plain PID']), off),
           (f'today ({prep.today.label})', law_values(prep.values, prep.today), off)]
    if with_no_ilc:
        out.append(('session, no ILC', law_values(prep.values, prep.today), on))
    out.append(('session' + (' + ILC' if ilc else ''), law_values(prep.values, prep.today),
                on + (['-p', 'ilc.enabled:=true'] if ilc else [])))
    return out


def realtime_targets(prep: Prepared, seed: int, out: Path) -> dict[str, list[Row]]:
    """Targets 1-3 with the nodes as processes, in real time (true angle, device log)."""
    from session_graph import run_profile_realtime
    offsets = prep.person.config.accel_offset_g
    limit = prep.values['safety.angle_max_deg']
    tables: dict[str, list[Row]] = {'sine': [], 'ilc': [], 'hold': []}
    sine = check_profile(SINE, limit)
    section = next(s for s in sine.sections if 'sine' in s.label)
    for k, (label, values, extra) in enumerate(realtime_controllers(prep, ilc=False)):
        run = run_profile_realtime(out / f'{prep.code}_sine_{k}', prep.code, seed, values, SINE,
                                   offsets, extra)
        inside = (run.t_s >= section.start_s) & (run.t_s < section.end_s)
        m = trajectory_metrics(run.t_s[inside], run.reference_deg[inside], run.angle_deg[inside])
        ok = m.rmse_deg <= SINE_RMSE_DEG and m.lag_s <= SINE_LAG_S
        tables['sine'].append(Row(prep.code, label, (
            _f(m.rmse_deg), _f(m.lag_s * 1000.0, 0), _f(m.max_error_deg), _f(m.bias_deg),
            _f(m.rmse_without_lag_deg), _f(run.alignment_error_s * 1000.0, 1)),
            ok if label.startswith('session') else None))
        _log(f'{prep.code}: real-time sine, {label}: RMSE {m.rmse_deg:.2f} deg')
    repeated = check_profile(REPEATED, limit)
    reps = [s for s in repeated.sections if s.repetition]
    for k, (label, values, extra) in enumerate(realtime_controllers(prep, True, True)):
        run = run_profile_realtime(out / f'{prep.code}_ilc_{k}', prep.code, seed, values,
                                   REPEATED, offsets, extra)
        rmse = []
        for s in reps:
            inside = (run.t_s >= s.start_s) & (run.t_s < s.end_s)
            rmse.append(trajectory_metrics(run.t_s[inside], run.reference_deg[inside],
                                           run.angle_deg[inside]).rmse_deg
                        if np.count_nonzero(inside) > 10 else math.nan)
        ratio = rmse[4] / rmse[0]
        ok = ratio <= ILC_RATIO and rmse[4] <= ILC_RMSE_DEG
        tables['ilc'].append(Row(prep.code, label, (_f(rmse[0]), _f(rmse[1]), _f(rmse[4]),
                                                    _f(rmse[9]), _f(ratio)),
                                 ok if 'ILC' in label and 'no' not in label else None))
        _log(f'{prep.code}: real-time repetitions, {label}: rep 5 {rmse[4]:.2f} deg')
    pw_max = prep.values['stimulation.pw_max_us']
    for k, (label, values, extra) in enumerate(realtime_controllers(prep, ilc=False)):
        run = run_profile_realtime(out / f'{prep.code}_hold_{k}', prep.code, seed, values,
                                   HOLD, offsets, extra, max_s=210.0)
        log = run.logs.get('wiener_pid', '')
        warns = _log_times(log, 'fatigue: about')
        unreachable = _log_times(log, 'unreachable: pulse width at pw_max')
        w = (run.t_s >= 5.0) & (run.t_s < 120.0)
        rmse = trajectory_metrics(run.t_s[w], run.reference_deg[w], run.angle_deg[w]).rmse_deg
        stuck = np.count_nonzero((run.pw_us >= pw_max - 0.5)
                                 & (run.reference_deg - run.angle_deg > 1.5)) * 0.01
        loss = 1.0 - run.fitness[np.searchsorted(run.t_s, 120.0)] / run.fitness[
            np.searchsorted(run.t_s, 0.0)]
        tables['hold'].append(Row(prep.code, label, (
            _f(loss), _f(rmse, 3), f'{len(warns)} lines' if warns else 'none',
            f'{len(unreachable)} lines' if unreachable else 'none',
            _f(run.disarmed_s, 1) if run.disarmed_s is not None else 'no', _f(stuck, 1)),
            None))
        _log(f'{prep.code}: real-time hold, {label}: RMSE {rmse:.3f} deg')
    return tables


def _log_times(text: str, needle: str) -> list[str]:
    return [line for line in text.splitlines() if needle in line]


# --------------------------------------------------------------------------- printing

def print_table(title: str, note: str, headers: tuple[str, ...], rows: list[Row]) -> None:
    """Print one Markdown table (subject, controller, cells..., target met)."""
    print(f'### {title}\n\n{note}\n')
    print('| subject | controller | ' + ' | '.join(headers) + ' | target met |')
    print('|---' * (len(headers) + 3) + '|')
    for row in rows:
        print(f'| {row.subject} | {row.controller} | ' + ' | '.join(row.cells)
              + f' | {_yes(row.met) if row.met is not None else "-"} |')
    print()


def print_realtime(tables: dict[str, list[Row]], code: str, seconds: float) -> None:
    """Print the real-time tables."""
    print(f'## Real time: the nodes as processes ({code}; {seconds:.0f} s of runs)\n')
    print('Each row is its own graph: the virtual device (session fatigue, a fresh person '
          'of the same seed), stim_bridge, angle_filter (the offsets of the offline '
          'calibration), wiener_pid (check mode; session.enabled and ilc.enabled as the '
          'row says), reference_profile; true angle from the device log.\n')
    if tables.get('sine'):
        print_table('1. Sine (real time)', 'Over the 32 s of the sine; "align": the clock '
                    'alignment error (ms).', ('RMSE (deg)', 'lag (ms)', 'max error (deg)',
                                              'bias (deg)', 'RMSE without lag (deg)',
                                              'align (ms)'), tables['sine'])
    if tables.get('ilc'):
        print_table('2. Repetitions (real time)', 'RMSE per repetition (deg).',
                    ('rep 1', 'rep 2', 'rep 5', 'rep 10', 'rep 5 / rep 1'), tables['ilc'])
    if tables.get('hold'):
        print_table('3. Hold 35 deg (real time, stopped at 210 s)',
                    "RMSE from 5 to 120 s; the fatigue lines are the controller's log "
                    '(warnings, unreachable); "at pw_max, short": s at pw_max with the angle '
                    '> 1.5 deg short.',
                    ('capacity loss at 120 s', 'RMSE (deg)', 'fatigue warnings',
                     'unreachable reports', 'disarmed (s)', 'at pw_max, short (s)'),
                    tables['hold'])


def main() -> int:
    """Run the benchmark; return 0 if every target is met by the session controller."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true', help='S1 only, smaller tuning budget')
    parser.add_argument('--subjects', default='S1,S2', help='comma-separated virtual subjects')
    parser.add_argument('--seed', type=int, default=0, help='seed of the persons')
    parser.add_argument('--evaluations', type=int, default=200, help='tuning budget per law')
    parser.add_argument('--realtime', action='store_true',
                        help='also run targets 1-3 with the nodes as processes in real time '
                             '(the first subject only; about 17 minutes)')
    parser.add_argument('--realtime-only', action='store_true',
                        help='only the real-time runs (after the offline identification)')
    parser.add_argument('--out', default='runs/bench_session',
                        help='folder of the real-time runs (logs, event logs)')
    args = parser.parse_args()
    subjects = ['S1'] if args.quick else [s.strip() for s in args.subjects.split(',') if s]
    evaluations = 100 if args.quick else args.evaluations
    started = time.perf_counter()
    tables: dict[str, list[Row]] = {'sine': [], 'ilc': [], 'hold': [], 'session': []}
    preps = []
    for code in subjects:
        prep = prepare(code, args.seed, evaluations)
        preps.append(prep)
        if args.realtime_only:
            continue
        tables['sine'] += sine_target(prep)
        _log(f'{code}: sine done')
        tables['ilc'] += repetition_target(prep)
        _log(f'{code}: repetitions done')
        tables['hold'] += hold_target(prep)
        _log(f'{code}: hold done')
        rows, _ = session_target(prep)
        tables['session'] += rows
        _log(f'{code}: session done')
    print(f'## Session benchmark (offline, faster than real time; seed {args.seed}; '
          f'fatigue preset "session")\n')
    print("| subject | kept model | pw_max (us) | today's law | fitness during the ramps "
          'x burst gain (mean) | identification (s) | tuning (s) |')
    print('|---' * 7 + '|')
    for p in preps:
        print(f'| {p.code} | {p.values["model.structure"]} | '
              f'{p.values["stimulation.pw_max_us"]:.0f} | {p.today.label} | '
              f'{p.mean_capacity:.3f} | {p.ident_s:.0f} | {p.tune_s:.0f} |')
    print()
    print_table('1. Sine 30 +- 12 deg, 0.25 Hz, 32 s',
                f'Over the 32 s of the sine; target RMSE <= {SINE_RMSE_DEG:g} deg and lag <= '
                f'{SINE_LAG_S * 1000:.0f} ms.',
                ('RMSE (deg)', 'lag (ms)', 'max error (deg)', 'bias (deg)',
                 'RMSE without lag (deg)'), tables['sine'])
    print_table('2. Minimum-jerk 0 -> 40 -> 0 deg in 3 s, 10 repetitions',
                f'RMSE per repetition (deg); target repetition 5 <= {ILC_RATIO:g} x repetition '
                f'1 and <= {ILC_RMSE_DEG:g} deg (ILC on).',
                ('rep 1', 'rep 2', 'rep 5', 'rep 10', 'rep 5 / rep 1'), tables['ilc'])
    print_table('3. Hold 35 deg while the muscle tires',
                f'"lost": when 35 deg stops being reachable at pw_max (the simulator\'s truth); '
                f'RMSE from 5 s to min(120 s, lost); target RMSE <= {HOLD_RMSE_DEG:g} deg and '
                f'the first warning >= {WARN_LEAD_S:g} s before "lost". "at pw_max, short": '
                's spent at pw_max with the angle > 1.5 deg below the target.',
                ('capacity loss at 120 s', 'lost (s)', 'RMSE window end (s)', 'RMSE (deg)',
                 'first warning (s)', 'warning lead (s)', 'unreachable reported (s)',
                 'disarmed (s)', 'at pw_max, short (s)'), tables['hold'])
    print_table('4. 10-minute session: identification, then 20 tasks',
                "Fitness: the simulator's Riener mu (1 = fresh); capacity error: |estimate - "
                'truth| / truth while a task stimulates, truth = mu x burst gain over its mean '
                f'during the identification ramps; target: 95th percentile <= '
                f'{CAPACITY_TOLERANCE * 100:.0f} %. The last column compares with the '
                'fatigue alone (mu over the same mean), without the burst-to-burst gain.',
                ('fitness at the start of the tasks', 'fitness at the end', 'loss (truth)',
                 'tracking RMSE (deg)', 'capacity error median (%)', 'p95 (%)', 'max (%)',
                 'within 10 % (% of time)', 'p95 against mu alone (%)'), tables['session'])
    realtime_started = time.perf_counter()
    rt: dict[str, list[Row]] = {}
    if args.realtime or args.realtime_only:
        rt = realtime_targets(preps[0], args.seed, Path(args.out))
        print_realtime(rt, preps[0].code, time.perf_counter() - realtime_started)
    verdicts = [r.met for rows in (*tables.values(), *rt.values()) for r in rows
                if r.met is not None]
    print(f'(run time {time.perf_counter() - started:.0f} s; subjects {", ".join(subjects)}; '
          f'targets met {sum(verdicts)}/{len(verdicts)})')
    return 0 if all(verdicts) else 1


if __name__ == '__main__':
    np.seterr(all='ignore')
    sys.exit(main())
