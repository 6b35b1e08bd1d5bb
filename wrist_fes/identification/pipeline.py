# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The identification pipeline: session bags -> ramp trials -> fit -> subject file and fit report.

Used by ``wrist-fes fit`` and by the ``identification`` node at the end of a session;
the subject YAML and its fit report (``<subject>.fit.json``) are written side by side,
so a later report reads the fit instead of repeating it.
"""

import dataclasses
from dataclasses import dataclass
import json
import math
import os
from pathlib import Path
from typing import Any, List, Optional, Sequence, Tuple, Union

from wrist_fes.errors import BagError, ConfigError, IdentificationError
from wrist_fes.identification.export import subject_report, subject_values
from wrist_fes.identification.fit import DEFAULT_STRUCTURES, identify
from wrist_fes.identification.results import IdentificationReport
from wrist_fes.identification.trials import find_trials, STATUS_EXCLUDED, Trial
from wrist_fes.storage import bag_reader
from wrist_fes.storage.files import write_atomic
from wrist_fes.storage.subject import write_subject


APPLIED_PW_TOPIC = 'stim/applied_pulse_width'
COMMANDED_PW_TOPIC = 'stim/pulse_width'
ANGLE_TOPIC = 'wrist/angle'
AUTO = 'auto'


PathLike = Union[str, os.PathLike]
FIT_REPORT_SUFFIX = '.fit.json'


def _resolve_pw_topic(paths: Sequence[Path], pw_topic: Optional[str],
                      angle_topic: str) -> str:
    """Return the pulse-width topic to read; BagError names every missing topic."""
    present = bag_reader.bag_topics(paths)
    missing: List[str] = []
    if pw_topic in (None, AUTO):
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


def load_trials(bag_paths: Sequence[PathLike], pw_topic: Optional[str] = None,
                angle_topic: str = ANGLE_TOPIC) -> Tuple[List[Trial], str]:
    """
    Read the bags and cut the ramp trials; return them and the pulse-width topic used.

    :raises BagError: naming missing topics or unreadable bags.
    :raises IdentificationError: if no ramp trial is found.
    """
    paths = [Path(p) for p in bag_paths]
    topic = _resolve_pw_topic(paths, pw_topic, angle_topic)
    series = bag_reader.read_series(paths, [topic, angle_topic])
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
    flagged = [part for part in bag_reader.bag_parts(paths) if part.excluded]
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


@dataclass(frozen=True)
class FitOutcome:
    """What one fit of a session produced: the report, the trials, the files written."""

    report: IdentificationReport
    trials: tuple[Trial, ...]
    subject_file: Path | None
    fit_report_file: Path | None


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
             keep: str | None = None) -> FitOutcome:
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
    :raises BagError: for unreadable bags or missing topics (named).
    :raises IdentificationError: if the trials are unusable.
    :raises ConfigError: if the subject file would not validate.
    """
    if not subject_id:
        raise ConfigError('subject_id must be a non-empty code')
    trials, _ = load_trials(bag_paths, pw_topic, angle_topic)
    report = identify(trials, seed=seed, structures=structures, keep=keep)
    yaml_path = json_path = None
    if output_yaml is not None:
        yaml_path = _write_yaml(Path(output_yaml), report, subject_id,
                                [Path(p) for p in bag_paths])
        json_path = fit_report_path(yaml_path)
        write_atomic(json_path, json.dumps(json_clean(report.to_json()), indent=1,
                                           allow_nan=False))
    return FitOutcome(report, tuple(trials), yaml_path, json_path)


def json_clean(value: Any) -> Any:
    """Return ``value`` with NaN/inf replaced by None (strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: json_clean(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [json_clean(v) for v in value]
    return value
