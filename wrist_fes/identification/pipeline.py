# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The identification pipeline: session bags -> trials -> fits -> subject file and fit report.

Used by ``wrist-fes fit`` and by the ``identification`` node at the end of a session;
the subject YAML and its fit report (``<subject>.fit.json``) are written side by side,
so a later report reads the fit instead of repeating it.

A session bag holds ramp trials (parts ``trial k``) and, after them, excitation
trials (parts ``excitation k``, :mod:`wrist_fes.identification.excitation`). The
ramps go to the paper's fit (:func:`~wrist_fes.identification.fit.identify`,
unchanged); the excitation trials to the dynamics fit
(:func:`~wrist_fes.identification.dynamics.fit_dynamics`) behind the kept ramp
model, on the commanded pulse width (``stim/pulse_width``, what a controller drives)
where the bag has it. Its result goes into the ``dynamics.*`` keys of the subject
file and the ``dynamics`` section of the fit report; a bag without excitation trials
gives a subject file without them.
"""

from collections.abc import Mapping, Sequence
import dataclasses
from dataclasses import dataclass
import json
import math
import os
from pathlib import Path
from typing import Any, Union

from wrist_fes.errors import BagError, ConfigError, IdentificationError
from wrist_fes.identification.dynamics import DynamicsFit, fit_dynamics
from wrist_fes.identification.excitation import is_excitation
from wrist_fes.identification.export import subject_report, subject_values
from wrist_fes.identification.fit import DEFAULT_STRUCTURES, identify
from wrist_fes.identification.results import IdentificationReport
from wrist_fes.identification.trials import find_trials, STATUS_EXCLUDED, Trial
from wrist_fes.model.structures import SAMPLE_TIME_S
from wrist_fes.storage import bag_reader
from wrist_fes.storage.files import write_atomic
from wrist_fes.storage.subject import write_subject


APPLIED_PW_TOPIC = 'stim/applied_pulse_width'
COMMANDED_PW_TOPIC = 'stim/pulse_width'
ANGLE_TOPIC = 'wrist/angle'
AUTO = 'auto'


PathLike = Union[str, os.PathLike]
FIT_REPORT_SUFFIX = '.fit.json'


def _resolve_pw_topic(paths: Sequence[Path], pw_topic: str | None,
                      angle_topic: str) -> str:
    """Return the pulse-width topic to read; BagError names every missing topic."""
    present = bag_reader.bag_topics(paths)
    missing: list[str] = []
    if pw_topic is None or pw_topic == AUTO:
        if bag_reader.absolute(APPLIED_PW_TOPIC) in present:
            pw_topic = APPLIED_PW_TOPIC
        elif bag_reader.absolute(COMMANDED_PW_TOPIC) in present:
            pw_topic = COMMANDED_PW_TOPIC
        else:
            missing.append(f'{APPLIED_PW_TOPIC} or {COMMANDED_PW_TOPIC}')
    elif bag_reader.absolute(pw_topic) not in present:
        missing.append(pw_topic)
    if bag_reader.absolute(angle_topic) not in present:
        missing.append(angle_topic)
    if missing:
        raise BagError(f'bag(s) {", ".join(map(str, paths))} lack topic(s) '
                       f'{"; ".join(missing)} (present: {", ".join(sorted(present)) or "none"})')
    assert pw_topic is not None
    return pw_topic


@dataclass(frozen=True)
class SessionTrials:
    """
    The trials of a session: ramps (for the paper's fit) and excitation trials.

    ``topic`` is the pulse-width topic of the ramps; ``excitation_topic`` that of the
    excitation trials (the commanded one where the bag has it).
    """

    ramps: tuple[Trial, ...]
    excitation: tuple[Trial, ...]
    topic: str
    excitation_topic: str


def _excitation_parts(paths: Sequence[Path]) -> list[tuple[float, float]]:
    return [(part.start_s, part.end_s) for part in bag_reader.bag_parts(paths)
            if is_excitation(part.label)]


def _inside(trial: Trial, spans: Sequence[tuple[float, float]]) -> bool:
    middle = 0.5 * (float(trial.t_s[0]) + float(trial.t_s[-1]))
    return any(start <= middle <= end for start, end in spans)


def _renamed(trials: Sequence[Trial], prefix: str) -> list[Trial]:
    return [dataclasses.replace(t, name=f'{prefix}{k + 1:02d}') for k, t in enumerate(trials)]


def _cut(paths: Sequence[Path], topic: str, angle_topic: str,
         hold_offset_s: float = 0.0) -> list[Trial]:
    series = bag_reader.read_series(paths, [topic, angle_topic])
    pw, angle = series[topic], series[angle_topic]
    if len(pw) < 2:
        raise IdentificationError(f'{topic} holds {len(pw)} message(s) in '
                                  f'{", ".join(map(str, paths))}: no ramp to fit')
    return _apply_session_flags(paths, find_trials(pw.t_s, pw.values, angle.t_s,
                                                   angle.values, hold_offset_s=hold_offset_s))


def load_session(bag_paths: Sequence[PathLike], pw_topic: str | None = None,
                 angle_topic: str = ANGLE_TOPIC) -> SessionTrials:
    """
    Read the bags and cut the ramp and the excitation trials.

    :raises BagError: naming missing topics or unreadable bags.
    :raises IdentificationError: if no ramp trial is found.
    """
    paths = [Path(p) for p in bag_paths]
    topic = _resolve_pw_topic(paths, pw_topic, angle_topic)
    spans = _excitation_parts(paths)
    trials = _cut(paths, topic, angle_topic)
    ramps = _renamed([t for t in trials if not _inside(t, spans)], 'trial')
    if not ramps:
        raise IdentificationError(f'no ramp trial in {topic} of {", ".join(map(str, paths))}: '
                                  'a trial is a pulse width that leaves 0 and returns to 0')
    excitation_topic = topic
    excitation: list[Trial] = []
    if spans:
        commanded = bag_reader.absolute(COMMANDED_PW_TOPIC) in bag_reader.bag_topics(paths)
        if commanded and pw_topic in (None, AUTO):
            excitation_topic = COMMANDED_PW_TOPIC
        # steps: a command within half a sample of a grid point applies from that point
        source = _cut(paths, excitation_topic, angle_topic, 0.5 * SAMPLE_TIME_S)
        excitation = _renamed([t for t in source if _inside(t, spans)], 'excitation')
    return SessionTrials(tuple(ramps), tuple(excitation), topic, excitation_topic)


def load_trials(bag_paths: Sequence[PathLike], pw_topic: str | None = None,
                angle_topic: str = ANGLE_TOPIC) -> tuple[list[Trial], str]:
    """
    Read the bags and cut the ramp trials; return them and the pulse-width topic used.

    Excitation trials (parts labelled ``excitation k``) are left out: see
    :func:`load_session`.

    :raises BagError: naming missing topics or unreadable bags.
    :raises IdentificationError: if no ramp trial is found.
    """
    session = load_session(bag_paths, pw_topic, angle_topic)
    return list(session.ramps), session.topic


def _apply_session_flags(paths: Sequence[Path], trials: list[Trial]) -> list[Trial]:
    """Mark trials that lie in a part the session bag flagged as excluded (e.g. an abort)."""
    flagged = [part for part in bag_reader.bag_parts(paths) if part.excluded]
    if not flagged:
        return trials
    out = []
    for trial in trials:
        middle = 0.5 * (float(trial.t_s[0]) + float(trial.t_s[-1]))
        inside = any(part.start_s <= middle <= part.end_s for part in flagged)
        out.append(dataclasses.replace(trial, status=STATUS_EXCLUDED) if inside else trial)
    return out


SESSION_KEY = 'wrist_fes.session'  # bag custom_data: the session's settings (JSON)
SESSION_STIMULATION = ('stimulation.amplitude_ma', 'stimulation.frequency_hz')


def session_stimulation(bag_paths: Sequence[PathLike]) -> dict[str, float] | None:
    """
    Return the current and pulse rate the session bags were recorded with, if they say.

    The identification node records them (``stimulation`` in the session's custom
    data); bags from elsewhere (``ros2 bag record``) do not.

    :raises ConfigError: if two bags say different things (fit them separately).
    """
    found: list[dict[str, float]] = []
    for bag in bag_paths:
        text = bag_reader.custom_data(Path(bag)).get(SESSION_KEY, '')
        try:
            settings = json.loads(text).get('stimulation') if text else None
        except (ValueError, AttributeError):
            settings = None
        if isinstance(settings, dict):
            found.append({k: float(settings[k]) for k in SESSION_STIMULATION if k in settings})
    if not found:
        return None
    if any(f != found[0] for f in found):
        raise ConfigError(f'the bags were recorded with different stimulation settings '
                          f'({found}): a model holds for one current and rate; fit them '
                          'separately')
    return found[0]


def _write_yaml(path: Path, report: IdentificationReport, subject_id: str,
                sources: Sequence[Path], stimulation: Mapping[str, float] | None,
                dynamics: DynamicsFit | None) -> Path:
    """Write the subject file atomically (temporary file, then rename)."""
    base = dict(stimulation) if stimulation is not None else {}
    known = all(k in base for k in SESSION_STIMULATION)
    caution = ('' if known else
               'CHECK stimulation.amplitude_ma and frequency_hz: the bags do not record the '
               "current and rate of the trials, so the paper's are written; the model holds "
               'only for the current and rate it was identified at.\n')
    header = ('wrist_fes subject parameter file, written by wrist-fes fit\n'
              f'bags: {", ".join(map(str, sources))}\n'
              f'{report}\n'
              f'{caution}'
              + (f'dynamics from {len(dynamics.trials)} excitation trial(s): '
                 f'{dynamics_text(dynamics)}\n' if dynamics is not None else
                 'no dynamics.* keys: the session had no usable excitation trial\n')
              + 'Start every node with --ros-args --params-file <this file>.\n'
              'control.* are defaults: run wrist-fes tune on this file.')
    values = subject_values(report, subject_id, base=base if known else None)
    extra = subject_report(report)
    if dynamics is not None:
        values.update(dynamics.subject_values())
        extra.update({f'dynamics_{k}': v for k, v in dynamics.to_json().items()
                      if k in ('fit_percent', 'held_out_percent', 'rms_deg', 'trials')})
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f'.{path.name}.tmp')
    write_subject(tmp, values, extra, header)
    os.replace(tmp, path)
    return path


def dynamics_text(fit: DynamicsFit) -> str:
    """Return one line: delay, activation lag, wn, zeta, gain, held-out % best fit."""
    d = fit.dynamics
    return (f'delay {1000 * d.delay_s:.0f} ms, activation tau {1000 * d.activation_tau_s:.0f} '
            f'ms, wn {d.natural_frequency_rad_s:.2f} rad/s, zeta {d.damping_ratio:.2f}, '
            f'gain {d.gain:.2f}, {"held-out" if fit.held_out_percent else "in-sample"} best '
            f'fit {fit.score_percent:.1f} %')


@dataclass(frozen=True)
class FitOutcome:
    """
    What one fit of a session produced: the report, the trials, the files written.

    ``dynamics`` is the excitation block's fit (None without one; ``dynamics_note``
    then says why), ``excitation`` its trials.
    """

    report: IdentificationReport
    trials: tuple[Trial, ...]
    subject_file: Path | None
    fit_report_file: Path | None
    dynamics: DynamicsFit | None = None
    dynamics_note: str = ''
    excitation: tuple[Trial, ...] = ()


def fit_report_path(subject_yaml: PathLike) -> Path:
    """Return the fit report's path beside a subject file (``S1.yaml`` -> ``S1.fit.json``)."""
    path = Path(subject_yaml)
    return path.with_name(path.stem + FIT_REPORT_SUFFIX)


def read_fit_report(subject_yaml: PathLike) -> dict[str, Any]:
    """Read the fit report written beside ``subject_yaml`` (a dict as ``to_json`` made it)."""
    path = fit_report_path(subject_yaml)
    try:
        return json.loads(path.read_text(encoding='utf-8'))
    except (OSError, ValueError) as err:
        raise ConfigError(f'fit report {path} unreadable: {err}') from err


def fit_bags(bag_paths: Sequence[PathLike], output_yaml: PathLike | None = None,
             seed: int = 0, subject_id: str = 'subject', pw_topic: str | None = None,
             angle_topic: str = ANGLE_TOPIC, structures: Sequence[str] = DEFAULT_STRUCTURES,
             keep: str | None = None,
             stimulation: Mapping[str, float] | None = None) -> FitOutcome:
    """
    Fit the bags' ramp trials; write the subject YAML and its fit report if a path is given.

    :param bag_paths: rosbag2 bags holding the pulse-width and angle topics.
    :param output_yaml: subject file to write (None: none written); the fit report
        (JSON) goes beside it, see :func:`fit_report_path`.
    :param seed: seed of the splits.
    :param subject_id: subject code for subject.id.
    :param pw_topic: pulse-width topic (None or 'auto': applied if present, else commanded).
    :param angle_topic: angle topic (deg).
    :param structures: structures to fit.
    :param keep: force the kept structure (None: best held-out).
    :param stimulation: the trials' ``stimulation.amplitude_ma`` (mA) and
        ``stimulation.frequency_hz`` (Hz) for the subject file; None: what the bags
        record (:func:`session_stimulation`), else the paper's with a caution in the
        file's header.
    :raises BagError: for unreadable bags or missing topics (named).
    :raises IdentificationError: if the trials are unusable.
    :raises ConfigError: if the subject file would not validate.
    """
    if not subject_id:
        raise ConfigError('subject_id must be a non-empty code')
    session = load_session(bag_paths, pw_topic, angle_topic)
    report = identify(list(session.ramps), seed=seed, structures=structures, keep=keep)
    dynamics, note = _fit_dynamics(session, report)
    yaml_path = json_path = None
    if output_yaml is not None:
        if stimulation is None:
            stimulation = session_stimulation(bag_paths)
        yaml_path = _write_yaml(Path(output_yaml), report, subject_id,
                                [Path(p) for p in bag_paths], stimulation, dynamics)
        json_path = fit_report_path(yaml_path)
        data = report.to_json()
        data['dynamics'] = dynamics.to_json() if dynamics is not None else {'skipped': note}
        if dynamics is not None:
            data['dynamics']['pw_topic'] = session.excitation_topic
        write_atomic(json_path, json.dumps(json_clean(data), indent=1, allow_nan=False))
    return FitOutcome(report, session.ramps, yaml_path, json_path, dynamics, note,
                      session.excitation)


def _fit_dynamics(session: SessionTrials, report: IdentificationReport
                  ) -> tuple[DynamicsFit | None, str]:
    """Fit the excitation trials behind the kept model; (None, why) if there are none."""
    if not session.excitation:
        return None, 'the session has no excitation trials'
    model = report.kept_model
    try:
        return fit_dynamics(session.excitation, model), ''
    except IdentificationError as err:
        return None, str(err)


def json_clean(value: Any) -> Any:
    """Return ``value`` with NaN/inf replaced by None (strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_clean(v) for v in value]
    return value
