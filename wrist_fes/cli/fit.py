# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
``wrist-fes fit``: identify the Wiener model from ramp-trial bags; write the subject file.

Reads the pulse-width and angle topics (std_msgs/Float64) from any rosbag2 bag
(sqlite3 or MCAP, also one made by ``ros2 bag record``), finds the trials from
the pulse width (each ramp that leaves 0 and returns to 0 is one), fits every
structure on the same seeded 8/2 splits (wrist_fes.core.identification) and
writes the subject YAML (ROS parameter format) and the PNG figures. The node
``identification`` calls :func:`fit_bags` in-process at the end of a session.
"""

import argparse
import dataclasses
import json
import math
import os
from pathlib import Path
import sys
from typing import Any, List, Optional, Sequence, Tuple, Union

from wrist_fes.cli.arguments import int_at_least
from wrist_fes.core import bagio
from wrist_fes.core.errors import BagError, ConfigError, IdentificationError
from wrist_fes.core.identification import (DEFAULT_STRUCTURES, find_trials,
                                           IdentificationReport, identify, PAPER_BEST_FIT_PERCENT,
                                           STATUS_EXCLUDED, subject_report, subject_values,
                                           Trial)
from wrist_fes.core.structures import ALL_STRUCTURES, WIENER_STRUCTURES
from wrist_fes.core.subject import write_subject

APPLIED_PW_TOPIC = 'stim/applied_pulse_width'
COMMANDED_PW_TOPIC = 'stim/pulse_width'
ANGLE_TOPIC = 'wrist/angle'
AUTO = 'auto'

PathLike = Union[str, os.PathLike]


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``wrist-fes fit``."""
    parser.add_argument('bags', nargs='+', metavar='BAG', type=Path,
                        help='rosbag2 bag(s) (directory, .mcap or .db3) with the ramp trials')
    parser.add_argument('-o', '--output', metavar='SUBJECT.yaml', type=Path, default=None,
                        help='write the subject parameter file here (ROS parameter format)')
    parser.add_argument('--json', action='store_true',
                        help='print the fit report as one JSON object on stdout')
    parser.add_argument('--figures', metavar='DIR', type=Path, default=None,
                        help='write PNG figures (validation trials, static curve) here')
    parser.add_argument('--seed', type=int_at_least(0), default=0,
                        help='seed of the random identification/validation splits (>= 0)')
    parser.add_argument('--subject-id', default='subject',
                        help='subject code written as subject.id (a code, never a name)')
    parser.add_argument('--pw-topic', default=AUTO,
                        help=f'pulse-width topic (us): {APPLIED_PW_TOPIC}, {COMMANDED_PW_TOPIC}, '
                        f'or {AUTO} (the applied one if the bag has it)')
    parser.add_argument('--angle-topic', default=ANGLE_TOPIC, help='angle topic (deg)')
    parser.add_argument('--structures', default=','.join(DEFAULT_STRUCTURES),
                        help='comma-separated structures to fit: ' + ', '.join(ALL_STRUCTURES))
    parser.add_argument('--keep', default=AUTO,
                        help='structure to keep for the controller: auto (best held-out '
                        'fit) or one of ' + ', '.join(WIENER_STRUCTURES))


def _resolve_pw_topic(paths: Sequence[Path], pw_topic: Optional[str],
                      angle_topic: str) -> str:
    """Return the pulse-width topic to read; BagError names every missing topic."""
    present = bagio.bag_topics(paths)
    missing: List[str] = []
    if pw_topic in (None, AUTO):
        if bagio.absolute(APPLIED_PW_TOPIC) in present:
            pw_topic = APPLIED_PW_TOPIC
        elif bagio.absolute(COMMANDED_PW_TOPIC) in present:
            pw_topic = COMMANDED_PW_TOPIC
        else:
            missing.append(f'{APPLIED_PW_TOPIC} or {COMMANDED_PW_TOPIC}')
    elif bagio.absolute(pw_topic) not in present:
        missing.append(pw_topic)
    if bagio.absolute(angle_topic) not in present:
        missing.append(angle_topic)
    if missing:
        raise BagError(f'bag(s) {", ".join(map(str, paths))} lack topic(s) '
                       f'{"; ".join(missing)} (present: {", ".join(sorted(present)) or "none"})')
    assert pw_topic is not None
    return pw_topic


def load_trials(bag_paths: Sequence[PathLike], pw_topic: Optional[str] = None,
                angle_topic: str = ANGLE_TOPIC) -> Tuple[List[Trial], str]:
    """
    Read the bags and cut the ramp trials; return them and the pulse-width topic used.

    :raises BagError: naming missing topics or unreadable bags.
    :raises IdentificationError: if no ramp trial is found.
    """
    paths = [Path(p) for p in bag_paths]
    topic = _resolve_pw_topic(paths, pw_topic, angle_topic)
    series = bagio.read_series(paths, [topic, angle_topic])
    pw, angle = series[topic], series[angle_topic]
    if len(pw) < 2:
        raise IdentificationError(f'{topic} holds {len(pw)} message(s) in '
                                  f'{", ".join(map(str, paths))}: no ramp to fit')
    trials = _apply_session_flags(paths, find_trials(pw.t_s, pw.values, angle.t_s,
                                                     angle.values))
    if not trials:
        raise IdentificationError(f'no ramp trial in {topic} of {", ".join(map(str, paths))}: '
                                  'a trial is a pulse width that leaves 0 and returns to 0')
    return trials, topic


def _apply_session_flags(paths: Sequence[Path], trials: List[Trial]) -> List[Trial]:
    """Mark trials that lie in a part the session bag flagged as excluded (e.g. an abort)."""
    flagged = [part for part in bagio.bag_parts(paths) if part.excluded]
    if not flagged:
        return trials
    out = []
    for trial in trials:
        middle = 0.5 * (float(trial.t_s[0]) + float(trial.t_s[-1]))
        inside = any(part.start_s <= middle <= part.end_s for part in flagged)
        out.append(dataclasses.replace(trial, status=STATUS_EXCLUDED) if inside else trial)
    return out


def _write_yaml(path: Path, report: IdentificationReport, subject_id: str,
                sources: Sequence[Path]) -> Path:
    """Write the subject file atomically (temporary file, then rename)."""
    header = ('wrist_fes subject parameter file, written by wrist-fes fit\n'
              f'bags: {", ".join(map(str, sources))}\n'
              f'{report}\n'
              'Start every node with --ros-args --params-file <this file>.\n'
              'control.* are defaults: run wrist-fes tune on this file.')
    values = subject_values(report, subject_id)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f'.{path.name}.tmp')
    write_subject(tmp, values, subject_report(report), header)
    os.replace(tmp, path)
    return path


def fit_bags(bag_paths: Sequence[PathLike], output_yaml: Optional[PathLike] = None,
             figures_dir: Optional[PathLike] = None, seed: int = 0,
             subject_id: str = 'subject', pw_topic: Optional[str] = None,
             angle_topic: str = ANGLE_TOPIC, structures: Sequence[str] = DEFAULT_STRUCTURES,
             keep: Optional[str] = None) -> IdentificationReport:
    """
    Fit the bags' ramp trials; write the subject YAML and figures if paths are given.

    :param bag_paths: rosbag2 bags holding the pulse-width and angle topics.
    :param output_yaml: subject file to write (None: none written).
    :param figures_dir: folder for the PNG figures (None: none drawn).
    :param seed: seed of the splits.
    :param subject_id: subject code for subject.id.
    :param pw_topic: pulse-width topic (None or 'auto': applied if present, else commanded).
    :param angle_topic: angle topic (deg).
    :param structures: structures to fit.
    :param keep: force the kept structure (None: best held-out).
    :raises BagError: for unreadable bags or missing topics (named).
    :raises IdentificationError: if the trials are unusable.
    :raises ConfigError: if the subject file would not validate.
    """
    if not subject_id:
        raise ConfigError('subject_id must be a non-empty code')
    trials, _ = load_trials(bag_paths, pw_topic, angle_topic)
    report = identify(trials, seed=seed, structures=structures, keep=keep)
    if output_yaml is not None:
        _write_yaml(Path(output_yaml), report, subject_id, [Path(p) for p in bag_paths])
    if figures_dir is not None:
        from wrist_fes.core.fit_figures import write_figures
        write_figures(report, trials, figures_dir)
    return report


def _clean(value: Any) -> Any:
    """Return ``value`` with NaN/inf replaced by None (strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_clean(v) for v in value]
    return value


def _summary_text(report: IdentificationReport) -> str:
    lines = [f'trials: {len(report.trials)} fitted ({", ".join(report.trials)})']
    if report.excluded:
        lines.append('excluded: ' + ', '.join(f'{n} ({r})' for n, r in report.excluded))
    units = {'max_flexion_deg': 'deg', 'rise_time_s': 's', 'pw_thresh_us': 'us',
             'pw_sat_us': 'us'}
    lines.append('Table 1: ' + '; '.join(f'{k.rsplit("_", 1)[0]} {m:.2f} +- {s:.2f} {units[k]}'
                                         for k, (m, s) in report.summary))
    lines.append('')
    n_it = len(report.structures[0].iterations)
    head = ' | '.join(f'iteration {i + 1}' for i in range(n_it))
    lines.append(f'| structure | {head} | held-out mean +- sd | fit time (s) |')
    lines.append('|---' * (n_it + 3) + '|')
    for result in report.structures:
        cells = ' | '.join(f'{it.mean_percent:.2f} +- {it.sd_percent:.2f}'
                           for it in result.iterations)
        mean, sd = result.held_out
        mark = ' (kept)' if result.name == report.kept else ''
        lines.append(f'| {result.name}{mark} | {cells} | {mean:.2f} +- {sd:.2f} | '
                     f'{result.fit_time_s:.2f} |')
    paper = ' / '.join(f'{k} {v:.2f}' for k, v in PAPER_BEST_FIT_PERCENT.items())
    lines += ['', f'paper (Table 3, chosen iterations): {paper} %', str(report)]
    return '\n'.join(lines)


def run(args: argparse.Namespace) -> int:
    """Run ``wrist-fes fit``; return the exit code (errors raise WristFesError)."""
    structures = [s.strip() for s in args.structures.split(',') if s.strip()]
    keep = None if args.keep == AUTO else args.keep
    report = fit_bags(args.bags, args.output, args.figures, args.seed, args.subject_id,
                      args.pw_topic, args.angle_topic, structures, keep)
    if args.json:
        out = report.to_json()
        out['subject_file'] = str(args.output) if args.output is not None else None
        out['figures_dir'] = str(args.figures) if args.figures is not None else None
        print(json.dumps(_clean(out), allow_nan=False))
    else:
        print(_summary_text(report))
        if args.output is not None:
            print(f'subject file: {args.output}')
        else:
            print('no -o given: subject file not written', file=sys.stderr)
    return 0
