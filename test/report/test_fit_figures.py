# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Tests of wrist_fes.report.fit_figures: the PNG files of an identification."""

import numpy as np
import pytest

from wrist_fes.errors import IdentificationError
from wrist_fes.identification.fit import identify
from wrist_fes.identification.ramp import ramp_profile
from wrist_fes.identification.trials import Trial
from wrist_fes.model.wiener import WienerModel
from wrist_fes.report.fit_figures import write_figures

PNG_MAGIC = b'\x89PNG\r\n\x1a\n'


@pytest.fixture(scope='module')
def fitted():
    model = WienerModel.paper('S2')
    pw = np.concatenate([np.zeros(50), ramp_profile(350.0, 5.0), np.zeros(100)])
    t = np.arange(pw.size) * 0.02
    rng = np.random.default_rng(0)
    trials = [Trial(f'trial{i + 1:02d}', t, pw, model.simulate(pw) + rng.normal(0, 0.3, pw.size))
              for i in range(5)]
    return identify(trials, seed=0, structures=('wiener1', 'wiener1_delay')), trials


def test_figures_are_one_png_per_validation_trial_and_the_static_curve(fitted, tmp_path):
    report, trials = fitted
    paths = write_figures(report, trials, tmp_path / 'figs')
    names = sorted(p.name for p in paths)
    expected = sorted([f'validation_{n}.png' for n in report.kept_result.best.validation_trials]
                      + ['static_curve.png'])
    assert names == expected
    for path in paths:
        data = path.read_bytes()
        assert data.startswith(PNG_MAGIC) and len(data) > 5000


def test_figures_need_the_validation_trials(fitted, tmp_path):
    report, trials = fitted
    validation = set(report.kept_result.best.validation_trials)
    with pytest.raises(IdentificationError, match='not among the trials'):
        write_figures(report, [t for t in trials if t.name not in validation], tmp_path)
