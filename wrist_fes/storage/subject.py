# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The subject parameter file: one YAML per person, in ROS parameter format.

Every node starts with ``--ros-args --params-file <subject>.yaml``. The file
holds ``/**: ros__parameters:`` with the keys of :data:`SCHEMA` (dotted names
are nested YAML maps). The schema is the single source of every key's type,
allowed range and unit: nodes declare their ROS parameters from it, the loader
validates against it, and the writer prints its units as comments.
"""

from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

from wrist_fes.errors import ConfigError
from wrist_fes.paper import TABLE1, TABLE2
from wrist_fes.param_spec import by_name, check_all, ParamSpec
# Two YAML libraries, on purpose: PyYAML (YAML 1.1, libyaml) reads a subject file the way
# ROS 2's parameter parser does (YAML 1.1 scalars: a file that loads here loads in
# --params-file alike); ruamel.yaml (cli/tune.py, storage/bag_*.py) rewrites files in place
# keeping their comments and key order, which PyYAML cannot.
import yaml

STRUCTURES = ('wiener1', 'wiener1_delay', 'wiener2_delay', 'hammerstein_wiener')

Key = ParamSpec  # a subject-file key is a parameter spec (wrist_fes.param_spec)
LIVE = ('control.kp', 'control.ki', 'control.kd', 'control.n', 'control.feedforward',
        'control.slew_us_per_s', 'control.offset_us',
        'control.setpoint_weight')  # changeable while wiener_pid runs

SCHEMA: tuple[Key, ...] = (
    Key('subject.id', 'str', doc='subject code (no names)'),
    Key('model.structure', 'str', doc='model structure', choices=STRUCTURES),
    Key('model.sample_time_s', 'float', 0.001, 0.1, 's', 'model sample time'),
    Key('model.delay_samples', 'int', 0, 20, 'samples', 'pure input delay nk beyond one sample'),
    Key('model.linear_b', 'float[]', -1e6, 1e6, '-', 'B(z) coefficients b0, b1, ...'),
    Key('model.linear_f', 'float[]', -2.0, 2.0, '-',
        'F(z) = 1 - f1 z^-1 - f2 z^-2 ...: f1, f2, ...'),
    Key('model.input_gain', 'float[]', -1e6, 1e6, '-',
        'Hammerstein input polynomial c1, c2, ... on u/350 ([1.0]: identity)',
        required=False, default=[1.0]),
    Key('model.sigmoid_a_deg', 'float', 1.0, 90.0, 'deg', 'sigmoid ceiling a (Eq. 2)'),
    Key('model.sigmoid_b', 'float', 1e-6, 1e9, 'linear-block units', 'sigmoid scale b (Eq. 2)'),
    Key('model.sigmoid_x0', 'float', -1e9, 1e9, 'linear-block units',
        'sigmoid centre x0 (Eq. 2)'),
    Key('stimulation.pw_max_us', 'float', 1.0, 350.0, 'us', 'pulse-width ceiling'),
    Key('stimulation.amplitude_ma', 'float', 1.0, 50.0, 'mA',
        'constant current amplitude (the stimulator is configured with it)'),
    Key('stimulation.frequency_hz', 'float', 1.0, 100.0, 'Hz',
        'pulse rate (the stimulator is configured with it)'),
    Key('safety.angle_max_deg', 'float', 5.0, 90.0, 'deg',
        'flexion above this stops stimulation'),
    Key('safety.feedback_timeout_s', 'float', 0.02, 1.0, 's',
        'angle older than this stops stimulation', required=False, default=0.1),
    Key('control.kp', 'float', 0.0, 1e3, 'us per linear-block unit', 'proportional gain'),
    Key('control.ki', 'float', 0.0, 1e4, 'us/s per linear-block unit', 'integral gain'),
    Key('control.kd', 'float', 0.0, 1e3, 'us*s per linear-block unit', 'derivative gain'),
    Key('control.n', 'float', 1.0, 1000.0, '1/s', 'derivative filter coefficient N'),
    Key('control.feedforward', 'bool', doc='add the inverse static model as feedforward',
        required=False, default=True),
    Key('control.slew_us_per_s', 'float', 0.0, 1e5, 'us/s',
        'pulse-width slew limit (0: none)', required=False, default=0.0),
    Key('control.mode', 'str', doc='control law: wiener (sigmoid inverse, paper Fig. 3) or '
        'plain (PID on degrees; gains in us per deg)', required=False, default='wiener',
        choices=('wiener', 'plain')),
    Key('control.offset_us', 'float', 0.0, 350.0, 'us',
        'dead-zone offset: pulse width added under the PID while the reference is above 0 '
        'deg (recruitment threshold compensation; needs feedforward false, below pw_max)',
        required=False, default=0.0),
    Key('control.setpoint_weight', 'float', 0.0, 1.0, '-',
        'beta of P = kp (beta reference - measurement): 1 P on the error (the paper), 0 P on '
        'the measurement only (no proportional kick on a reference step)', required=False,
        default=1.0),
    Key('control.verified', 'str', doc='fingerprint of the subject, model, stimulation and '
        'control values whose gains wrist-fes check verified on the person (none: never; '
        'wiener_pid refuses closed-loop control unless it matches)', required=False,
        default='none'),
    Key('oscillation.window_s', 'float', 0.5, 20.0, 's',
        'oscillation guard window: sign changes and error growth are counted within it',
        required=False, default=3.0),
    Key('oscillation.amplitude_deg', 'float', 0.2, 20.0, 'deg',
        'oscillation guard band: an error sign change counts from beyond +-this to beyond '
        'the other side', required=False, default=1.5),
    Key('oscillation.sign_changes', 'int', 2, 20, 'count',
        'error sign changes within the window that make an oscillation',
        required=False, default=4),
    Key('oscillation.growth_deg', 'float', 1.0, 60.0, 'deg',
        'rise of |error| within the window at a constant reference that makes a growing '
        'error', required=False, default=8.0),
    Key('oscillation.gain_factor', 'float', 0.1, 0.9, '-',
        'first event: every PID gain times this; a later event stops stimulation',
        required=False, default=0.5),
    # the step dynamics from the excitation block (all or none; absent without the block):
    # (wrist_fes.model.dynamics): delay, activation rising/falling, limb second order
    Key('dynamics.delay_s', 'float', 0.0, 0.5, 's',
        'delay from the stim/pulse_width command to the first response on wrist/angle',
        required=False),
    Key('dynamics.activation_tau_s', 'float', 0.005, 5.0, 's',
        'muscle activation time constant while it rises', required=False),
    Key('dynamics.deactivation_tau_s', 'float', 0.005, 5.0, 's',
        'muscle activation time constant while it falls', required=False),
    Key('dynamics.natural_frequency_rad_s', 'float', 0.5, 100.0, 'rad/s',
        'limb second order: natural frequency wn', required=False),
    Key('dynamics.damping_ratio', 'float', 0.05, 5.0, '-',
        'limb second order: damping ratio zeta (< 1: under-damped)', required=False),
    Key('dynamics.gain', 'float', 0.2, 5.0, '-',
        'static gain of the steps relative to the ramp model (1: the same)', required=False),
    Key('dynamics.fit_percent', 'float', -1000.0, 100.0, '%',
        'held-out % best fit (Eq. 3) of the dynamics on the excitation trials',
        required=False),
)
SCHEMA = tuple(replace(k, live=True) if k.name in LIVE else k for k in SCHEMA)
SCHEMA_BY_NAME: dict[str, Key] = by_name(SCHEMA)
DYNAMICS_KEYS = tuple(k.name for k in SCHEMA if k.name.startswith('dynamics.'))
STIMULATION = ('stimulation.amplitude_ma', 'stimulation.frequency_hz', 'stimulation.pw_max_us')
"""The stimulation settings: the stimulator is configured from the subject file only."""


REPORT_SECTIONS = ('fit', 'check')  # free-form reports in the file, not read by the nodes


@dataclass(frozen=True)
class Subject:
    """A validated subject file: flat dotted keys -> values, the fit report, the check report."""

    values: Mapping[str, Any]
    report: Mapping[str, Any] = field(default_factory=dict)
    check: Mapping[str, Any] = field(default_factory=dict)

    def __getitem__(self, name: str) -> Any:
        """Return the value of dotted key ``name``."""
        return self.values[name]


def _flatten(tree: Mapping[str, Any], prefix: str = '') -> dict[str, Any]:
    flat: dict[str, Any] = {}
    for key, value in tree.items():
        name = f'{prefix}{key}'
        if isinstance(value, Mapping) and name not in REPORT_SECTIONS \
                and name not in SCHEMA_BY_NAME:
            flat.update(_flatten(value, name + '.'))
        else:
            flat[name] = value
    return flat


def check_value(key: Key, value: Any, where: str = 'subject') -> Any:
    """
    Validate one value against its schema key; return it normalised.

    :raises ConfigError: naming the key, the bad value and the allowed range.
    """
    return key.check(value, where)


def _may_be_absent(name: str) -> bool:
    """Return True for an optional key without a default (absent stays absent)."""
    spec = SCHEMA_BY_NAME.get(name)
    return spec is not None and not spec.required and spec.default is None


def validate(flat: Mapping[str, Any], where: str = 'subject') -> dict[str, Any]:
    """
    Validate flat dotted keys against :data:`SCHEMA`; fill optional defaults.

    An optional key without a default (``dynamics.*``) stays absent when it is absent
    (or None).

    :raises ConfigError: for the first missing, mistyped or out-of-range key.
    """
    given = {k: v for k, v in flat.items() if not (v is None and _may_be_absent(k))}
    out = {k: v for k, v in check_all(SCHEMA, given, where).items()
           if not (v is None and _may_be_absent(k))}
    _check_consistency(out, where)
    return out


def _check_consistency(values: Mapping[str, Any], where: str) -> None:
    if not values['model.linear_f']:
        raise ConfigError(f'{where}: model.linear_f must hold at least one coefficient')
    if not values['model.linear_b']:
        raise ConfigError(f'{where}: model.linear_b must hold at least one coefficient')
    offset, pw_max = values['control.offset_us'], values['stimulation.pw_max_us']
    if offset >= pw_max:
        raise ConfigError(f'{where}: control.offset_us={offset} is out of range: allowed 0 up '
                          f'to below stimulation.pw_max_us={pw_max} us')
    if offset > 0.0 and values['control.feedforward']:
        raise ConfigError(f'{where}: control.offset_us={offset} needs control.feedforward '
                          'false: the static inverse already covers the dead zone')
    present = [name for name in DYNAMICS_KEYS if name in values]
    if present and len(present) != len(DYNAMICS_KEYS):
        missing = [name for name in DYNAMICS_KEYS if name not in values]
        raise ConfigError(f'{where}: {", ".join(present)} given without {", ".join(missing)}: '
                          'the dynamics.* keys come together (from the excitation block)')
    angle_max, ceiling = values['safety.angle_max_deg'], values['model.sigmoid_a_deg']
    if angle_max > ceiling + 30.0:
        raise ConfigError(f'{where}: safety.angle_max_deg={angle_max} is far above the model '
                          f'ceiling model.sigmoid_a_deg={ceiling}: allowed up to ceiling + 30 deg')


def load_subject(path: str | Path) -> Subject:
    """
    Read and validate a subject YAML file.

    :raises ConfigError: if the file is unreadable, not ROS parameter format, or a
        key is missing, mistyped or out of range.
    """
    where = str(path)
    try:
        tree = yaml.safe_load(Path(path).read_text(encoding='utf-8'))
    except OSError as err:
        raise ConfigError(f'{where}: cannot read subject file: {err}') from err
    except yaml.YAMLError as err:
        raise ConfigError(f'{where}: not valid YAML: {err}') from err
    return subject_from_tree(tree, where)


def subject_from_tree(tree: Any, where: str = 'subject') -> Subject:
    """Validate a parsed YAML tree ``{'/**': {'ros__parameters': {...}}}``."""
    if not isinstance(tree, Mapping) or len(tree) != 1:
        raise ConfigError(f'{where}: expected one top-level node key such as "/**"')
    params = next(iter(tree.values()))
    if not isinstance(params, Mapping) or 'ros__parameters' not in params:
        raise ConfigError(f'{where}: expected "ros__parameters:" under the node key')
    flat = _flatten(params['ros__parameters'])
    report = flat.pop('fit', {}) or {}
    check = flat.pop('check', {}) or {}
    unknown = sorted(set(flat) - set(SCHEMA_BY_NAME))
    if unknown:
        raise ConfigError(f'{where}: unknown key {unknown[0]}: allowed keys are '
                          + ', '.join(SCHEMA_BY_NAME))
    return Subject(values=validate(flat, where), report=report, check=check)


def subject_from_parameters(params: Mapping[str, Any], where: str = 'parameters') -> Subject:
    """Validate a node's dotted ROS parameters (as declared from :data:`SCHEMA`)."""
    return Subject(values=validate(params, where))


def _yaml_scalar(value: Any) -> str:
    return yaml.safe_dump(value, default_flow_style=True, width=1000).strip().removesuffix(
        '\n...').strip()


def subject_yaml_text(values: Mapping[str, Any], report: Mapping[str, Any] | None = None,
                      header: str = '') -> str:
    """
    Return the subject file text, with each key's unit and meaning as a comment.

    :param values: flat dotted keys (validated first).
    :param report: the fit report, written under ``fit:`` (scalars and lists only).
    :param header: comment lines for the top of the file.
    """
    checked = validate(values, 'subject being written')
    lines: list[str] = [f'# {line}'.rstrip() for line in header.splitlines()]
    lines += ['/**:', '  ros__parameters:']
    section = None
    for key in SCHEMA:
        if key.name not in checked:
            continue
        group, leaf = key.name.split('.', 1)
        if group != section:
            lines.append(f'    {group}:')
            section = group
        comment = f'{key.unit}; {key.doc}' if key.unit else key.doc
        lines.append(f'      {leaf}: {_yaml_scalar(checked[key.name])}  # {comment}')
    if report:
        lines.append('    fit:  # identification report (not read by the nodes)')
        for name, value in report.items():
            lines.append(f'      {name}: {_yaml_scalar(value)}')
    return '\n'.join(lines) + '\n'


def write_subject(path: str | Path, values: Mapping[str, Any],
                  report: Mapping[str, Any] | None = None, header: str = '') -> Path:
    """Validate and write a subject file; return its path."""
    path = Path(path)
    path.write_text(subject_yaml_text(values, report, header), encoding='utf-8')
    return path


def write_stimulation(path: str | Path, values: Mapping[str, Any],
                      header: str = '') -> Path:
    """
    Write a params file holding only the stimulation section; return its path.

    For the bridge (and the identification session) before a person has a subject
    file: ``values`` are the :data:`STIMULATION` keys, validated against the schema.

    :raises ConfigError: if a key is missing or out of range.
    """
    checked = check_all([SCHEMA_BY_NAME[n] for n in STIMULATION], values, 'stimulation file')
    lines = [f'# {line}'.rstrip() for line in header.splitlines()]
    lines += ['/**:', '  ros__parameters:', '    stimulation:']
    for name in STIMULATION:
        key = SCHEMA_BY_NAME[name]
        lines.append(f'      {name.split(".", 1)[1]}: {_yaml_scalar(checked[name])}  '
                     f'# {key.unit}; {key.doc}')
    path = Path(path)
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    return path


def paper_subject(code: str) -> dict[str, Any]:
    """
    Return the paper's identified model (Table 2) as flat subject values.

    Gains are placeholders to be replaced by ``wrist-fes tune``; pw_max is the
    paper's saturation pulse width (Table 1).
    """
    if code not in TABLE2:
        raise ConfigError(f'paper subject {code!r} unknown: allowed ' + ', '.join(TABLE2))
    f1, a, b, x0 = (TABLE2[code][k] for k in ('f1', 'a_deg', 'b', 'x0'))
    pw_sat = TABLE1[code]['pw_sat_us']
    return {
        'subject.id': f'paper_{code}', 'model.structure': 'wiener1',
        'model.sample_time_s': 0.02, 'model.delay_samples': 0, 'model.linear_b': [1.0],
        'model.linear_f': [f1], 'model.input_gain': [1.0], 'model.sigmoid_a_deg': a,
        'model.sigmoid_b': b, 'model.sigmoid_x0': x0, 'stimulation.pw_max_us': pw_sat,
        'stimulation.amplitude_ma': 25.0, 'stimulation.frequency_hz': 50.0,
        'safety.angle_max_deg': min(90.0, a + 5.0), 'safety.feedback_timeout_s': 0.1,
        'control.kp': 0.5, 'control.ki': 5.0, 'control.kd': 0.0, 'control.n': 20.0,
        'control.feedforward': True, 'control.slew_us_per_s': 0.0,
    }
