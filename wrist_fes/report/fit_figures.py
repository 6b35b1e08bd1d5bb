# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Figures of an identification (PNG): measured vs model per validation trial, static curve.

Drawn with matplotlib's object API (``matplotlib.figure.Figure``, Agg canvas), so
no pyplot state and no display are involved; safe inside a node.
"""

from collections.abc import Sequence
from pathlib import Path

from matplotlib.figure import Figure
import numpy as np

from wrist_fes.errors import IdentificationError
from wrist_fes.identification.fit import model_prediction_deg
from wrist_fes.identification.results import IdentificationReport
from wrist_fes.identification.trials import Trial
from wrist_fes.model.wiener import PW_HARD_MAX_US, WienerModel

DPI = 110


def _by_name(trials: Sequence[Trial]) -> dict[str, Trial]:
    return {t.name: t for t in trials}


def validation_figure(report: IdentificationReport, trial: Trial, path: str | Path,
                      percent: float) -> Path:
    """
    Draw measured vs model angle (deg) and the pulse width (us) of one validation trial.

    The kept model is drawn solid; the paper's structure (wiener1), when fitted and
    not kept, dashed for comparison.
    """
    fig = Figure(figsize=(8.0, 4.5), dpi=DPI)
    ax = fig.add_subplot(1, 1, 1)
    t = trial.t_s - trial.t_s[0]
    ax.plot(t, trial.angle_deg, color='black', lw=1.2, label='measured')
    kept = report.kept_result
    ax.plot(t, model_prediction_deg(kept.model, trial), color='tab:red', lw=1.2,
            label=f'{kept.name} (iteration {kept.best.iteration}): {percent:.1f} %')
    names = {r.name for r in report.structures}
    if kept.name != 'wiener1' and 'wiener1' in names:
        paper = report.structure('wiener1')
        ax.plot(t, model_prediction_deg(paper.model, trial), color='tab:blue', lw=1.0,
                ls='--', label='wiener1 (paper structure)')
    ax.set_xlabel('time in trial (s)')
    ax.set_ylabel('flexion angle (deg)')
    ax.grid(True, alpha=0.3)
    pw_ax = ax.twinx()
    pw_ax.plot(t, trial.pw_us, color='tab:gray', lw=0.8, alpha=0.6)
    pw_ax.set_ylabel('pulse width (us)', color='tab:gray')
    pw_ax.set_ylim(0.0, 1.6 * PW_HARD_MAX_US)
    ax.legend(loc='upper left', fontsize=8)
    ax.set_title(f'validation trial {trial.name}: measured vs model (Eq. 3 % best fit)')
    fig.tight_layout()
    fig.savefig(str(path))
    return Path(path)


def static_curve_figure(report: IdentificationReport, trials: Sequence[Trial],
                        path: str | Path) -> Path:
    """
    Draw the kept model's static curve and the measured ramp points (angle above rest).

    Measured points are every usable trial's (pulse width, angle above rest) pairs,
    rising and falling branches; the mean pw_thresh and pw_sat are marked.
    """
    fig = Figure(figsize=(7.0, 4.5), dpi=DPI)
    ax = fig.add_subplot(1, 1, 1)
    for i, trial in enumerate(t for t in trials if t.usable):
        ax.plot(trial.pw_us, trial.angle_rel_deg, color='tab:gray', lw=0.6, alpha=0.5,
                label='measured ramps (above rest)' if i == 0 else None)
    u = np.linspace(0.0, PW_HARD_MAX_US, 351)
    for result in report.structures:
        if not result.controller_usable:
            continue
        model = result.model
        assert isinstance(model, WienerModel)  # controller_usable: a Wiener structure
        curve = model.static_curve(u) - model.rest_angle_deg
        if result.name == report.kept:
            ax.plot(u, curve, label=result.name, lw=2.0, color='tab:red')
        else:
            ax.plot(u, curve, label=result.name, lw=1.0, ls='--')
    summary = report.summary_dict
    for key, text in (('pw_thresh_us', 'pw_thresh'), ('pw_sat_us', 'pw_sat')):
        ax.axvline(summary[key][0], color='black', lw=0.8, ls=':')
        ax.text(summary[key][0], 1.0, f' {text}', rotation=90, va='bottom', fontsize=8)
    ax.set_xlabel('pulse width (us)')
    ax.set_ylabel('flexion above rest (deg)')
    ax.set_xlim(0.0, PW_HARD_MAX_US)
    ax.grid(True, alpha=0.3)
    ax.legend(loc='upper left', fontsize=8)
    ax.set_title('static curve (steady state) vs measured ramp points')
    fig.tight_layout()
    fig.savefig(str(path))
    return Path(path)


def write_figures(report: IdentificationReport, trials: Sequence[Trial],
                  directory: str | Path) -> list[Path]:
    """
    Write the PNG figures into ``directory`` (created if needed); return their paths.

    validation_<trial>.png for each validation trial of the kept model's best
    iteration, and static_curve.png.

    :raises IdentificationError: if a validation trial is not among ``trials``.
    """
    out_dir = Path(directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    named = _by_name(trials)
    best = report.kept_result.best
    paths = []
    for name, percent in zip(best.validation_trials, best.best_fit_percent):
        if name not in named:
            raise IdentificationError(f'validation trial {name} is not among the trials given '
                                      'to write_figures')
        paths.append(validation_figure(report, named[name], out_dir / f'validation_{name}.png',
                                       percent))
    paths.append(static_curve_figure(report, trials, out_dir / 'static_curve.png'))
    return paths


def kept_model_figures(model: WienerModel, trials: Sequence[Trial], fit_report: dict,
                       directory: str | Path) -> list[Path]:
    """
    Draw the kept model (from the subject file) against the fit report's validation trials.

    Used by the main job's report, which reads the fit the identification node wrote
    (no second fit): one ``validation_<trial>.png`` per validation trial named in
    ``fit_report['kept']``. Trials missing from ``trials`` are skipped.
    """
    out_dir = Path(directory)
    out_dir.mkdir(parents=True, exist_ok=True)
    named = _by_name(trials)
    kept = fit_report['kept']
    paths = []
    for name, percent in zip(kept['validation_trials'], kept['best_fit_percent']):
        trial = named.get(name)
        if trial is None:
            continue
        fig = Figure(figsize=(8.0, 4.5), dpi=DPI)
        ax = fig.add_subplot(1, 1, 1)
        t = trial.t_s - trial.t_s[0]
        ax.plot(t, trial.angle_deg, color='black', lw=1.2, label='measured')
        ax.plot(t, model_prediction_deg(model, trial), color='tab:red', lw=1.2,
                label=f'{kept["structure"]} (iteration {kept["iteration"]}): {percent:.1f} %')
        ax.set_xlabel('time in trial (s)')
        ax.set_ylabel('flexion angle (deg)')
        ax.grid(True, alpha=0.3)
        ax.legend(loc='upper left', fontsize=8)
        ax.set_title(f'validation trial {name}: measured vs kept model (Eq. 3 % best fit)')
        fig.tight_layout()
        path = out_dir / f'validation_{name}.png'
        fig.savefig(str(path))
        paths.append(path)
    return paths
