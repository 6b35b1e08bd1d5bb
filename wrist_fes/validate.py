# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The checks of one numeric setting, with the error that names it (no rclpy).

Every settings dataclass of the core checks its fields with these, so that a bad
value is refused the same way everywhere: ``name=value is out of range: allowed
[low, high] unit``. A bool is never a number here (``True`` is not 1 us), nor is
NaN or an infinity.
"""

import math

from wrist_fes.errors import ConfigError, WristFesError


def is_number(value: object) -> bool:
    """Return True for a finite int or float that is not a bool."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        return False
    try:
        return math.isfinite(value)
    except OverflowError:  # an int too large for a float
        return False


def interval(low: float, high: float, low_open: bool = False, high_open: bool = False) -> str:
    """Return the interval in bracket notation: ``[0, 1)``, ``(0, 350]``..."""
    return f"{'(' if low_open else '['}{low:g}, {high:g}{')' if high_open else ']'}"


def in_range(name: str, value: object, low: float, high: float, *, unit: str = '',
             low_open: bool = False, high_open: bool = False,
             error: type[WristFesError] = ConfigError) -> float:
    """
    Return ``value`` as a float if it is a number in the interval; else raise naming it.

    :raises ConfigError: (or ``error``) ``name=value is out of range: allowed [low, high] unit``.
    """
    number = float(value) if is_number(value) else math.nan  # type: ignore[arg-type]
    ok = (number > low if low_open else number >= low) and \
        (number < high if high_open else number <= high)
    if not ok:
        raise error(f'{name}={value!r} is out of range: allowed '
                    f'{interval(low, high, low_open, high_open)} {unit}'.rstrip())
    return number


def positive(name: str, value: object, unit: str = '', *, allow_zero: bool = False,
             error: type[WristFesError] = ConfigError) -> float:
    """
    Return ``value`` as a float if it is a number above 0 (or at least 0); else raise.

    :raises ConfigError: (or ``error``) ``name=value is out of range: allowed > 0 unit``.
    """
    number = float(value) if is_number(value) else math.nan  # type: ignore[arg-type]
    if not (number >= 0.0 if allow_zero else number > 0.0):
        bound = '>= 0' if allow_zero else '> 0'
        raise error(f'{name}={value!r} is out of range: allowed {bound} {unit}'.rstrip())
    return number


def finite(name: str, value: object, unit: str = '', *,
           error: type[WristFesError] = ConfigError) -> float:
    """
    Return ``value`` as a float if it is a finite number; else raise naming it.

    :raises ConfigError: (or ``error``) ``name=value is not a finite number unit``.
    """
    if not is_number(value):
        raise error(f'{name}={value!r} is not a finite number {unit}'.rstrip())
    return float(value)  # type: ignore[arg-type]
