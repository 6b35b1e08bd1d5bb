# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Whether a subject file's gains were verified on the person, by the tuning check.

``wrist-fes check`` (the tuning check on the person, :mod:`wrist_fes.control.check`)
writes the gains it verified and ``control.verified``: a fingerprint of everything
the closed loop depends on, that is the subject code, the model (``model.*``,
``dynamics.*``), the stimulation settings (``stimulation.*``) and the control law
and gains (``control.*``). Any later change to one of them (a new tuning, a
re-identification, a hand edit, another person's file under a new code) no
longer matches the fingerprint, and ``wiener_pid`` refuses closed-loop control
until the check runs again. The fingerprint guards against running gains that
were never tried on this person by mistake; it is not a signature (anyone can
compute it, see ``docs/safety.md``).
"""

from collections.abc import Mapping
import hashlib
import json
from typing import Any

from wrist_fes.storage.subject import validate

VERIFIED_KEY = 'control.verified'
UNVERIFIED = 'none'
COVERED = ('subject.', 'model.', 'dynamics.', 'stimulation.', 'control.')
FINGERPRINT_CHARS = 16
PREFIX = 'v1-'  # never a number to a YAML reader


def _canonical(value: Any) -> Any:
    """Return ``value`` in a form whose JSON text is the same for equal values."""
    if isinstance(value, bool) or value is None or isinstance(value, str):
        return value
    if isinstance(value, (int, float)):
        return repr(float(value))
    if isinstance(value, (list, tuple)):
        return [_canonical(v) for v in value]
    return str(value)


def fingerprint(values: Mapping[str, Any]) -> str:
    """
    Return the fingerprint of the keys the closed loop depends on ('v1-' + 16 hex digits).

    :param values: a subject's flat dotted values (validated here: defaults filled in).
    :raises ConfigError: if the values are not a valid subject.
    """
    covered = {k: _canonical(v) for k, v in sorted(validate(values, 'fingerprint').items())
               if k.startswith(COVERED) and k != VERIFIED_KEY and v is not None}
    text = json.dumps(covered, sort_keys=True, separators=(',', ':'))
    return PREFIX + hashlib.sha256(text.encode('utf-8')).hexdigest()[:FINGERPRINT_CHARS]


def verification_problem(values: Mapping[str, Any]) -> str:
    """
    Return why the subject's gains may not run closed-loop control ('' if verified).

    :param values: a subject's flat dotted values (validated).
    """
    stamp = values.get(VERIFIED_KEY, UNVERIFIED)
    if stamp in (None, '', UNVERIFIED):
        return (f'the gains of subject {values.get("subject.id")!r} were never verified on '
                f'the person ({VERIFIED_KEY} is {UNVERIFIED!r})')
    if stamp != fingerprint(values):
        return (f'the subject file changed since its gains were verified on the person '
                f'({VERIFIED_KEY}={stamp!r} does not match the model, stimulation and control '
                'values now in it)')
    return ''


def verified(values: Mapping[str, Any]) -> dict:
    """Return ``values`` (validated, defaults filled in) with ``control.verified`` set."""
    out = validate(values, 'subject being verified')
    out[VERIFIED_KEY] = fingerprint(out)
    return out
