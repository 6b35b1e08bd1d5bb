# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
``wrist-fes metrics BAG``: tracking metrics per trial and per reference, like Table 4.

Reads ``wrist/reference`` and ``wrist/angle`` (std_msgs/Float64, deg) from one
or more rosbag2 bags (wrist_fes.storage.bag_format), cuts a trial at each step of the
reference to a new non-zero value (10 s, or until the next change), and prints
rise time (10-90 %), settling time (5 % band, stays inside), % overshoot,
steady-state RMSE over the last 5 s of each 10 s trial, and IAE: per trial,
then mean +- sd per reference (wrist_fes.control.tracking). ``--json`` prints the
same as one JSON object.
"""

import argparse
import json
from pathlib import Path
import sys

from wrist_fes.control.tracking import find_tracking_trials, format_summary, format_trials
from wrist_fes.control.tracking import report_dict, summarize_by_reference
from wrist_fes.errors import BagError
from wrist_fes.storage import bag_reader

REFERENCE_TOPIC = 'wrist/reference'
ANGLE_TOPIC = 'wrist/angle'


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a number (s)') from None
    if not value > 0.0:
        raise argparse.ArgumentTypeError(f'{value} is out of range: allowed > 0 s')
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``wrist-fes metrics``."""
    parser.add_argument('bags', nargs='+', metavar='BAG', type=Path,
                        help='rosbag2 bag(s) (directory, .mcap or .db3) of tracking trials')
    parser.add_argument('--json', action='store_true', help='print one JSON object')
    parser.add_argument('--duration', type=_positive, default=10.0,
                        help='trial length in s (default 10, as the paper)')
    parser.add_argument('--complete-only', action='store_true',
                        help='leave out trials cut short by the next reference change')
    parser.add_argument('--reference-topic', default=REFERENCE_TOPIC,
                        help=f'reference topic (deg), default {REFERENCE_TOPIC}')
    parser.add_argument('--angle-topic', default=ANGLE_TOPIC,
                        help=f'angle topic (deg), default {ANGLE_TOPIC}')


def run(args: argparse.Namespace) -> int:
    """Print the metrics; BagError (missing topics, no trials) becomes exit code 2."""
    series = bag_reader.read_series(args.bags, [args.reference_topic, args.angle_topic])
    ref, angle = series[args.reference_topic], series[args.angle_topic]
    trials = find_tracking_trials(ref.t_s, ref.values, angle.t_s, angle.values,
                                  duration_s=args.duration)
    if args.complete_only:
        trials = [t for t in trials if t.complete]
    if not trials:
        raise BagError(f'no tracking trials in {", ".join(map(str, args.bags))}: '
                       f'{args.reference_topic} never steps to a non-zero value with '
                       f'{args.angle_topic} samples after it')
    metrics = [t.metrics() for t in trials]
    summaries = summarize_by_reference(metrics)
    if args.json:
        report = report_dict(metrics, summaries)
        for entry, trial in zip(report['trials'], trials):
            entry['start_s'] = trial.start_s
            entry['complete'] = trial.complete
        print(json.dumps(report, indent=2, allow_nan=False))
    else:
        t0 = trials[0].start_s
        print(format_trials(metrics, [t.start_s - t0 for t in trials]))
        print(format_summary(summaries))
        short = sum(1 for t in trials if not t.complete)
        if short:
            print(f'{short} trial(s) were cut short by the next reference change '
                  f'(shorter than {args.duration:g} s).')
    sys.stdout.flush()
    return 0
