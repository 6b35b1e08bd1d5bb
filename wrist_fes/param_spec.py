# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
One parameter specification: name, type, default, allowed values, unit, meaning.

Pure (no rclpy). The subject file's schema (:mod:`wrist_fes.storage.subject`),
the filter's settings (:mod:`wrist_fes.estimation.complementary`) and every
node's own parameters (:mod:`wrist_fes.nodes.params`) are tuples of
:class:`ParamSpec`, so each default and each range is written once.
:meth:`ParamSpec.check` is the one validation of a value; its message names the
parameter, the bad value and the allowed values with their unit.
"""

from collections.abc import Iterable, Mapping
from dataclasses import dataclass
import math
import re
from typing import Any

from wrist_fes.errors import ConfigError

KINDS = ('float', 'int', 'bool', 'str', 'float[]', 'str[]')


def _number_text(value: float) -> str:
    return f'{value:g}'


@dataclass(frozen=True)
class ParamSpec:
    """
    One parameter: kind, allowed values, unit, meaning, default, and whether it is live.

    ``kind`` is one of :data:`KINDS`. ``low``/``high`` bound numbers (each element of
    a ``float[]``); an end is included unless ``low_open``/``high_open``. ``choices``
    lists the allowed values of a ``str`` or ``int``; ``pattern`` is a regular
    expression a ``str`` must match in full (without one, a ``str`` must not be
    empty); ``size`` is the length a ``float[]`` must have. A spec with a default is
    optional; without one it is required. ``live`` parameters may change while the
    node runs (``ros2 param set``); the others are read-only.
    """

    name: str
    kind: str
    low: float | None = None
    high: float | None = None
    unit: str = ''
    doc: str = ''
    required: bool = True
    default: Any = None
    choices: tuple[Any, ...] = ()
    low_open: bool = False
    high_open: bool = False
    live: bool = False
    size: int | None = None
    pattern: str = ''

    def __post_init__(self) -> None:
        """Check the spec itself and normalise its default (a programming error raises)."""
        if self.kind not in KINDS:
            raise ConfigError(f'parameter {self.name}: kind {self.kind!r} is not allowed: '
                              f'one of {", ".join(KINDS)}')
        if self.default is not None:
            object.__setattr__(self, 'required', False)
            object.__setattr__(self, 'default', self.check(self.default, 'default'))

    @property
    def is_array(self) -> bool:
        """Return True for the list kinds ('float[]', 'str[]')."""
        return self.kind.endswith('[]')

    def range_text(self) -> str:
        """
        Describe the allowed values in words.

        Closed ranges read '1 to 350'; a range with an open end uses interval
        notation, '(0, 1]'; one-sided ranges read '>= 0', '> 0', '<= 90'.
        """
        if self.choices:
            return 'one of ' + ', '.join(str(c) for c in self.choices)
        if self.kind == 'bool':
            return 'true or false'
        low, high = self.low, self.high
        if low is not None and high is not None:
            if not (self.low_open or self.high_open):
                return f'{_number_text(low)} to {_number_text(high)}'
            return (f"{'(' if self.low_open else '['}{_number_text(low)}, "
                    f"{_number_text(high)}{')' if self.high_open else ']'}")
        if low is not None:
            return f"{'>' if self.low_open else '>='} {_number_text(low)}"
        if high is not None:
            return f"{'<' if self.high_open else '<='} {_number_text(high)}"
        if self.pattern:
            return f'text matching {self.pattern}'
        return 'any'

    def allowed_text(self) -> str:
        """Return 'allowed <range> <unit>' (the unit left out when there is none)."""
        unit = '' if self.unit in ('', '-') or self.kind in ('bool', 'str', 'str[]') \
            else f' {self.unit}'
        text = self.range_text()
        if text == 'any':
            return f'allowed any value{unit and ","}{unit}'
        return f'allowed {text}{unit}'

    def in_range(self, value: float) -> bool:
        """Return True if the number ``value`` lies within low/high (open ends excluded)."""
        if self.low is not None and (value <= self.low if self.low_open else value < self.low):
            return False
        if self.high is not None and (value >= self.high if self.high_open
                                      else value > self.high):
            return False
        return True

    def check(self, value: Any, where: str = '') -> Any:
        """
        Validate ``value``; return it normalised (int -> float for 'float', lists as lists).

        :raises ConfigError: naming the parameter, the bad value and the allowed values.
        """
        prefix = f'{where}: ' if where else ''
        if self.kind == 'float':
            return float(self._check_number(value, prefix))
        if self.kind == 'int':
            if isinstance(value, bool) or not isinstance(value, int):
                raise ConfigError(f'{prefix}{self.name} must be an integer, '
                                  f'{self.allowed_text()}, got {value!r}')
            return int(self._check_number(value, prefix))
        if self.kind == 'bool':
            if not isinstance(value, bool):
                raise ConfigError(f'{prefix}{self.name} must be true or false, got {value!r}')
            return value
        if self.kind == 'str':
            return self._check_text(value, prefix)
        if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Iterable):
            raise ConfigError(f'{prefix}{self.name} must be a list, got {value!r}')
        items = list(value)
        if self.size is not None and len(items) != self.size:
            raise ConfigError(f'{prefix}{self.name}={items!r} is not allowed: exactly '
                              f'{self.size} values, each {self.allowed_text()}')
        if self.kind == 'str[]':
            return [self._check_text(v, prefix) for v in items]
        return [float(self._check_number(v, prefix)) for v in items]

    def _check_number(self, value: Any, prefix: str) -> float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f'{prefix}{self.name} must be a number, {self.allowed_text()}, '
                              f'got {value!r} of type {type(value).__name__}')
        if not math.isfinite(value):
            raise ConfigError(f'{prefix}{self.name} must be finite, {self.allowed_text()}, '
                              f'got {value!r}')
        if self.choices and value not in self.choices:
            raise ConfigError(f'{prefix}{self.name}={value!r} is not allowed: '
                              f'{self.range_text()}')
        if not self.in_range(value):
            raise ConfigError(f'{prefix}{self.name}={value!r} is out of range: '
                              f'{self.allowed_text()}')
        return value

    def _check_text(self, value: Any, prefix: str) -> str:
        if not isinstance(value, str):
            raise ConfigError(f'{prefix}{self.name} must be a string, got {value!r}')
        if self.pattern:
            if re.fullmatch(self.pattern, value) is None:
                raise ConfigError(f'{prefix}{self.name}={value!r} is not allowed: '
                                  f'{self.range_text()}')
        elif not value:
            raise ConfigError(f'{prefix}{self.name} must be a non-empty string, got {value!r}')
        if self.choices and value not in self.choices:
            raise ConfigError(f'{prefix}{self.name}={value!r} is not allowed: '
                              f'{self.range_text()}')
        return value


def by_name(specs: Iterable[ParamSpec]) -> dict[str, ParamSpec]:
    """
    Return the specs keyed by name.

    :raises ConfigError: if two specs share a name.
    """
    table: dict[str, ParamSpec] = {}
    for spec in specs:
        if spec.name in table:
            raise ConfigError(f'parameter {spec.name} is specified twice')
        table[spec.name] = spec
    return table


def check_all(specs: Iterable[ParamSpec], values: Mapping[str, Any],
              where: str = '') -> dict[str, Any]:
    """
    Validate ``values`` against ``specs``; fill defaults of the optional ones.

    Names in ``values`` without a spec are ignored.

    :raises ConfigError: for the first missing or invalid value.
    """
    prefix = f'{where}: ' if where else ''
    out: dict[str, Any] = {}
    for spec in specs:
        if spec.name not in values:
            if spec.required:
                raise ConfigError(f'{prefix}required key {spec.name} is missing ({spec.doc}; '
                                  f'{spec.allowed_text()})')
            out[spec.name] = spec.default
            continue
        out[spec.name] = spec.check(values[spec.name], where)
    return out
