# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""From an identification report to the subject file's values (model, limits, starting gains)."""

from collections.abc import Mapping
from typing import Any

from wrist_fes.identification.results import IdentificationReport
from wrist_fes.model.wiener import PW_HARD_MAX_US, WienerModel
from wrist_fes.storage.subject import paper_subject, validate


ANGLE_MARGIN_DEG = 5.0  # safety.angle_max_deg = mean max flexion + this (capped at 90)
ANGLE_CAP_DEG = 90.0


def _default_gains(model: WienerModel, pw_mid_us: float) -> dict[str, float]:
    """
    Return the paper-model default gains rescaled to this model's small-signal gain.

    The gain from u to x is the DC gain times the input polynomial's slope at the
    middle of the response range (1 for a plain Wiener model); the defaults keep
    the paper model's loop gain. ``wrist-fes tune`` replaces them.
    """
    paper = paper_subject('S1')
    slope = 0.5 * (float(model.input_map(pw_mid_us + 1.0))
                   - float(model.input_map(pw_mid_us - 1.0)))
    gain = model.linear.dc_gain * max(slope, 1e-3)
    scale = WienerModel.paper('S1').linear.dc_gain / gain
    return {'control.kp': min(paper['control.kp'] * scale, 1e3),
            'control.ki': min(paper['control.ki'] * scale, 1e4),
            'control.kd': min(paper['control.kd'] * scale, 1e3),
            'control.n': paper['control.n']}


def subject_values(report: IdentificationReport, subject_id: str,
                   base: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """
    Return validated flat subject values from the identification.

    Model keys from the kept model; ``stimulation.pw_max_us`` = mean measured
    pw_sat (never above 350 us); ``safety.angle_max_deg`` = mean max flexion +
    5 deg (capped at 90 deg); control gains = defaults scaled to the model's DC
    gain (``wrist-fes tune`` replaces them). Other keys come from ``base`` (e.g.
    the previous subject file) or the schema defaults.

    :raises ConfigError: if the result does not pass the subject schema.
    """
    model = report.kept_model
    summary = report.summary_dict
    values: dict[str, Any] = {k: v for k, v in paper_subject('S1').items()
                              if not k.startswith(('model.', 'control.kp', 'control.ki',
                                                   'control.kd', 'control.n'))}
    if base:
        values.update({k: v for k, v in base.items() if not k.startswith('model.')})
    values.update(model.to_subject_values())
    values.update(_default_gains(model, 0.5 * (summary['pw_thresh_us'][0]
                                               + summary['pw_sat_us'][0])))
    values['subject.id'] = subject_id
    values['stimulation.pw_max_us'] = float(min(max(summary['pw_sat_us'][0], 1.0),
                                                PW_HARD_MAX_US))
    values['safety.angle_max_deg'] = float(min(max(summary['max_flexion_deg'][0]
                                                   + ANGLE_MARGIN_DEG, 5.0), ANGLE_CAP_DEG))
    return validate(values, 'identified subject')


def subject_report(report: IdentificationReport) -> dict[str, Any]:
    """Return the flat fit report for the subject file's ``fit:`` section (units in names)."""
    kept = report.kept_result
    out: dict[str, Any] = {
        'structure': kept.name, 'iteration': kept.best.iteration, 'seed': report.seed,
        'trials': list(report.trials),
        'excluded_trials': [f'{n} ({r})' for n, r in report.excluded],
        'validation_trials': list(kept.best.validation_trials),
        'best_fit_percent': [round(p, 3) for p in kept.best.best_fit_percent],
        'best_fit_mean_sd_percent': [round(kept.best.mean_percent, 3),
                                     round(kept.best.sd_percent, 3)],
    }
    for name, (mean, sd) in report.summary:
        out[f'{name}_mean_sd'] = [round(mean, 4), round(sd, 4)]
    for result in report.structures:
        mean, sd = result.held_out
        out[f'held_out_{result.name}_mean_sd_percent'] = [round(mean, 3), round(sd, 3)]
    return out
