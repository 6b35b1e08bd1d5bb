# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
``wrist-fes tune SUBJECT.yaml``: tune the PID gains on the subject's model, in place.

Reads and validates the subject file, tunes (Kp, Ki, Kd, N) on its Wiener model
for 30 and 50 deg steps (wrist_fes.core.tuner), prints the gains before and
after with the metrics each predicts on the model, and rewrites ``control.kp``,
``control.ki``, ``control.kd`` and ``control.n`` in the same file. The rewrite
is a ruamel.yaml round trip: comments, key order and every other key stay as
they were. The new text is validated before it replaces the file (atomically).

By default the gains must also hold with one extra sample of delay and a
muscle 20 % weaker than identified, with 0.2 deg measurement noise (the
virtual person has delay, fatigue and noise); ``--nominal`` tunes on the model
alone, as the paper did. ``--mode plain`` tunes the baseline PID on degrees and
prints it; it never writes (the node runs only the Wiener-inverse law).
"""

import argparse
from dataclasses import asdict
import io
import json
import os
from pathlib import Path
import sys
import tempfile
from typing import Any, Dict, List, Sequence

import numpy as np
from ruamel.yaml import YAML

from wrist_fes.core.errors import ConfigError
from wrist_fes.core.pid import PidGains
from wrist_fes.core.subject import load_subject, Subject
from wrist_fes.core.tracking import SS_NOTE, TrackingMetrics
from wrist_fes.core.tuner import simulate_step, time_optimal_settling_s, tune, TuneResult
from wrist_fes.core.wiener import WienerModel
from wrist_fes.core.wiener_pid import WienerPid, WienerPidConfig

GAIN_KEYS = ('kp', 'ki', 'kd', 'n')
ROBUST = {'extra_delays': (0, 1), 'gain_scales': (1.0, 0.8), 'noise_deg': 0.2}
NOMINAL = {'extra_delays': (0,), 'gain_scales': (1.0,), 'noise_deg': 0.0}


def _floats(text: str) -> List[float]:
    try:
        values = [float(v) for v in text.split(',') if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a comma-separated list of '
                                         'numbers') from None
    if not values:
        raise argparse.ArgumentTypeError('at least one value is needed')
    return values


def _evaluations(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not an integer (>= 10)') from None
    if value < 10:
        raise argparse.ArgumentTypeError(f'{value} is out of range: allowed >= 10')
    return value


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``wrist-fes tune``."""
    parser.add_argument('subject', metavar='SUBJECT.yaml', type=Path,
                        help='subject parameter file; control.* is rewritten in place')
    parser.add_argument('--mode', choices=('wiener', 'plain'), default='wiener',
                        help='wiener: the Wiener-inverse PID (written); plain: the baseline '
                        'PID on degrees (printed only)')
    parser.add_argument('--json', action='store_true',
                        help='print one JSON object (before/after gains, predicted metrics)')
    parser.add_argument('--dry-run', action='store_true', help='tune and print; do not write')
    parser.add_argument('--nominal', action='store_true',
                        help='tune on the model alone (no extra delay, mismatch or noise)')
    parser.add_argument('--references', type=_floats, default=[30.0, 50.0],
                        help='step references in deg, comma-separated (default 30,50)')
    parser.add_argument('--evaluations', type=_evaluations, default=300,
                        help='cost evaluations of the optimiser (default 300)')


def _metrics_dict(metrics: Sequence[TrackingMetrics]) -> List[Dict[str, Any]]:
    return [{k: (v if v == v else None) for k, v in asdict(m).items()} for m in metrics]


def predict(model: WienerModel, config: WienerPidConfig,
            references: Sequence[float]) -> List[TrackingMetrics]:
    """Return the metrics of 10 s steps to ``references`` on the model with ``config``."""
    return [simulate_step(model, WienerPid(config, model), ref).metrics() for ref in references]


def gains_of(subject: Subject) -> PidGains:
    """Return the subject file's current gains."""
    return PidGains(*(subject[f'control.{k}'] for k in GAIN_KEYS))


def rounded(gains: PidGains) -> PidGains:
    """Return the gains rounded to 6 significant digits (what the file will hold)."""
    return PidGains(*(float(f'{getattr(gains, k):.6g}') for k in GAIN_KEYS))


def _yaml_float(yaml: YAML, value: float) -> Any:
    """
    Return ``value`` as a round-trip scalar written in positional notation.

    ruamel.yaml would write 1e-05, which YAML 1.1 readers (PyYAML, so
    :func:`load_subject`) take for a string; 0.00001 is a float to every reader.
    """
    text = np.format_float_positional(float(value), trim='-')
    if '.' not in text:
        text += '.0'
    return yaml.load(f'v: {text}')['v']


def rewrite_gains(path: Path, gains: PidGains) -> None:
    """
    Replace control.kp/ki/kd/n in ``path``, keeping comments and every other key.

    The new text is validated with :func:`load_subject` before it atomically
    replaces the file.

    :raises ConfigError: if the file lacks the control map or the result is invalid.
    """
    yaml = YAML(typ='rt')
    yaml.preserve_quotes = True
    yaml.width = 4096
    text = path.read_text(encoding='utf-8')
    tree = yaml.load(text)
    try:
        control = next(iter(tree.values()))['ros__parameters']['control']
    except (AttributeError, KeyError, StopIteration, TypeError) as err:
        raise ConfigError(f'{path}: no ros__parameters.control map to write the gains '
                          'into') from err
    for key in GAIN_KEYS:
        control[key] = _yaml_float(yaml, getattr(gains, key))
    out = io.StringIO()
    yaml.dump(tree, out)
    handle, tmp_name = tempfile.mkstemp(prefix=f'.{path.name}.', dir=str(path.parent))
    tmp = Path(tmp_name)
    try:
        with os.fdopen(handle, 'w', encoding='utf-8') as stream:
            stream.write(out.getvalue())
        written = load_subject(tmp)
        if gains_of(written) != gains:
            raise ConfigError(f'{path}: the rewritten gains read back as {gains_of(written)}, '
                              f'expected {gains}')
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def _text_report(path: Path, result: TuneResult, before: PidGains,
                 before_metrics: Sequence[TrackingMetrics], bounds: Sequence[float],
                 written: bool, robustness: dict) -> str:
    lines = [f'wrist-fes tune {path} (mode {result.mode}, feedforward '
             f'{"on" if result.feedforward else "off"}; robustness: extra delays '
             f'{list(robustness["extra_delays"])} samples, plant gain '
             f'{list(robustness["gain_scales"])}, noise {robustness["noise_deg"]} deg)',
             f'tuned in {result.elapsed_s:.1f} s, {result.evaluations} evaluations, '
             f'cost {result.cost:.3f}', '',
             '| gains | kp | ki | kd | n |', '|---|---|---|---|---|']
    for name, g in (('before', before), ('after', result.gains)):
        lines.append(f'| {name} | {g.kp:.6g} | {g.ki:.6g} | {g.kd:.6g} | {g.n:.6g} |')
    lines += ['', f'Predicted on the model, 10 s steps from rest ({SS_NOTE}):', '',
              '| gains | reference (deg) | rise (s) | settling (s) | overshoot (%) | '
              'ss RMSE (deg) | time-optimal settling bound (s) |', '|---' * 7 + '|']
    for name, metrics in (('before', before_metrics), ('after', result.metrics)):
        for m, bound in zip(metrics, bounds):
            lines.append(f'| {name} | {m.reference_deg:g} | {m.rise_time_s:.3f} | '
                         f'{m.settling_time_s:.3f} | {m.overshoot_pct:.2f} | '
                         f'{m.ss_rmse_deg:.3f} | {bound:.3f} |')
    lines.append('')
    if written:
        lines.append(f'wrote control.kp/ki/kd/n to {path} (comments and other keys kept)')
    elif result.mode == 'plain':
        lines.append('plain-mode gains (us per deg) are not written: the node runs the '
                     'Wiener-inverse law')
    else:
        lines.append('dry run: nothing written')
    return '\n'.join(lines)


def run(args: argparse.Namespace) -> int:
    """Tune, print, and (wiener mode, not a dry run) rewrite the subject file."""
    subject = load_subject(args.subject)
    model = WienerModel.from_subject(subject)
    robustness = NOMINAL if args.nominal else ROBUST
    base = WienerPidConfig.from_subject(subject)
    if args.mode == 'plain':
        base = WienerPidConfig.from_subject(subject, mode='plain', feedforward=False)
    result = tune(model, base.pw_max_us, tuple(args.references), mode=args.mode,
                  feedforward=base.feedforward, angle_max_deg=base.angle_max_deg,
                  slew_us_per_s=base.slew_us_per_s, max_evaluations=args.evaluations,
                  **robustness)
    after = rounded(result.gains)
    before = gains_of(subject)
    before_config = WienerPidConfig.from_subject(subject)
    before_metrics = predict(model, before_config, args.references)
    bounds = [time_optimal_settling_s(model, ref, base.pw_max_us) for ref in args.references]
    write = args.mode == 'wiener' and not args.dry_run
    if write:
        rewrite_gains(args.subject, after)
    if args.json:
        report = {'subject': str(args.subject), 'mode': result.mode,
                  'feedforward': result.feedforward, 'written': write,
                  'robustness': {k: list(v) if isinstance(v, tuple) else v
                                 for k, v in robustness.items()},
                  'before': {'gains': asdict(before), 'predicted': _metrics_dict(before_metrics)},
                  'after': {'gains': asdict(after), 'predicted': _metrics_dict(result.metrics)},
                  'time_optimal_settling_s': bounds, 'note': SS_NOTE,
                  'cost': result.cost, 'evaluations': result.evaluations,
                  'elapsed_s': result.elapsed_s}
        print(json.dumps(report, indent=2))
    else:
        print(_text_report(args.subject, result, before, before_metrics, bounds, write,
                           robustness))
    sys.stdout.flush()
    return 0
