# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
``wrist-fes tune SUBJECT.yaml``: tune the PID gains on the subject's model, in place.

Reads and validates the subject file, tunes (Kp, Ki, Kd, N) on its model for
30 and 50 deg steps (wrist_fes.control.tuner), prints the gains before and after
with the metrics each predicts on the model, and rewrites ``control.kp``,
``control.ki``, ``control.kd``, ``control.n``, ``control.mode``,
``control.feedforward`` and ``control.offset_us`` in the same file. The rewrite is a
ruamel.yaml round trip: comments, key order and every other key stay as they were;
the new text is validated and read back before it replaces the file (atomically).

``--mode auto`` (default) tunes three control laws with the same tuner and cost:
the Wiener-inverse PID with and without feedforward, and a plain PID on degrees,
and keeps the one with the lowest cost. The laws without feedforward also tune
their dead-zone offset (``control.offset_us``, 0 up to the model's recruitment
threshold) unless ``--no-offset`` is given. ``--mode wiener`` tunes only the
Wiener-inverse PID (feedforward as the file sets it); ``--mode plain`` only the
plain PID. By default the cost is evaluated on muscle-like surrogates of the
model (its static curve first, its time constant split into two lags, 60 ms
and 120 ms of electromechanical delay, 15 % less and 15 % more gain:
:func:`~wrist_fes.control.tuner.robust_variants`), because a ramp-identified model
does not predict step responses on a person; ``--nominal`` tunes on the model
alone, as the paper did.
"""

import argparse
from dataclasses import asdict
import io
import json
import os
from pathlib import Path
import sys
import tempfile
from typing import Any, Dict, List, Optional, Sequence, Tuple

import numpy as np
from ruamel.yaml import YAML

from wrist_fes.cli.arguments import int_at_least
from wrist_fes.control.pid import PidGains
from wrist_fes.control.tracking import SS_NOTE, TrackingMetrics
from wrist_fes.control.tuner import NOMINAL, robust_variants, simulate_step
from wrist_fes.control.tuner import time_optimal_settling_s, tune, TuneResult
from wrist_fes.control.wiener_pid import WienerPid, WienerPidConfig
from wrist_fes.errors import ConfigError
from wrist_fes.model.wiener import WienerModel
from wrist_fes.storage.subject import load_subject, Subject

GAIN_KEYS = ('kp', 'ki', 'kd', 'n')


def _floats(text: str) -> List[float]:
    try:
        values = [float(v) for v in text.split(',') if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f'{text!r} is not a comma-separated list of '
                                         'numbers') from None
    if not values:
        raise argparse.ArgumentTypeError('at least one value is needed')
    return values


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``wrist-fes tune``."""
    parser.add_argument('subject', metavar='SUBJECT.yaml', type=Path,
                        help='subject parameter file; control.* is rewritten in place')
    parser.add_argument('--mode', choices=('auto', 'wiener', 'plain'), default='auto',
                        help='auto: tune the Wiener-inverse PID with and without feedforward '
                        'and a plain PID, keep the lowest cost; wiener or plain: that law only')
    parser.add_argument('--json', action='store_true',
                        help='print one JSON object (before/after gains, predicted metrics)')
    parser.add_argument('--dry-run', action='store_true', help='tune and print; do not write')
    parser.add_argument('--nominal', action='store_true',
                        help='tune on the model alone, as the paper (default: on '
                        'muscle-like surrogates of it)')
    parser.add_argument('--references', type=_floats, default=[30.0, 50.0],
                        help='step references in deg, comma-separated (default 30,50)')
    parser.add_argument('--evaluations', type=int_at_least(10), default=200,
                        help='cost evaluations of the optimiser per law (default 200)')
    parser.add_argument('--no-offset', action='store_true',
                        help='keep control.offset_us at 0 (default: the laws without '
                        'feedforward tune it)')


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


def rewrite_control(path: Path, gains: PidGains, mode: Optional[str] = None,
                    feedforward: Optional[bool] = None,
                    offset_us: Optional[float] = None) -> None:
    """
    Replace control.kp/ki/kd/n (and mode, feedforward, offset_us if given) in ``path``.

    Comments, key order and every other key stay (ruamel.yaml round trip). The new
    text is validated with :func:`load_subject` and read back before it atomically
    replaces the file.

    :raises ConfigError: if the file lacks the control map or the result is invalid.
    """
    yaml = YAML(typ='rt')
    yaml.preserve_quotes = True
    yaml.width = 4096
    tree = yaml.load(path.read_text(encoding='utf-8'))
    try:
        control = next(iter(tree.values()))['ros__parameters']['control']
    except (AttributeError, KeyError, StopIteration, TypeError) as err:
        raise ConfigError(f'{path}: no ros__parameters.control map to write the gains '
                          'into') from err
    for key in GAIN_KEYS:
        control[key] = _yaml_float(yaml, getattr(gains, key))
    expected = {}
    if mode is not None:
        control['mode'] = expected['control.mode'] = mode
    if feedforward is not None:
        control['feedforward'] = expected['control.feedforward'] = bool(feedforward)
    if offset_us is not None:
        control['offset_us'] = _yaml_float(yaml, offset_us)
        expected['control.offset_us'] = float(offset_us)
    out = io.StringIO()
    yaml.dump(tree, out)
    handle, tmp_name = tempfile.mkstemp(prefix=f'.{path.name}.', dir=str(path.parent))
    tmp = Path(tmp_name)
    try:
        with os.fdopen(handle, 'w', encoding='utf-8') as stream:
            stream.write(out.getvalue())
        written = load_subject(tmp)
        read_back = {k: written[k] for k in expected}
        if gains_of(written) != gains or read_back != expected:
            raise ConfigError(f'{path}: the rewrite reads back as {gains_of(written)} '
                              f'{read_back}, expected {gains} {expected}')
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def rewrite_gains(path: Path, gains: PidGains) -> None:
    """Replace control.kp/ki/kd/n only (see :func:`rewrite_control`)."""
    rewrite_control(path, gains)


def _variants_text(variants) -> str:
    return '; '.join(f'{v.structure}, +{v.extra_delay_samples} samples, gain {v.gain_scale:g}'
                     + (f', lag {v.extra_lag_s:.3f} s, time x{v.time_scale:g}'
                        if v.structure == 'static_first' else '') for v in variants)


def _law(mode: str, feedforward: bool, offset_us: float = 0.0) -> str:
    extra = ' + feedforward' if feedforward else (
        f' + offset {offset_us:g} us' if offset_us > 0.0 else '')
    return f'{mode}{extra}'


def candidates(mode: str, file_feedforward: bool,
               offset: bool = True) -> List[Tuple[str, bool, bool]]:
    """Return the (mode, feedforward, tune the offset) laws to tune for ``--mode``."""
    if mode == 'wiener':
        return [('wiener', file_feedforward, offset and not file_feedforward)]
    if mode == 'plain':
        return [('plain', False, offset)]
    return [('wiener', True, False), ('wiener', False, offset), ('plain', False, offset)]


def _text_report(path: Path, results: Sequence[TuneResult], chosen: TuneResult,
                 before: PidGains, before_metrics: Sequence[TrackingMetrics],
                 bounds: Sequence[float], written: bool, variants) -> str:
    lines = [f'wrist-fes tune {path}; plants: {_variants_text(variants)}', '',
             '| law | kp | ki | kd | n | cost | tuning (s) |', '|---' * 7 + '|']
    for r in results:
        g = r.gains
        mark = ' (chosen)' if r is chosen else ''
        lines.append(f'| {_law(r.mode, r.feedforward, r.offset_us)}{mark} | {g.kp:.6g} | '
                     f'{g.ki:.6g} | {g.kd:.6g} | {g.n:.6g} | {r.cost:.3f} | '
                     f'{r.elapsed_s:.1f} |')
    g = before
    lines += ['', f'before: kp {g.kp:.6g}, ki {g.ki:.6g}, kd {g.kd:.6g}, n {g.n:.6g}', '',
              f'Predicted on the model, 10 s steps from rest ({SS_NOTE}):', '',
              '| gains | reference (deg) | rise (s) | settling (s) | overshoot (%) | '
              'ss RMSE (deg) | time-optimal settling bound (s) |', '|---' * 7 + '|']
    for name, metrics in (('before', before_metrics), ('after', chosen.metrics)):
        for m, bound in zip(metrics, bounds):
            lines.append(f'| {name} | {m.reference_deg:g} | {m.rise_time_s:.3f} | '
                         f'{m.settling_time_s:.3f} | {m.overshoot_pct:.2f} | '
                         f'{m.ss_rmse_deg:.3f} | {bound:.3f} |')
    lines.append('')
    if written:
        lines.append(f'wrote control.kp/ki/kd/n, mode={chosen.mode}, feedforward='
                     f'{str(chosen.feedforward).lower()}, offset_us={chosen.offset_us:g} to '
                     f'{path} (comments and other keys kept)')
    else:
        lines.append('dry run: nothing written')
    return '\n'.join(lines)


def _result_dict(result: TuneResult) -> Dict[str, Any]:
    return {'mode': result.mode, 'feedforward': result.feedforward,
            'offset_us': result.offset_us, 'gains': asdict(rounded(result.gains)),
            'cost': result.cost,
            'evaluations': result.evaluations, 'elapsed_s': result.elapsed_s}


def run(args: argparse.Namespace) -> int:
    """Tune every candidate law, keep the lowest cost, and (unless a dry run) rewrite."""
    subject = load_subject(args.subject)
    model = WienerModel.from_subject(subject)
    variants = NOMINAL if args.nominal else robust_variants(model)
    file_config = WienerPidConfig.from_subject(subject)
    results = []
    laws = candidates(args.mode, file_config.feedforward, offset=not args.no_offset)
    for mode, feedforward, offset in laws:
        results.append(tune(model, file_config.pw_max_us, tuple(args.references), mode=mode,
                            feedforward=feedforward, angle_max_deg=file_config.angle_max_deg,
                            slew_us_per_s=file_config.slew_us_per_s,
                            max_evaluations=args.evaluations, variants=variants,
                            offset=offset))
    chosen = min(results, key=lambda r: r.cost)
    after = rounded(chosen.gains)
    before = gains_of(subject)
    before_metrics = predict(model, file_config, args.references)
    bounds = [time_optimal_settling_s(model, ref, file_config.pw_max_us)
              for ref in args.references]
    write = not args.dry_run
    if write:
        rewrite_control(args.subject, after, chosen.mode, chosen.feedforward,
                        chosen.offset_us)
    if args.json:
        report = {'subject': str(args.subject), 'mode': chosen.mode,
                  'feedforward': chosen.feedforward, 'offset_us': chosen.offset_us,
                  'written': write,
                  'plants': [asdict(v) for v in variants],
                  'candidates': [_result_dict(r) for r in results],
                  'before': {'gains': asdict(before), 'mode': file_config.mode,
                             'feedforward': file_config.feedforward,
                             'predicted': _metrics_dict(before_metrics)},
                  'after': {'gains': asdict(after), 'predicted': _metrics_dict(chosen.metrics)},
                  'time_optimal_settling_s': [b if b == b else None for b in bounds],
                  'note': SS_NOTE, 'cost': chosen.cost,
                  'evaluations': sum(r.evaluations for r in results),
                  'elapsed_s': sum(r.elapsed_s for r in results)}
        print(json.dumps(report, indent=2, allow_nan=False))
    else:
        print(_text_report(args.subject, results, chosen, before, before_metrics, bounds,
                           write, variants))
    sys.stdout.flush()
    return 0
