# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The page's figure of a finished identification, as data the page draws itself.

From the subject file the identification wrote and its fit report (JSON beside
it): the kept model's static curve, steady-state angle (deg) against a constant
pulse width 0-350 us (the Wiener model's ``static_curve``, paper Eq. 1-2 at
steady state), and the held-out % best fit (paper Eq. 3) of every structure
fitted. No plotting library: the page draws it on a canvas.
"""

import json
import math
from pathlib import Path

import numpy as np

from wrist_fes.errors import WristFesError
from wrist_fes.hardware import PW_HARD_MAX_US
from wrist_fes.model.wiener import WienerModel
from wrist_fes.storage.subject import load_subject

CURVE_POINTS = 71


def fit_view(subject_yaml: str, fit_report: str = '') -> dict:
    """
    Return the figure data of a fit, or {'error': why} if the files cannot be read.

    :param subject_yaml: the subject file the identification wrote.
    :param fit_report: its fit report (JSON); '' to show the curve only.
    """
    try:
        subject = load_subject(subject_yaml)
        model = WienerModel.from_subject(subject)
    except (WristFesError, OSError) as err:
        return {'error': f'cannot draw the fit of {subject_yaml}: {err}'}
    pw_us = np.linspace(0.0, PW_HARD_MAX_US, CURVE_POINTS)
    angle = np.asarray(model.static_curve(pw_us), dtype=float)
    view = {'subject_id': str(subject['subject.id']),
            'structure': str(subject['model.structure']),
            'curve': [[round(float(u), 1), round(float(a), 3)] for u, a in zip(pw_us, angle)
                      if math.isfinite(a)],
            'structures': [], 'kept': None}
    if fit_report:
        view.update(_report_rows(Path(fit_report)))
    return view


def _report_rows(path: Path) -> dict:
    try:
        report = json.loads(path.read_text(encoding='utf-8'))
        structures = report['structures']
        kept = report['kept']
        rows = [{'name': name, 'held_out_percent': r.get('held_out_mean_percent'),
                 'usable': bool(r.get('controller_usable'))} for name, r in structures.items()]
        summary = {'structure': kept['structure'], 'mean_percent': kept.get('mean_percent'),
                   'held_out_percent': kept.get('held_out_mean_percent')}
        return {'structures': rows, 'kept': summary}
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as err:
        return {'report_error': f'fit report {path} unreadable: {err}'}
