# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The main job's report: our tables beside the paper's, figures, real-time figures.

Every number comes from this run's files: the session bag (identification),
the recorder's bag (tracking), the device's event log (real-time figures on
the device clock) and the processes' CPU counters.
"""

import json
import math
from pathlib import Path

from matplotlib.figure import Figure
import numpy as np

from wrist_fes.control import tracking
from wrist_fes.errors import WristFesError
from wrist_fes.identification.pipeline import FIT_REPORT_SUFFIX
import wrist_fes.paper as paper
from wrist_fes.sim import realtime
from wrist_fes.storage.bag_reader import read_series

TABLE1_FIELDS = (('max_flexion_deg', 'max flexion (deg)'), ('rise_time_s', 'rise time (s)'),
                 ('pw_thresh_us', 'pw_thresh (us)'), ('pw_sat_us', 'saturation from (us)'))
T4_FIELDS = (('rise_time_s', 'rise_s', 'rise (s)'), ('settling_time_s', 'settle_s', 'settle (s)'),
             ('ss_rmse_deg', 'rmse_deg', 'ss RMSE (deg)'),
             ('overshoot_pct', 'overshoot_pct', 'overshoot (%)'))
GRAPH_NODES = ('stim_bridge', 'angle_filter', 'wiener_pid', 'recorder')


def _f(value, digits: int = 2) -> str:
    try:
        value = float(value)
    except (TypeError, ValueError):
        return 'n/a'
    return f'{value:.{digits}f}' if math.isfinite(value) else 'n/a'


def identification_section(session, figures: Path) -> list[str]:
    """Tabulate the fit the identification node wrote beside the subject file (no refit)."""
    from wrist_fes.identification.pipeline import load_trials, read_fit_report
    from wrist_fes.storage.subject import load_subject
    from wrist_fes.model.wiener import WienerModel
    from wrist_fes.report.fit_figures import kept_model_figures
    reports = sorted((session.out / 'identification').rglob('*' + FIT_REPORT_SUFFIX))
    if not reports:
        return ['## Identification', '', 'No fit report found (did the session fit?).', '']
    subject_yaml = reports[-1].with_name(reports[-1].name[:-len(FIT_REPORT_SUFFIX)] + '.yaml')
    data = read_fit_report(subject_yaml)
    (session.out / 'fit_report.json').write_text(json.dumps(data, indent=1))
    bags = sorted(p.parent for p in reports[-1].parent.rglob('metadata.yaml'))
    if bags:
        trials, _ = load_trials(bags[-1:])
        model = WienerModel.from_subject(load_subject(subject_yaml))
        kept_model_figures(model, trials, data, figures)
    code = session.plan.subject
    lines = ['## Identification (Table 1 and Table 3 analogs)', '',
             f'{len(data["trials"])} ramp trials, {len(data["excluded_trials"])} excluded. '
             "The virtual subjects are calibrated so that the ramp reproduces the paper's "
             'Table 1, so agreement in the first table is by construction; it checks '
             'the sensor, the filter and the recording chain.', '',
             '| characteristic | ours (mean +- sd) | paper |', '|---|---|---|']
    mean_sd = data['characteristics']['mean_sd']
    table1 = paper.TABLE1.get(code, {})
    for key, label in TABLE1_FIELDS:
        mean, sd = mean_sd.get(key, (math.nan, math.nan))
        lines.append(f'| {label} | {_f(mean)} +- {_f(sd)} | {table1.get(key, "-")} |')
    lines += ['', '% best fit (Eq. 3) on the validation trials of three seeded 8/2 splits '
              '(mean +- sd per iteration):', '',
              '| structure | iteration 1 | iteration 2 | iteration 3 | fit time (s) |',
              '|---|---|---|---|---|']
    for name, result in data['structures'].items():
        cells = [f'{_f(it["mean_percent"])} +- {_f(it["sd_percent"])}'
                 for it in result['iterations']]
        mark = ' (kept)' if name == data['kept']['structure'] else ''
        lines.append(f'| {name}{mark} | ' + ' | '.join(cells) + f' | {_f(result["fit_time_s"])} |')
    if code in paper.TABLE3:
        lines.append('| paper (first-order Wiener) | ' + ' | '.join(
            f'{m} +- {s}' for m, s in paper.TABLE3[code]) + ' | - |')
    kept = data['kept']
    paper_fit = f' (paper: {paper.KEPT_FIT[code]} %)' if code in paper.KEPT_FIT else ''
    lines += ['', f'Kept: {kept["structure"]}, iteration {kept["iteration"]}, '
              f'{_f(kept["mean_percent"])} %{paper_fit}.', '']
    lines += dynamics_section(data.get('dynamics') or {}, code, session.port is None)
    for png in sorted(figures.glob('*.png')):
        lines += [f'![{png.stem}](figures/{png.name})', '']
    return lines


def dynamics_section(dynamics: dict, code: str, virtual: bool) -> list[str]:
    """Tabulate the excitation block's dynamics fit (and the virtual subject's truth)."""
    lines = ['### Step dynamics (excitation block)', '']
    if 'delay_s' not in dynamics:
        return lines + [f'No dynamics fit: {dynamics.get("skipped", "no excitation block")}.',
                        '']
    truth: dict = {}
    if virtual:
        from wrist_fes.sim.family import virtual_subject
        member = virtual_subject(code)
        p, design = member.profile, member.design
        truth = {'delay_s': p.emd_s, 'activation_tau_s': p.tau_rise_s,
                 'deactivation_tau_s': p.tau_fall_s}
        if design is not None:
            truth.update(natural_frequency_rad_s=design.natural_frequency_rad_s,
                         damping_ratio=design.damping_ratio)
    rows = (('delay_s', 'delay (ms)', 1000.0),
            ('activation_tau_s', 'activation rise (ms)', 1000.0),
            ('deactivation_tau_s', 'activation fall (ms)', 1000.0),
            ('natural_frequency_rad_s', 'limb natural frequency (rad/s)', 1.0),
            ('damping_ratio', 'limb damping ratio', 1.0), ('gain', 'static gain vs ramps', 1.0))
    lines += ['| figure | identified | ' + ('virtual subject (simulator) |' if virtual else '|'),
              '|---|---|' + ('---|' if virtual else '')]
    for key, label, scale in rows:
        cell = _f(scale * dynamics[key], 1 if scale > 1 else 2)
        true = (f' {_f(scale * truth[key], 1 if scale > 1 else 2)} |' if key in truth
                else ' - |') if virtual else ''
        lines.append(f'| {label} | {cell} |{true}')
    held = dynamics.get('held_out_percent') or []
    lines += ['', f'{len(dynamics.get("trials", []))} excitation trial(s) on '
              f'`{dynamics.get("pw_topic", "?")}`; % best fit (Eq. 3): in-sample '
              + ', '.join(_f(v) for v in dynamics.get('fit_percent', []))
              + (f'; held out {", ".join(_f(v) for v in held)}' if held else '')
              + f'; RMS residual {_f(dynamics.get("rms_deg"))} deg.', '']
    if virtual:
        lines += ["The simulator's delay is its electromechanical delay; the identified one is "
                  'from the command to the filtered angle. The limb figures of the simulator '
                  'are its design values at half the maximum flexion (family members only).', '']
    return lines


def tracking_section(session, figures: Path) -> list[str]:
    """Tracking metrics from the recorder's bag, and the Fig. 4 analog."""
    bag = session.out / 'bag'
    try:
        series = read_series([bag], ['wrist/reference', 'wrist/angle'])
    except WristFesError as err:
        return ['## Tracking', '', f'Could not read the tracking bag: {err}', '']
    ref, angle = series['wrist/reference'], series['wrist/angle']
    ref_t, ref_v = np.asarray(ref.t_s), np.asarray(ref.values)
    window = getattr(session, 'tracking_wall_s', [])
    if len(window) == 2:  # the step trials only: a profile's references are not steps
        keep = (ref_t >= window[0]) & (ref_t <= window[1])
        ref_t, ref_v = ref_t[keep], ref_v[keep]
    trials = tracking.find_tracking_trials(ref_t, ref_v, angle.t_s, angle.values,
                                           duration_s=session.plan.track_s)
    metrics = [t.metrics() for t in trials]
    summaries = tracking.summarize_by_reference(metrics)
    (session.out / 'tracking_report.json').write_text(
        json.dumps(tracking.report_dict(metrics, summaries), indent=1))
    code = session.plan.subject
    lines = ['## Tracking (Table 4 analog)', '',
             f'{len(metrics)} trials; {tracking.SS_NOTE}; real time, nodes as processes.', '',
             '| reference | source | ' + ' | '.join(h for _, _, h in T4_FIELDS) + ' |',
             '|---|---|' + '---|' * len(T4_FIELDS)]
    for s in summaries:
        ours = [f'{_f(s.mean[k])} +- {_f(s.sd[k])}' for k, _, _ in T4_FIELDS]
        lines.append(f'| {s.reference_deg:g} deg | ours (n={s.n}) | ' + ' | '.join(ours) + ' |')
        row = paper.TABLE4.get(code, {}).get(float(s.reference_deg))
        if row:
            lines.append(f'| {s.reference_deg:g} deg | paper Table 4 | '
                         + ' | '.join(str(row[p]) for _, p, _ in T4_FIELDS) + ' |')
    lines += ['', tracking.format_trials(metrics, [t.start_s - ref.t_s[0] for t in trials])]
    png = figures / 'tracking.png'
    _tracking_figure(trials, png)
    lines += [f'![tracking](figures/{png.name})', '']
    return lines


def _tracking_figure(trials, path: Path) -> None:
    refs = sorted({round(t.reference_deg, 1) for t in trials})
    if not refs:
        return
    fig = Figure(figsize=(5 * len(refs), 6))
    axes = fig.subplots(2, len(refs), squeeze=False, sharex=True)
    for col, ref in enumerate(refs):
        for trial in (t for t in trials if round(t.reference_deg, 1) == ref):
            axes[0][col].plot(trial.t_s, trial.angle_deg, lw=1)
            axes[1][col].plot(trial.t_s, np.abs(trial.angle_deg - ref), lw=1)
        axes[0][col].axhline(ref, color='k', ls='--', lw=1, label='reference')
        axes[0][col].set_title(f'reference {ref:g} deg')
        axes[0][col].set_ylabel('angle (deg)')
        axes[1][col].set_ylabel('|error| (deg)')
        axes[1][col].set_xlabel('time from step (s)')
        axes[0][col].legend(loc='lower right')
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def profiles_section(session, figures: Path) -> list[str]:
    """Return the section of the played profiles: metrics per section, three figures."""
    from wrist_fes.cli.metrics import trajectory_rows
    from wrist_fes.control.trajectory import format_metrics, metrics_dict
    if not session.plan.profiles:
        return []
    bag = session.out / 'bag'
    series = read_series([bag], ['wrist/reference', 'wrist/angle'])
    ref, angle = series['wrist/reference'], series['wrist/angle']
    rows = trajectory_rows([bag], ref, angle)
    (session.out / 'trajectory_report.json').write_text(json.dumps(metrics_dict(rows),
                                                                   indent=1))
    lines = ['## Trajectories and repetition', '',
             'Played by `reference_profile` after the steps: '
             + '; '.join(f'{name} ({p.duration_s:.1f} s)' for name, p in session.plan.profiles)
             + '. Metrics per section, on the recorded (filtered) angle; lag: the delay that '
             'best aligns the angle with the reference.', '', format_metrics(rows)]
    trips = getattr(session, 'trips', [])
    if trips:
        lines += ['', f'**The stimulator disarmed {len(trips)} time(s) during a profile** '
                  f'({", ".join(trips)}: a guard or the device watchdog acted, see the logs); '
                  'the demo re-armed and resumed as an operator would, so those sections '
                  'hold a pause.', '']
    plays = _profile_figure(rows, ref, angle, figures / 'profiles.png')
    if plays:
        lines += ['![reference and angle](figures/profiles.png)', '']
    reps = [r for r in rows if 'repetition' in r.label]
    if reps:
        _repetition_figure(reps, figures / 'repetitions.png')
        lines += ['![error per repetition](figures/repetitions.png)', '']
    if _capacity_figure(session, bag, figures / 'capacity.png'):
        lines += ['![capacity over time](figures/capacity.png)', '',
                  "Capacity: the controller's estimate (1 = the muscle the model was "
                  'identified on), and on the virtual device the simulated fitness (1 = '
                  'fresh) from its event log.', '']
    return lines


def _profile_figure(rows, ref, angle, path: Path) -> int:
    """Plot reference and angle over each play; return the number of plays plotted."""
    plays: dict = {}
    for row in rows:
        name = row.label.split(':')[0]
        start, end = plays.get(name, (row.start_s, row.start_s))
        plays[name] = (min(start, row.start_s), max(end, row.start_s + row.duration_s))
    if not plays:
        return 0
    fig = Figure(figsize=(10, 3.2 * len(plays)))
    axes = fig.subplots(len(plays), 1, squeeze=False)
    for ax, (name, (start, end)) in zip(axes[:, 0], plays.items()):
        r = (ref.t_s >= start - 1.0) & (ref.t_s <= end + 1.0)
        a = (angle.t_s >= start - 1.0) & (angle.t_s <= end + 1.0)
        ax.step(ref.t_s[r] - start, ref.values[r], where='post', color='k', lw=1,
                label='reference')
        ax.plot(angle.t_s[a] - start, angle.values[a], lw=1, label='angle')
        ax.set_title(name)
        ax.set_ylabel('deg')
        ax.legend(loc='upper right')
    axes[-1, 0].set_xlabel('time from the start of the play (s)')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    return len(plays)


def _repetition_figure(reps, path: Path) -> None:
    fig = Figure(figsize=(6, 3.5))
    ax = fig.subplots()
    ax.bar(range(1, len(reps) + 1), [r.rmse_deg for r in reps])
    ax.set_xlabel('repetition')
    ax.set_ylabel('RMSE (deg)')
    ax.set_title('tracking error per repetition')
    fig.tight_layout()
    fig.savefig(path, dpi=100)


def _device_offset_s(session, bag: Path) -> float | None:
    """Return bag time minus device time (s), from the first play's start (None: unknown)."""
    from wrist_fes.storage import bag_reader
    windows = getattr(session, 'profile_windows', [])
    if not windows or not windows[0][1]:
        return None
    for _, t_ns, msg in bag_reader.read_messages([bag], ['reference_profile/progress']):
        if msg.data[0] == 1.0:  # the player's RUNNING
            return t_ns * 1e-9 - windows[0][1] * 1e-6
    return None


def _capacity_figure(session, bag: Path, path: Path) -> bool:
    """Plot the controller's capacity estimate and the simulated fitness; True if any."""
    from wrist_fes.storage import bag_reader
    estimate_t, estimate = [], []
    topic = 'wiener_pid/fatigue'
    if bag_reader.absolute(topic) in bag_reader.bag_topics([bag]):
        for _, t_ns, msg in bag_reader.read_messages([bag], [topic]):
            estimate_t.append(t_ns * 1e-9)
            estimate.append(float(msg.data[0]))
    offset = _device_offset_s(session, bag)
    truth_t, truth = [], []
    if session.events.exists() and offset is not None:
        events = realtime.read_event_log(session.events)
        for event in events.get('sample', [])[::50]:
            if 'fitness' in event:
                truth_t.append(event['t_us'] * 1e-6 + offset)
                truth.append(float(event['fitness']))
    if not estimate and not truth:
        return False
    origin = min((estimate_t or truth_t)[0], (truth_t or estimate_t)[0])
    fig = Figure(figsize=(10, 3.5))
    ax = fig.subplots()
    if truth:
        ax.plot(np.asarray(truth_t) - origin, truth, color='k', lw=1,
                label='simulated fitness (virtual device)')
    if estimate:
        ax.plot(np.asarray(estimate_t) - origin, estimate, lw=1, label='capacity estimate')
    ax.set_xlabel('time (s)')
    ax.set_ylabel('capacity, fitness (-)')
    ax.set_ylim(0.0, 1.3)
    ax.legend(loc='lower left')
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    return True


def realtime_section(session) -> list[str]:
    """Control period, latency (device clock) and CPU of each process."""
    lines = ['## Real-time figures', '']
    if session.events.exists() and len(session.tracking_window_us) == 2:
        events = realtime.read_event_log(session.events)
        window = tuple(session.tracking_window_us)
        commands = realtime.command_times_us(events, window)
        samples = realtime.sample_times_us(events, window)
        period = realtime.period_stats(commands)
        latency = realtime.latency_stats(samples, commands)
        lines += ['Measured on the device clock over the tracking phase (controller writing).',
                  '', '| figure | measured | target |', '|---|---|---|',
                  f'| control period mean | {_f(period.mean_s * 1e3)} ms | 20 ms |',
                  f'| control period p99 | {_f(period.p99_s * 1e3)} ms | - |',
                  f'| control period max | {_f(period.max_s * 1e3)} ms | - |',
                  f'| missed periods (> {_f(period.missed_threshold_s * 1e3, 0)} ms) | '
                  f'{period.missed} of {period.count} | 0 |',
                  f'| latency sample -> command p50 | {_f(latency.p50_s * 1e3)} ms | - |',
                  f'| latency sample -> command p99 | {_f(latency.p99_s * 1e3)} ms | <= 5 ms |',
                  f'| latency max | {_f(latency.max_s * 1e3)} ms | - |', '',
                  'Latency pairs each command with the newest sample emitted before it; it '
                  'is the loop delay while it stays below the 10 ms sample period.', '']
    else:
        lines += ['No device event log (real stimulator): period and latency not measured.', '']
    lines += ['| process | CPU (% of one core) | RSS (MB) | wall (s) |', '|---|---|---|---|']
    total = 0.0
    for name, cpu in session.graph.cpu.items():
        lines.append(f'| {name} | {_f(cpu["cpu_pct"], 1)} | {_f(cpu["rss_mb"], 0)} | '
                     f'{_f(cpu["wall_s"], 0)} |')
        if name in GRAPH_NODES:
            total += cpu['cpu_pct']
    lines += [f'| graph ({", ".join(GRAPH_NODES)}) | {_f(total, 1)} | | |', '',
              'Target: the whole graph under 30 % of one core.', '']
    return lines


def check_section(session) -> list[str]:
    """Tabulate the tuning check on the person (the subject file's check: report)."""
    from wrist_fes.storage.subject import load_subject
    check = session.check
    if check is None:
        return ['## Tuning check on the person', '', 'The check did not run.', '']
    subject = load_subject(session.subject_yaml)
    lines = ['## Tuning check on the person', '',
             f'{check.summary()}. Steps to {subject.check.get("reference_deg", math.nan):.1f} '
             'deg on the measured angle; bounds: '
             f'{subject.check.get("bounds", "")}. Verified gains: kp '
             f'{subject["control.kp"]:.6g}, ki {subject["control.ki"]:.6g}, kd '
             f'{subject["control.kd"]:.6g} (control.verified {subject["control.verified"]}).',
             '', '| round | gains x | step | overshoot (%) | settling 5 % (s) | '
             'RMSE last 2 s (deg) | sign changes | result |', '|---' * 8 + '|']
    for k, r in enumerate(check.rounds, 1):
        for j, st in enumerate(r.steps, 1):
            result = ', '.join(st.failures) if st.failures else ('slow' if st.slow else 'ok')
            lines.append(f'| {k} | {r.factor:.3g} | {j} | {_f(st.overshoot_pct, 1)} | '
                         f'{_f(st.settling_s)} | {_f(st.ss_rmse_deg, 3)} | {st.sign_changes} | '
                         f'{result} |')
    return lines + ['']


def write_report(session) -> Path:
    """Write ``report.md`` (and figures) into the run folder; return its path."""
    out: Path = session.out
    figures = out / 'figures'
    figures.mkdir(exist_ok=True)
    plan = session.plan
    lines = [f'# wrist_fes run: subject {plan.subject} (virtual)' if session.port is None
             else f'# wrist_fes run: {plan.subject} on {session.port}', '',
             f'Identification: {plan.id_trials} trials, {plan.id_rest_s:g} s rest, then '
             f'{plan.excitation_trials} excitation trial(s) of {plan.excitation_s:g} s. '
             f'Tracking: {plan.track_trials} x {plan.track_s:g} s at '
             + ', '.join(f'{r:g}' for r in session.references) + ' deg. Seed '
             f'{plan.seed}. Subject file: `{session.subject_yaml.name}`.', '',
             f'References: {session.references_text}.', '']
    if session.failed:
        lines += [f'**The run failed: {session.failed}**', '']
    sections = (lambda: identification_section(session, figures),
                lambda: check_section(session),
                lambda: tracking_section(session, figures),
                lambda: profiles_section(session, figures), lambda: realtime_section(session))
    for section in sections:
        try:
            lines += section()
        except (WristFesError, OSError, ValueError, KeyError) as err:
            lines += [f'(section failed: {err!r})', '']
    if session.tune_json:
        lines += ['## Tuned gains', '', '```json', json.dumps(session.tune_json, indent=1)[:4000],
                  '```', '']
    lines += ['## Files', '', '- `bag/`: every topic of the run (recorder, MCAP)',
              '- `identification/`: the session bag, subject file and fit figures',
              f'- `{session.subject_yaml.name}`: the subject file the controller ran with',
              "- `device_events.jsonl`: the virtual device's pulses, commands and true angle",
              "- `logs/`: each process's output", '']
    path = out / 'report.md'
    path.write_text('\n'.join(lines), encoding='utf-8')
    return path
