# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
``wrist-fes tune SUBJECT.yaml``: tune the PID gains on the subject's model, in place.

Reads and validates the subject file, tunes (Kp, Ki, Kd, N) on its model for
steps to the references (wrist_fes.control.tuner): the paper's 30 and 50 deg where
the model reaches them with margin, else 40 % and 60 % of the identified range
(:func:`wrist_fes.control.references.references_for`; ``--references`` overrides),
prints the gains before and after with the metrics each predicts on the model, and
rewrites ``control.kp``,
``control.ki``, ``control.kd``, ``control.n``, ``control.mode``,
``control.feedforward`` and ``control.offset_us`` in the same file. The rewrite is a
ruamel.yaml round trip: comments, key order and every other key stay as they were;
the new text is validated and read back before it replaces the file (atomically).

``--mode auto`` (default) tunes three control laws with the same tuner and cost:
the Wiener-inverse PID with and without feedforward, and a plain PID on degrees,
and keeps the one with the lowest cost among those that meet the constraints
(:mod:`wrist_fes.control.tuner`: predicted overshoot <= 2 % on the nominal plant,
gain margin >= 2, phase margin >= 45 deg, delay margin >= 40 ms over the
uncertainty set). The laws without feedforward also tune their dead-zone offset
(``control.offset_us``, 0 up to the model's recruitment threshold) unless
``--no-offset`` is given. ``--mode wiener`` tunes only the Wiener-inverse PID
(feedforward as the file sets it); ``--mode plain`` only the plain PID.

The plants (:mod:`wrist_fes.control.plants`): with identified step dynamics in
the file (``dynamics.*``) the nominal plant is those dynamics and the
uncertainty set is around them (:func:`~wrist_fes.control.plants.dynamics_variants`);
without them the nominal plant is the muscle-like surrogate of the ramp model and
the set is the surrogates (:func:`~wrist_fes.control.plants.robust_variants`) plus
two corners of the prior range of people
(:func:`~wrist_fes.control.plants.prior_variants`). ``--nominal`` tunes on the
model alone, as the paper did (the margins then hold on the model only).

When no law meets the constraints the command names what was missed and exits
with code 3 without writing; ``--fallback`` then writes the conservative
integral-only design instead (it meets stricter margins; it is slow). A new
tuning resets ``control.verified`` to none and removes an old ``check:`` report:
the gains must be verified on the person again (``wrist-fes check``).
"""

import argparse
from collections.abc import Sequence
from dataclasses import asdict, dataclass
import io
import json
import os
from pathlib import Path
import sys
import tempfile
from typing import Any

import numpy as np
from ruamel.yaml import YAML

from wrist_fes.cli.arguments import int_at_least
from wrist_fes.control.pid import PidGains
from wrist_fes.control.plants import dynamics_variants, identified_dynamics, NOMINAL, PlantVariant
from wrist_fes.control.plants import prior_variants, robust_variants, simulate_step
from wrist_fes.control.references import ReferenceChoice, references_for
from wrist_fes.control.tracking import SS_NOTE, TrackingMetrics
from wrist_fes.control.tuner import DesignCheck, time_optimal_settling_s, tune, TuneResult
from wrist_fes.control.verification import UNVERIFIED, VERIFIED_KEY
from wrist_fes.control.wiener_pid import WienerPid, WienerPidConfig
from wrist_fes.errors import ConfigError, TuningError
from wrist_fes.model.wiener import WienerModel
from wrist_fes.storage.subject import load_subject, Subject

GAIN_KEYS = ('kp', 'ki', 'kd', 'n')
EXIT_NO_DESIGN = 3
# beta of P = kp (beta r - m). 0: no proportional kick on a step. Offline on 8 family
# members (docs/control.md, the robustness benchmark) 0.5 settled faster on 6 and
# overshot 7.3 % on one; 0 overshot none of them.
SETPOINT_WEIGHT = 0.0


def _floats(text: str) -> list[float]:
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
    parser.add_argument('--references', type=_floats, default=None,
                        help='step references in deg, comma-separated (default: 30,50 where '
                        'the model reaches them with margin, else 40 %% and 60 %% of its '
                        'range)')
    parser.add_argument('--evaluations', type=int_at_least(10), default=200,
                        help='cost evaluations of the optimiser per law (default 200)')
    parser.add_argument('--no-offset', action='store_true',
                        help='keep control.offset_us at 0 (default: the laws without '
                        'feedforward tune it)')
    parser.add_argument('--setpoint-weight', type=float, default=SETPOINT_WEIGHT,
                        help='beta of P = kp (beta r - m), 0 to 1 (default 0: no '
                        'proportional kick on a step; --nominal: 1, the paper)')
    parser.add_argument('--fallback', action='store_true',
                        help='when no law meets the constraints, write the conservative '
                        'integral-only design (default: exit 3, write nothing)')


def _metrics_dict(metrics: Sequence[TrackingMetrics]) -> list[dict[str, Any]]:
    return [{k: (v if v == v else None) for k, v in asdict(m).items()} for m in metrics]


def predict(model: WienerModel, config: WienerPidConfig, references: Sequence[float],
            plant: PlantVariant = PlantVariant()) -> list[TrackingMetrics]:
    """Return the metrics of 10 s steps to ``references`` on ``plant`` with ``config``."""
    return [simulate_step(model, WienerPid(config, model), ref, 10.0, plant).metrics()
            for ref in references]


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


def rewrite_control(path: Path, gains: PidGains, mode: str | None = None,
                    feedforward: bool | None = None,
                    offset_us: float | None = None,
                    setpoint_weight: float | None = None) -> None:
    """
    Replace control.kp/ki/kd/n (and mode, feedforward, offset_us if given) in ``path``.

    ``control.verified`` becomes none and a ``check:`` report is removed (the new
    gains are not verified on the person). Comments, key order and every other key
    stay (ruamel.yaml round trip). The new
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
    control[VERIFIED_KEY.split('.')[1]] = UNVERIFIED  # new gains: not verified on the person
    next(iter(tree.values()))['ros__parameters'].pop('check', None)
    expected: dict[str, Any] = {}
    if mode is not None:
        control['mode'] = expected['control.mode'] = mode
    if feedforward is not None:
        control['feedforward'] = expected['control.feedforward'] = bool(feedforward)
    if offset_us is not None:
        control['offset_us'] = _yaml_float(yaml, offset_us)
        expected['control.offset_us'] = float(offset_us)
    if setpoint_weight is not None:
        control['setpoint_weight'] = _yaml_float(yaml, setpoint_weight)
        expected['control.setpoint_weight'] = float(setpoint_weight)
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


def _variants_text(variants: Sequence[PlantVariant]) -> str:
    return '; '.join(v.describe() for v in variants)


def _law(mode: str, feedforward: bool, offset_us: float = 0.0) -> str:
    extra = ' + feedforward' if feedforward else (
        f' + offset {offset_us:g} us' if offset_us > 0.0 else '')
    return f'{mode}{extra}'


def candidates(mode: str, file_feedforward: bool,
               offset: bool = True) -> list[tuple[str, bool, bool]]:
    """Return the (mode, feedforward, tune the offset) laws to tune for ``--mode``."""
    if mode == 'wiener':
        return [('wiener', file_feedforward, offset and not file_feedforward)]
    if mode == 'plain':
        return [('plain', False, offset)]
    return [('wiener', True, False), ('wiener', False, offset), ('plain', False, offset)]


def _check_lines(check: DesignCheck | None) -> list[str]:
    if check is None:
        return ['constraints: none (unconstrained tuning)']
    lines = ['| constraint | worst value | limit | where | met |', '|---' * 5 + '|']
    for c in check.constraints:
        lines.append(f'| {c.name} | {c.value:.3g} {c.unit} | {c.limit:g} {c.unit} | '
                     f'{c.where} | {"yes" if c.ok else "NO"} |')
    lines += ['', f'binding: {check.binding.text()}']
    return lines


def _law_row(r: TuneResult, chosen: TuneResult | None) -> str:
    g = r.gains
    mark = ' (chosen)' if r is chosen else ''
    binding = r.check.binding.name if r.check is not None else '-'
    status = r.status + (f' x{r.detune:.3g}' if r.status == 'detuned' else '')
    return (f'| {_law(r.mode, r.feedforward, r.offset_us)}{mark} | {status} | {g.kp:.6g} | '
            f'{g.ki:.6g} | {g.kd:.6g} | {g.n:.6g} | {r.cost:.3f} | {binding} | '
            f'{r.elapsed_s:.1f} |')


def _text_report(path: Path, results: Sequence[TuneResult], chosen: TuneResult,
                 before: PidGains, before_metrics: Sequence[TrackingMetrics],
                 bounds: Sequence[float], written: bool, plants: 'Plants',
                 errors: Sequence[str]) -> str:
    lines = [f'wrist-fes tune {path}', f'nominal plant: {plants.nominal.describe()}',
             f'cost plants: {_variants_text(plants.cost)}',
             f'uncertainty set: {_variants_text(plants.uncertainty)}', '',
             '| law | status | kp | ki | kd | n | cost | binding | tuning (s) |',
             '|---' * 9 + '|']
    lines += [_law_row(r, chosen) for r in results]
    lines += [f'error: {e}' for e in errors]
    g = before
    lines += ['', f'before: kp {g.kp:.6g}, ki {g.ki:.6g}, kd {g.kd:.6g}, n {g.n:.6g}', '',
              f'Constraints of the chosen design ({chosen.status}):', '']
    lines += _check_lines(chosen.check)
    lines += ['', f'Predicted on the nominal plant, 10 s steps from rest ({SS_NOTE}):', '',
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
                     f'{str(chosen.feedforward).lower()}, offset_us={chosen.offset_us:g}, '
                     f'setpoint_weight={chosen.setpoint_weight:g} to '
                     f'{path} (comments and other keys kept); control.verified=none: run '
                     'wrist-fes check on the person before closed-loop use')
    else:
        lines.append('dry run: nothing written')
    return '\n'.join(lines)


def _check_dict(check: DesignCheck | None) -> dict[str, Any] | None:
    if check is None:
        return None
    return {'ok': check.ok, 'binding': check.binding.text(),
            'constraints': [{'name': c.name, 'value': _finite(c.value), 'limit': c.limit,
                             'unit': c.unit, 'where': c.where, 'met': c.ok}
                            for c in check.constraints]}


def _finite(value: float) -> float | None:
    return value if value == value and abs(value) != float('inf') else None


def _result_dict(result: TuneResult) -> dict[str, Any]:
    return {'mode': result.mode, 'feedforward': result.feedforward,
            'offset_us': result.offset_us, 'setpoint_weight': result.setpoint_weight,
            'gains': asdict(rounded(result.gains)),
            'cost': result.cost, 'status': result.status, 'detune': result.detune,
            'check': _check_dict(result.check),
            'evaluations': result.evaluations, 'elapsed_s': result.elapsed_s}


@dataclass(frozen=True)
class Plants:
    """The plants of one tuning: nominal (overshoot), cost, uncertainty (margins)."""

    nominal: PlantVariant
    cost: tuple[PlantVariant, ...]
    uncertainty: tuple[PlantVariant, ...]


def plants_for(subject: Subject, model: WienerModel, nominal_only: bool = False) -> Plants:
    """
    Return the plants to tune on (module docstring): identified dynamics, or the surrogates.

    :param nominal_only: the model alone, as the paper (``--nominal``).
    """
    if nominal_only:
        return Plants(NOMINAL[0], NOMINAL, NOMINAL)
    identified = identified_dynamics(subject.values)
    if identified is not None:
        around = dynamics_variants(identified, model.sample_time_s)
        return Plants(identified, (identified,) + around, around)
    robust = robust_variants(model)
    return Plants(robust[0], robust, robust + prior_variants(model))


def run(args: argparse.Namespace) -> int:
    """Tune every candidate law, keep the lowest cost that meets the constraints, rewrite."""
    subject = load_subject(args.subject)
    model = WienerModel.from_subject(subject)
    plants = plants_for(subject, model, args.nominal)
    file_config = WienerPidConfig.from_subject(subject)
    choice: ReferenceChoice | None = None
    if args.references is None:
        choice = references_for(model, file_config.pw_max_us)
        args.references = list(choice.references_deg)
    source = choice.text if choice is not None else 'given by --references'
    results: list[TuneResult] = []
    fallbacks: list[TuneResult] = []
    errors: list[str] = []
    laws = candidates(args.mode, file_config.feedforward, offset=not args.no_offset)
    for mode, feedforward, offset in laws:
        try:
            results.append(tune(model, file_config.pw_max_us, tuple(args.references),
                                mode=mode, feedforward=feedforward,
                                angle_max_deg=file_config.angle_max_deg,
                                slew_us_per_s=file_config.slew_us_per_s,
                                max_evaluations=args.evaluations, variants=plants.cost,
                                offset=offset, nominal=plants.nominal,
                                uncertainty=plants.uncertainty,
                                setpoint_weight=1.0 if args.nominal else args.setpoint_weight))
        except TuningError as err:
            errors.append(f'{_law(mode, feedforward)}: {err}')
            if isinstance(err.fallback, TuneResult):
                fallbacks.append(err.fallback)
    if results:
        chosen = min(results, key=lambda r: r.cost)
    elif args.fallback and fallbacks:
        plain = [r for r in fallbacks if r.mode == 'plain']
        chosen = (plain or fallbacks)[0]  # integral action on degrees: the simplest law
        results = fallbacks
        for text in errors:
            print(f'wrist-fes tune: {text}', file=sys.stderr)
        print('wrist-fes tune: no law met the constraints; writing the conservative '
              'integral-only fallback (--fallback)', file=sys.stderr)
    else:
        for text in errors:
            print(f'wrist-fes tune: {text}', file=sys.stderr)
        print('wrist-fes tune: no law met the constraints; nothing written (--fallback '
              'writes the conservative integral-only design)', file=sys.stderr)
        return EXIT_NO_DESIGN
    after = rounded(chosen.gains)
    before = gains_of(subject)
    before_metrics = predict(model, file_config, args.references, plants.nominal)
    bounds = [time_optimal_settling_s(model, ref, file_config.pw_max_us)
              for ref in args.references]
    write = not args.dry_run
    if write:
        rewrite_control(args.subject, after, chosen.mode, chosen.feedforward,
                        chosen.offset_us, chosen.setpoint_weight)
    if args.json:
        report = {'subject': str(args.subject), 'mode': chosen.mode,
                  'feedforward': chosen.feedforward, 'offset_us': chosen.offset_us,
                  'setpoint_weight': chosen.setpoint_weight,
                  'written': write, 'status': chosen.status,
                  'nominal': asdict(plants.nominal),
                  'plants': [asdict(v) for v in plants.cost],
                  'uncertainty': [asdict(v) for v in plants.uncertainty],
                  'candidates': [_result_dict(r) for r in results], 'errors': errors,
                  'check': _check_dict(chosen.check),
                  'before': {'gains': asdict(before), 'mode': file_config.mode,
                             'feedforward': file_config.feedforward,
                             'predicted': _metrics_dict(before_metrics)},
                  'after': {'gains': asdict(after), 'predicted': _metrics_dict(chosen.metrics)},
                  'time_optimal_settling_s': [b if b == b else None for b in bounds],
                  'references': list(args.references),
                  'references_source': choice.source if choice is not None else 'argument',
                  'references_text': source,
                  'note': SS_NOTE, 'cost': chosen.cost,
                  'evaluations': sum(r.evaluations for r in results),
                  'elapsed_s': sum(r.elapsed_s for r in results)}
        print(json.dumps(report, indent=2, allow_nan=False))
    else:
        print(f'references: {source}')
        print(_text_report(args.subject, results, chosen, before, before_metrics, bounds,
                           write, plants, errors))
    sys.stdout.flush()
    return 0
