# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
``wrist-fes fit``: identify the Wiener model from ramp-trial bags; write the subject file.

Reads the pulse-width and angle topics (std_msgs/Float64) from any rosbag2 bag
(sqlite3 or MCAP, also one made by ``ros2 bag record``), finds the trials from
the pulse width (each ramp that leaves 0 and returns to 0 is one), fits every
structure on the same seeded 8/2 splits (wrist_fes.identification.fit), fits the
step dynamics on the session's excitation trials if it has any
(wrist_fes.identification.dynamics), and writes the subject YAML (ROS parameter
format, with the ``dynamics.*`` keys) and the PNG figures. The node
``identification`` runs the same pipeline (:mod:`wrist_fes.identification.pipeline`).
"""

import argparse
import json
from pathlib import Path
import sys

from wrist_fes.cli.arguments import int_at_least
from wrist_fes.identification.fit import DEFAULT_STRUCTURES, PAPER_BEST_FIT_PERCENT
from wrist_fes.identification.pipeline import ANGLE_TOPIC, APPLIED_PW_TOPIC, AUTO
from wrist_fes.identification.pipeline import COMMANDED_PW_TOPIC, dynamics_text, fit_bags
from wrist_fes.identification.pipeline import json_clean
from wrist_fes.identification.results import IdentificationReport
from wrist_fes.model.structures import ALL_STRUCTURES, WIENER_STRUCTURES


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
    outcome = fit_bags(args.bags, args.output, args.seed, args.subject_id,
                       args.pw_topic, args.angle_topic, structures, keep)
    report = outcome.report
    if args.figures is not None:
        from wrist_fes.report.fit_figures import write_figures
        write_figures(report, outcome.trials, args.figures)
    if args.json:
        out = report.to_json()
        out['subject_file'] = str(args.output) if args.output is not None else None
        out['figures_dir'] = str(args.figures) if args.figures is not None else None
        out['dynamics'] = (outcome.dynamics.to_json() if outcome.dynamics is not None
                           else {'skipped': outcome.dynamics_note})
        print(json.dumps(json_clean(out), allow_nan=False))
    else:
        print(_summary_text(report))
        print('dynamics (excitation block): '
              + (dynamics_text(outcome.dynamics) if outcome.dynamics is not None
                 else f'not fitted: {outcome.dynamics_note}'))
        if args.output is not None:
            print(f'subject file: {args.output}')
        else:
            print('no -o given: subject file not written', file=sys.stderr)
    return 0
