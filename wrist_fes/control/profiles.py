# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Reference profiles: what ``wrist/reference`` should be at each time of a task (deg).

A profile is a frozen description with a duration (s) and a value at every time
t in [0, duration] (deg, flexion +). The kinds:

* :class:`Step`: one constant angle for a duration (the paper's trials);
* :class:`Ramp`: a straight line from one angle to another;
* :class:`Sine`: ``offset + amplitude sin(2 pi f t + phase)``;
* :class:`MinimumJerk`: point-to-point moves, each along the minimum-jerk path
  ``y0 + (y1 - y0)(10 s^3 - 15 s^4 + 6 s^5)``, ``s = t / T`` (Flash and Hogan),
  each followed by a hold;
* :class:`Samples`: a table of (t, angle), linear between rows (a CSV file);
* :class:`Sequence`: parts one after the other;
* :class:`Repeat`: n repetitions of a task with a rest at 0 deg after each.

Every kind checks its own fields when built (:class:`~wrist_fes.errors.ProfileError`
names the field, the value and the allowed range), so a bad profile is refused
before anything moves. :func:`check_profile` then samples the whole profile at the
control period and clamps it to [0, ``safety.angle_max_deg``], with a warning
that says how much was clamped. Profiles are written as JSON objects
(:func:`parse_profile`, :meth:`Profile.to_dict`), for a ROS parameter and for the
profile topic.

:meth:`Profile.sections` cuts a profile into labelled intervals: one per
repetition of a :class:`Repeat` (its rests are sections of their own), one per
part of a :class:`Sequence`, the whole profile otherwise. Trajectory metrics are
given per section; iterative learning works on the repetitions, whose ``task_key``
tells repetitions of the same task apart from a new one.
"""

from collections.abc import Callable, Mapping, Sequence as Seq
import csv
from dataclasses import dataclass, field
import hashlib
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from wrist_fes.errors import ProfileError
from wrist_fes.hardware import CONTROL_PERIOD_S

MAX_DURATION_S = 3600.0  # s; one profile lasts at most an hour
MAX_FREQUENCY_HZ = 2.0  # Hz; a stimulated wrist does not follow faster sines
MIN_MOVE_S = 0.1  # s; the shortest minimum-jerk move
MAX_REPETITIONS = 1000
MAX_ROWS = 200_000  # rows of a sample table
ANGLE_RANGE_DEG = (-90.0, 180.0)  # deg; values outside are refused, not clamped


def _number(name: str, value: Any, low: float, high: float, unit: str, *,
            low_open: bool = False) -> float:
    """Return ``value`` as a float in [low, high] (or (low, high]) or raise ProfileError."""
    ok = isinstance(value, (int, float)) and not isinstance(value, bool) \
        and math.isfinite(value) and (value > low if low_open else value >= low) \
        and value <= high
    if not ok:
        bracket = '(' if low_open else '['
        raise ProfileError(f'{name}={value!r} is out of range: allowed {bracket}{low:g}, '
                           f'{high:g}] {unit}'.rstrip())
    return float(value)


def _angle(name: str, value: Any) -> float:
    return _number(name, value, *ANGLE_RANGE_DEG, 'deg')


def _duration(name: str, value: Any, low_open: bool = True) -> float:
    return _number(name, value, 0.0, MAX_DURATION_S, 's', low_open=low_open)


@dataclass(frozen=True)
class Section:
    """
    One labelled interval [start_s, end_s) of a profile.

    ``repetition`` is the 1-based repetition number inside a :class:`Repeat` (None
    elsewhere, and for rests); ``task_key`` identifies the repeated task (the same
    for every repetition of one task, '' elsewhere).
    """

    label: str
    start_s: float
    end_s: float
    repetition: int | None = None
    task_key: str = ''

    @property
    def duration_s(self) -> float:
        """Return the section's length (s)."""
        return self.end_s - self.start_s

    def shifted(self, offset_s: float, prefix: str = '') -> 'Section':
        """Return the section moved by ``offset_s`` (s), its label prefixed."""
        return Section(prefix + self.label, self.start_s + offset_s, self.end_s + offset_s,
                       self.repetition, self.task_key)


class Profile:
    """Base of every profile kind: duration, values, sections, JSON form."""

    kind = ''
    duration_s: float

    def values(self, t_s: Any) -> np.ndarray:
        """Return the angles (deg) at times ``t_s`` (s; clipped to [0, duration])."""
        t = np.clip(np.asarray(t_s, dtype=float), 0.0, self.duration_s)
        return np.asarray(self._values(t), dtype=float)

    def value(self, t_s: float) -> float:
        """Return the angle (deg) at time ``t_s`` (s)."""
        return float(self.values(np.array([t_s]))[0])

    def _values(self, t: np.ndarray) -> np.ndarray:
        raise NotImplementedError

    def sections(self) -> tuple[Section, ...]:
        """Return the profile's labelled intervals (see the module docstring)."""
        return (Section(self.kind, 0.0, self.duration_s),)

    def to_dict(self) -> dict:
        """Return the JSON-ready description (``profile_from_dict`` reads it back)."""
        raise NotImplementedError

    def key(self) -> str:
        """Return a short stable identifier of this profile (hex digest of its JSON)."""
        text = json.dumps(self.to_dict(), sort_keys=True, separators=(',', ':'))
        return hashlib.sha256(text.encode('utf-8')).hexdigest()[:12]


@dataclass(frozen=True)
class Step(Profile):
    """A constant angle (deg) for ``duration_s`` (s): the reference steps to it at t = 0."""

    angle_deg: float
    duration_s: float
    kind = 'step'

    def __post_init__(self) -> None:
        """Check the angle and the duration."""
        object.__setattr__(self, 'angle_deg', _angle('step angle_deg', self.angle_deg))
        object.__setattr__(self, 'duration_s', _duration('step duration_s', self.duration_s))

    def _values(self, t: np.ndarray) -> np.ndarray:
        return np.full_like(t, self.angle_deg)

    def to_dict(self) -> dict:
        """Return the JSON-ready description."""
        return {'kind': self.kind, 'angle_deg': self.angle_deg, 'duration_s': self.duration_s}


@dataclass(frozen=True)
class Ramp(Profile):
    """A straight line from ``start_deg`` to ``end_deg`` over ``duration_s`` (deg, s)."""

    start_deg: float
    end_deg: float
    duration_s: float
    kind = 'ramp'

    def __post_init__(self) -> None:
        """Check both angles and the duration."""
        object.__setattr__(self, 'start_deg', _angle('ramp start_deg', self.start_deg))
        object.__setattr__(self, 'end_deg', _angle('ramp end_deg', self.end_deg))
        object.__setattr__(self, 'duration_s', _duration('ramp duration_s', self.duration_s))

    def _values(self, t: np.ndarray) -> np.ndarray:
        return self.start_deg + (self.end_deg - self.start_deg) * t / self.duration_s

    def to_dict(self) -> dict:
        """Return the JSON-ready description."""
        return {'kind': self.kind, 'start_deg': self.start_deg, 'end_deg': self.end_deg,
                'duration_s': self.duration_s}


@dataclass(frozen=True)
class Sine(Profile):
    """``offset + amplitude sin(2 pi f t + phase)`` (deg) for ``duration_s`` (s)."""

    offset_deg: float
    amplitude_deg: float
    frequency_hz: float
    duration_s: float
    phase_deg: float = 0.0
    kind = 'sine'

    def __post_init__(self) -> None:
        """Check offset, amplitude >= 0, 0 < f <= 2 Hz, duration and phase."""
        object.__setattr__(self, 'offset_deg', _angle('sine offset_deg', self.offset_deg))
        object.__setattr__(self, 'amplitude_deg', _number(
            'sine amplitude_deg', self.amplitude_deg, 0.0, 90.0, 'deg'))
        object.__setattr__(self, 'frequency_hz', _number(
            'sine frequency_hz', self.frequency_hz, 0.0, MAX_FREQUENCY_HZ, 'Hz', low_open=True))
        object.__setattr__(self, 'duration_s', _duration('sine duration_s', self.duration_s))
        object.__setattr__(self, 'phase_deg', _number('sine phase_deg', self.phase_deg,
                                                      -360.0, 360.0, 'deg'))

    def _values(self, t: np.ndarray) -> np.ndarray:
        phase = math.radians(self.phase_deg)
        return self.offset_deg + self.amplitude_deg * np.sin(
            2.0 * math.pi * self.frequency_hz * t + phase)

    def to_dict(self) -> dict:
        """Return the JSON-ready description."""
        return {'kind': self.kind, 'offset_deg': self.offset_deg,
                'amplitude_deg': self.amplitude_deg, 'frequency_hz': self.frequency_hz,
                'duration_s': self.duration_s, 'phase_deg': self.phase_deg}


@dataclass(frozen=True)
class Move:
    """One minimum-jerk move: to ``target_deg`` in ``move_s``, then hold ``hold_s`` (deg, s)."""

    target_deg: float
    move_s: float
    hold_s: float = 0.0

    def __post_init__(self) -> None:
        """Check the target, the move time (>= 0.1 s) and the hold (>= 0 s)."""
        object.__setattr__(self, 'target_deg', _angle('move target_deg', self.target_deg))
        object.__setattr__(self, 'move_s', _number('move move_s', self.move_s, MIN_MOVE_S,
                                                   MAX_DURATION_S, 's'))
        object.__setattr__(self, 'hold_s', _duration('move hold_s', self.hold_s, False))


def minimum_jerk(s: np.ndarray) -> np.ndarray:
    """Return the minimum-jerk shape 10 s^3 - 15 s^4 + 6 s^5 for s in [0, 1] (clipped)."""
    s = np.clip(s, 0.0, 1.0)
    return s * s * s * (10.0 + s * (-15.0 + 6.0 * s))


@dataclass(frozen=True)
class MinimumJerk(Profile):
    """Point-to-point minimum-jerk moves from ``start_deg``, each with its hold."""

    start_deg: float
    moves: tuple[Move, ...]
    kind = 'minjerk'
    duration_s: float = field(init=False)

    def __post_init__(self) -> None:
        """Check the start angle and that there is at least one move."""
        object.__setattr__(self, 'start_deg', _angle('minjerk start_deg', self.start_deg))
        moves = tuple(self.moves)
        if not moves or not all(isinstance(m, Move) for m in moves):
            raise ProfileError(f'minjerk moves={self.moves!r} must be at least one Move')
        object.__setattr__(self, 'moves', moves)
        total = sum(m.move_s + m.hold_s for m in moves)
        object.__setattr__(self, 'duration_s', _duration('minjerk duration_s', total))

    def _values(self, t: np.ndarray) -> np.ndarray:
        out = np.full_like(t, self.start_deg)
        start, y0 = 0.0, self.start_deg
        for move in self.moves:
            inside = t >= start
            shape = minimum_jerk((t[inside] - start) / move.move_s)
            out[inside] = y0 + (move.target_deg - y0) * shape
            start += move.move_s + move.hold_s
            y0 = move.target_deg
        return out

    def to_dict(self) -> dict:
        """Return the JSON-ready description."""
        return {'kind': self.kind, 'start_deg': self.start_deg,
                'moves': [{'target_deg': m.target_deg, 'move_s': m.move_s, 'hold_s': m.hold_s}
                          for m in self.moves]}


@dataclass(frozen=True, eq=False)
class Samples(Profile):
    """
    A table of (t, angle) rows, linear between rows; t from 0 s, strictly increasing.

    ``source`` is the CSV path it was read from ('' if built from arrays); the JSON
    form then names the file instead of carrying the rows.
    """

    t_s: tuple[float, ...]
    angle_deg: tuple[float, ...]
    source: str = ''
    kind = 'samples'
    duration_s: float = field(init=False)
    _t: np.ndarray = field(init=False, repr=False, compare=False)
    _y: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        """Check the table: >= 2 rows, finite, t from 0 strictly increasing, angles in range."""
        t = np.asarray(self.t_s, dtype=float)
        y = np.asarray(self.angle_deg, dtype=float)
        where = f'samples {self.source}'.rstrip()
        if t.ndim != 1 or t.shape != y.shape or not 2 <= t.size <= MAX_ROWS:
            raise ProfileError(f'{where}: t_s and angle_deg must be two equal-length lists of '
                               f'2 to {MAX_ROWS} rows, got {t.size} and {y.size}')
        bad = np.nonzero(~(np.isfinite(t) & np.isfinite(y)))[0]
        if bad.size:
            k = int(bad[0])
            raise ProfileError(f'{where}: row {k + 1} (t={t[k]!r}, angle={y[k]!r}) is not '
                               'finite')
        if t[0] != 0.0:
            raise ProfileError(f'{where}: the first time is {t[0]!r} s: allowed 0 s')
        steps = np.nonzero(np.diff(t) <= 0.0)[0]
        if steps.size:
            k = int(steps[0]) + 1
            raise ProfileError(f'{where}: t at row {k + 1} ({t[k]!r} s) does not increase '
                               f'(previous {t[k - 1]!r} s)')
        outside = np.nonzero((y < ANGLE_RANGE_DEG[0]) | (y > ANGLE_RANGE_DEG[1]))[0]
        if outside.size:
            k = int(outside[0])
            raise ProfileError(f'{where}: angle {y[k]!r} deg at row {k + 1} is out of range: '
                               f'allowed {ANGLE_RANGE_DEG[0]:g} to {ANGLE_RANGE_DEG[1]:g} deg')
        object.__setattr__(self, 't_s', tuple(float(v) for v in t))
        object.__setattr__(self, 'angle_deg', tuple(float(v) for v in y))
        object.__setattr__(self, 'duration_s', _duration(f'{where} duration_s', float(t[-1])))
        object.__setattr__(self, '_t', t)
        object.__setattr__(self, '_y', y)

    def _values(self, t: np.ndarray) -> np.ndarray:
        return np.interp(t, self._t, self._y)

    def to_dict(self) -> dict:
        """Return the JSON-ready description (the file's path if read from one)."""
        if self.source:
            return {'kind': 'csv', 'path': self.source}
        return {'kind': self.kind, 't_s': list(self.t_s), 'angle_deg': list(self.angle_deg)}


@dataclass(frozen=True)
class Sequence(Profile):
    """Parts played one after the other."""

    parts: tuple[Profile, ...]
    kind = 'sequence'
    duration_s: float = field(init=False)
    _starts: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        """Check there is at least one part and the total duration."""
        parts = tuple(self.parts)
        if not parts or not all(isinstance(p, Profile) for p in parts):
            raise ProfileError(f'sequence parts={self.parts!r} must be at least one profile')
        object.__setattr__(self, 'parts', parts)
        object.__setattr__(self, 'duration_s', _duration(
            'sequence duration_s', sum(p.duration_s for p in parts)))
        object.__setattr__(self, '_starts', np.cumsum([0.0] + [p.duration_s for p in parts]))

    def _values(self, t: np.ndarray) -> np.ndarray:
        out = np.empty_like(t)
        starts = self._starts
        index = np.clip(np.searchsorted(starts, t, side='right') - 1, 0, len(self.parts) - 1)
        for k, part in enumerate(self.parts):
            inside = index == k
            if np.any(inside):
                out[inside] = part.values(t[inside] - starts[k])
        return out

    def sections(self) -> tuple[Section, ...]:
        """Return each part's sections, moved to the part's start."""
        out: list[Section] = []
        for k, part in enumerate(self.parts):
            prefix = f'part {k + 1} ' if len(self.parts) > 1 else ''
            out.extend(s.shifted(float(self._starts[k]), prefix) for s in part.sections())
        return tuple(out)

    def to_dict(self) -> dict:
        """Return the JSON-ready description."""
        return {'kind': self.kind, 'parts': [p.to_dict() for p in self.parts]}


@dataclass(frozen=True)
class Repeat(Profile):
    """``repetitions`` times ``task``, each followed by ``rest_s`` at 0 deg (the last too)."""

    task: Profile
    repetitions: int
    rest_s: float = 0.0
    kind = 'repeat'
    duration_s: float = field(init=False)

    def __post_init__(self) -> None:
        """Check the task, 1 <= repetitions <= 1000 and rest >= 0."""
        if not isinstance(self.task, Profile):
            raise ProfileError(f'repeat task={self.task!r} must be a profile')
        n = self.repetitions
        if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_REPETITIONS:
            raise ProfileError(f'repeat repetitions={n!r} is out of range: allowed an integer '
                               f'1 to {MAX_REPETITIONS}')
        object.__setattr__(self, 'rest_s', _duration('repeat rest_s', self.rest_s, False))
        object.__setattr__(self, 'duration_s', _duration(
            'repeat duration_s', n * (self.task.duration_s + self.rest_s)))

    @property
    def cycle_s(self) -> float:
        """Return one repetition plus its rest (s)."""
        return self.task.duration_s + self.rest_s

    def _values(self, t: np.ndarray) -> np.ndarray:
        k = np.minimum(np.floor(t / self.cycle_s), self.repetitions - 1)
        local = t - k * self.cycle_s
        in_task = local <= self.task.duration_s
        out = np.zeros_like(t)
        out[in_task] = self.task.values(local[in_task])
        return out

    def sections(self) -> tuple[Section, ...]:
        """Return one section per repetition and one per rest (rests have no repetition)."""
        key = self.task.key()
        out = []
        for k in range(self.repetitions):
            start = k * self.cycle_s
            out.append(Section(f'repetition {k + 1}', start, start + self.task.duration_s,
                               k + 1, key))
            if self.rest_s > 0.0:
                out.append(Section(f'rest {k + 1}', start + self.task.duration_s,
                                   start + self.cycle_s))
        return tuple(out)

    def to_dict(self) -> dict:
        """Return the JSON-ready description."""
        return {'kind': self.kind, 'task': self.task.to_dict(), 'repetitions': self.repetitions,
                'rest_s': self.rest_s}


# --------------------------------------------------------------------------- reading

def read_csv(path: str | Path) -> Samples:
    """
    Read a (t, angle) table: two columns, s and deg, an optional header row, '#' comments.

    :raises ProfileError: naming the file and the first bad row.
    """
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8')
    except (OSError, UnicodeDecodeError) as err:
        raise ProfileError(f'csv {path}: cannot be read: {err}') from err
    t_s: list[float] = []
    angles: list[float] = []
    rows = [r for r in csv.reader(text.splitlines()) if r and not r[0].lstrip().startswith('#')]
    for k, row in enumerate(rows):
        try:
            t, y = (float(cell) for cell in row[:2])
            if len(row) != 2:
                raise ValueError
        except ValueError:
            if k == 0 and not t_s:
                continue  # a header row
            raise ProfileError(f'csv {path}: row {k + 1} {row!r} is not two numbers '
                               '(t in s, angle in deg)') from None
        t_s.append(t)
        angles.append(y)
    return Samples(tuple(t_s), tuple(angles), source=str(path))


def _fields(spec: Mapping[str, Any], kind: str, required: Seq[str],
            optional: Seq[str] = ()) -> dict:
    unknown = sorted(set(spec) - {'kind', *required, *optional})
    if unknown:
        raise ProfileError(f'{kind}: unknown field(s) {", ".join(unknown)}: allowed '
                           + ', '.join([*required, *optional]))
    missing = [name for name in required if name not in spec]
    if missing:
        raise ProfileError(f'{kind}: missing field(s) {", ".join(missing)}')
    return {name: spec[name] for name in [*required, *optional] if name in spec}


def _move(item: Any) -> Move:
    if isinstance(item, Mapping):
        return Move(**_fields(item, 'move', ('target_deg', 'move_s'), ('hold_s',)))
    if isinstance(item, (list, tuple)) and len(item) in (2, 3):
        return Move(*item)
    raise ProfileError(f'move {item!r} must be {{"target_deg", "move_s", "hold_s"}} or '
                       '[target_deg, move_s, hold_s]')


def _minjerk(spec: Mapping[str, Any], base: Path) -> MinimumJerk:
    f = _fields(spec, 'minjerk', ('moves',), ('start_deg',))
    moves = f['moves']
    if not isinstance(moves, list):
        raise ProfileError(f'minjerk moves={moves!r} must be a list')
    return MinimumJerk(f.get('start_deg', 0.0), tuple(_move(m) for m in moves))


def _sequence(spec: Mapping[str, Any], base: Path) -> Sequence:
    parts = _fields(spec, 'sequence', ('parts',))['parts']
    if not isinstance(parts, list):
        raise ProfileError(f'sequence parts={parts!r} must be a list')
    return Sequence(tuple(profile_from_dict(p, base) for p in parts))


def _repeat(spec: Mapping[str, Any], base: Path) -> Repeat:
    f = _fields(spec, 'repeat', ('task', 'repetitions'), ('rest_s',))
    return Repeat(profile_from_dict(f['task'], base), f['repetitions'], f.get('rest_s', 0.0))


def _csv(spec: Mapping[str, Any], base: Path) -> Samples:
    path = Path(_fields(spec, 'csv', ('path',))['path'])
    return read_csv(path if path.is_absolute() else base / path)


def _samples(spec: Mapping[str, Any], base: Path) -> Samples:
    f = _fields(spec, 'samples', ('t_s', 'angle_deg'))
    if not (isinstance(f['t_s'], list) and isinstance(f['angle_deg'], list)):
        raise ProfileError('samples: t_s and angle_deg must be lists of numbers')
    try:
        return Samples(tuple(float(v) for v in f['t_s']),
                       tuple(float(v) for v in f['angle_deg']))
    except (TypeError, ValueError) as err:
        raise ProfileError(f'samples: t_s and angle_deg must hold numbers: {err}') from None


def _simple(cls: type[Profile], required: Seq[str], optional: Seq[str] = ()) -> Callable:
    def build(spec: Mapping[str, Any], base: Path) -> Profile:
        return cls(**_fields(spec, cls.kind, required, optional))
    return build


KINDS: dict[str, Callable[[Mapping[str, Any], Path], Profile]] = {
    'step': _simple(Step, ('angle_deg', 'duration_s')),
    'ramp': _simple(Ramp, ('start_deg', 'end_deg', 'duration_s')),
    'sine': _simple(Sine, ('offset_deg', 'amplitude_deg', 'frequency_hz', 'duration_s'),
                    ('phase_deg',)),
    'minjerk': _minjerk,
    'csv': _csv,
    'samples': _samples,
    'sequence': _sequence,
    'repeat': _repeat,
}


def profile_from_dict(spec: Any, base: str | Path = '.') -> Profile:
    """
    Build a profile from its JSON form (``{"kind": ..., fields}``).

    :param spec: the description (see :data:`KINDS`, :meth:`Profile.to_dict`).
    :param base: folder that relative CSV paths are read from.
    :raises ProfileError: for an unknown kind, unknown or missing fields, bad values.
    """
    if not isinstance(spec, Mapping):
        raise ProfileError(f'profile {spec!r} must be an object with a "kind"')
    kind = spec.get('kind')
    if kind not in KINDS:
        raise ProfileError(f'profile kind {kind!r} is unknown: allowed ' + ', '.join(KINDS))
    try:
        return KINDS[kind](spec, Path(base))
    except TypeError as err:  # a field of the wrong shape (e.g. a list for a number)
        raise ProfileError(f'{kind}: {err}') from None


def parse_profile(text: str, base: str | Path = '.') -> Profile:
    """
    Parse a profile from JSON text, e.g. ``{"kind": "sine", "offset_deg": 30, ...}``.

    :raises ProfileError: for text that is not JSON or not a valid profile.
    """
    try:
        spec = json.loads(text)
    except (TypeError, json.JSONDecodeError) as err:
        raise ProfileError(f'profile text {text!r:.80} is not JSON: {err}') from None
    return profile_from_dict(spec, base)


# --------------------------------------------------------------------------- checking

@dataclass(frozen=True, eq=False)
class CheckedProfile:
    """
    A profile accepted for a subject: sampled at the control period and clamped.

    ``clamped_s`` is how long (s) the raw profile lies outside [0, angle_max];
    ``warning`` says so ('' if nothing was clamped); ``peak_deg`` is the largest
    value after clamping.
    """

    profile: Profile
    angle_max_deg: float
    period_s: float
    t_s: np.ndarray = field(repr=False)
    values_deg: np.ndarray = field(repr=False)
    clamped_s: float
    warning: str
    peak_deg: float
    _sections: tuple[Section, ...] = field(init=False, repr=False)

    @property
    def duration_s(self) -> float:
        """Return the profile's duration (s)."""
        return self.profile.duration_s

    def value(self, t_s: float) -> float:
        """Return the clamped reference (deg) at ``t_s`` (s; held at the ends)."""
        return min(max(self.profile.value(t_s), 0.0), self.angle_max_deg)

    def values(self, t_s: Any) -> np.ndarray:
        """Return the clamped references (deg) at times ``t_s`` (s)."""
        return np.clip(self.profile.values(t_s), 0.0, self.angle_max_deg)

    def section_at(self, t_s: float) -> Section | None:
        """Return the section holding time ``t_s`` (s), None past the end."""
        for section in self._sections:
            if section.start_s <= t_s < section.end_s:
                return section
        return None

    def __post_init__(self) -> None:
        """Cache the sections (one list walked per published sample)."""
        object.__setattr__(self, '_sections', self.profile.sections())

    @property
    def sections(self) -> tuple[Section, ...]:
        """Return the profile's sections, computed once."""
        return self._sections

    def section_index(self, t_s: float) -> int:
        """Return the index of the section holding ``t_s`` in :attr:`sections` (-1: none)."""
        for k, section in enumerate(self._sections):
            if section.start_s <= t_s < section.end_s:
                return k
        return -1

    def lookahead(self, t_s: float, samples: int) -> 'Lookahead':
        """
        Return the references ahead of ``t_s`` and the repetition it falls in.

        ``samples`` references from ``t_s`` on, one per period, clamped, the last
        value held past the end.
        """
        times = t_s + np.arange(max(1, int(samples))) * self.period_s
        values = tuple(float(v) for v in self.values(times))
        section = self.section_at(t_s)
        if section is None or section.repetition is None:
            return Lookahead(values)
        index = int(round((t_s - section.start_s) / self.period_s))
        length = max(2, int(round(section.duration_s / self.period_s)))
        return Lookahead(values, section.task_key, section.repetition, min(index, length - 1),
                         length)


@dataclass(frozen=True, slots=True)
class Lookahead:
    """
    The references ahead of one time (deg, one per period) and its repetition.

    ``task_key``/``repetition`` name the repetition of a repeated task ('' and 0
    outside one), ``index`` is the sample within it and ``samples`` its length.
    """

    values_deg: tuple[float, ...]
    task_key: str = ''
    repetition: int = 0
    index: int = 0
    samples: int = 0


def check_profile(profile: Profile, angle_max_deg: float,
                  period_s: float = CONTROL_PERIOD_S) -> CheckedProfile:
    """
    Accept ``profile`` for a subject whose flexion limit is ``angle_max_deg``.

    The profile is sampled at ``period_s`` (every sample it will publish). Values
    outside [0, angle_max] are clamped; the warning names the raw extremes and
    how long the profile is clamped.

    :raises ProfileError: for a bad limit or period, or a non-finite sample.
    """
    limit = _number('safety.angle_max_deg', angle_max_deg, 0.0, 90.0, 'deg', low_open=True)
    period = _number('period_s', period_s, 0.0, 1.0, 's', low_open=True)
    if not isinstance(profile, Profile):
        raise ProfileError(f'profile {profile!r} is not a profile')
    n = int(math.floor(profile.duration_s / period + 1e-9)) + 1
    t = np.arange(n) * period
    raw = profile.values(t)
    if not np.all(np.isfinite(raw)):
        k = int(np.nonzero(~np.isfinite(raw))[0][0])
        raise ProfileError(f'profile value {raw[k]!r} at t={t[k]:.3f} s is not finite')
    outside = (raw < 0.0) | (raw > limit)
    clamped_s = float(np.count_nonzero(outside)) * period
    warning = ''
    if np.any(outside):
        warning = (f'profile clamped to [0, safety.angle_max_deg={limit:g}] deg for '
                   f'{clamped_s:.2f} s of {profile.duration_s:.2f} s (raw range '
                   f'{float(raw.min()):.2f} to {float(raw.max()):.2f} deg)')
    values = np.clip(raw, 0.0, limit)
    return CheckedProfile(profile, limit, period, t, values, clamped_s, warning,
                          float(values.max()))
