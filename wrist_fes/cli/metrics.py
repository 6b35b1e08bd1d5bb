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

When the bag holds a played profile (``reference_profile/progress`` and
``reference_profile/profile``, the ``reference_profile`` node), the trajectory
metrics follow (wrist_fes.control.trajectory): RMSE, max error, bias, lag and the
RMSE without the lag, per section of each play (per repetition of a repeated
task), on the filtered angle as recorded; the steps of a profile are not cut into
step trials.
"""

import argparse
import json
from pathlib import Path
import sys

import numpy as np

from wrist_fes.control.tracking import find_tracking_trials, format_summary, format_trials
from wrist_fes.control.tracking import report_dict, summarize_by_reference
from wrist_fes.control.trajectory import format_metrics, hold_reference, metrics_dict
from wrist_fes.control.trajectory import running_segments, trajectory_metrics
from wrist_fes.control.trajectory import TrajectoryMetrics
from wrist_fes.errors import BagError
from wrist_fes.storage import bag_reader

REFERENCE_TOPIC = 'wrist/reference'
ANGLE_TOPIC = 'wrist/angle'
PROGRESS_TOPIC = 'reference_profile/progress'
PROFILE_TOPIC = 'reference_profile/profile'
RUNNING = 1.0  # the player's RUNNING code on the progress topic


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


def trajectory_rows(bags, ref, angle) -> list[TrajectoryMetrics]:
    """
    Return the trajectory metrics per section of every profile played in ``bags``.

    Each play (a start after the profile was idle, done or stopped, or a new profile)
    is numbered; a row's label is '<kind> <play>: <section>'. Empty without profiles.
    """
    present = bag_reader.bag_topics(bags)
    if bag_reader.absolute(PROGRESS_TOPIC) not in present or \
            bag_reader.absolute(PROFILE_TOPIC) not in present:
        return []
    infos: list[tuple[float, dict]] = []
    progress: list[tuple[float, list]] = []
    for topic, t_ns, msg in bag_reader.read_messages(bags, [PROGRESS_TOPIC, PROFILE_TOPIC]):
        if topic == PROFILE_TOPIC:
            infos.append((t_ns * 1e-9, json.loads(msg.data)))
        else:
            progress.append((t_ns * 1e-9, list(msg.data)))
    plays: list[dict] = []
    t, running, play, section = [], [], [], []
    info_k, last_key, last_state = 0, None, None
    for when, data in progress:
        while info_k + 1 < len(infos) and infos[info_k + 1][0] <= when:
            info_k += 1
        if not infos or infos[info_k][0] > when:
            continue
        info = infos[info_k][1]
        state = data[0]
        if state == RUNNING and (last_state != RUNNING and last_state != 2.0
                                 or info['key'] != last_key):
            plays.append(info)
        last_key, last_state = info['key'], state
        if plays:
            t.append(when)
            running.append(state == RUNNING)
            play.append(len(plays) - 1)
            section.append(int(data[3]))
    rows = []
    for seg in running_segments(t, running, play, section):
        inside = (angle.t_s >= seg.start_s) & (angle.t_s < seg.end_s)
        if int(inside.sum()) < 10:
            continue
        at = angle.t_s[inside]
        r = hold_reference(ref.t_s, ref.values, at)
        keep = np.isfinite(r)
        info = plays[seg.profile]
        label = (f'{info["profile"]["kind"]} {seg.profile + 1}: '
                 f'{info["sections"][seg.section]["label"]}')
        rows.append(trajectory_metrics(at[keep], r[keep], angle.values[inside][keep], label))
    return rows


def run(args: argparse.Namespace) -> int:
    """Print the metrics; BagError (missing topics, no trials) becomes exit code 2."""
    series = bag_reader.read_series(args.bags, [args.reference_topic, args.angle_topic])
    ref, angle = series[args.reference_topic], series[args.angle_topic]
    rows = trajectory_rows(args.bags, ref, angle)
    trials = find_tracking_trials(ref.t_s, ref.values, angle.t_s, angle.values,
                                  duration_s=args.duration)
    if rows:  # steps inside a played profile are not step trials
        trials = [t for t in trials if not any(r.start_s - 0.2 <= t.start_s
                                               <= r.start_s + r.duration_s for r in rows)]
    if args.complete_only:
        trials = [t for t in trials if t.complete]
    if not trials and not rows:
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
        report['trajectories'] = metrics_dict(rows)
        print(json.dumps(report, indent=2, allow_nan=False))
    else:
        if trials:
            t0 = trials[0].start_s
            print(format_trials(metrics, [t.start_s - t0 for t in trials]))
            print(format_summary(summaries))
        if rows:
            print('Trajectories (per section of each played profile; on the recorded angle; '
                  'start in s since the epoch):\n')
            print(format_metrics(rows))
        short = sum(1 for t in trials if not t.complete)
        if short:
            print(f'{short} trial(s) were cut short by the next reference change '
                  f'(shorter than {args.duration:g} s).')
    sys.stdout.flush()
    return 0
