# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The dynamics fit on excitation trials (identification/dynamics.py)."""

import numpy as np
import pytest

from wrist_fes.errors import IdentificationError
from wrist_fes.identification.dynamics import fit_dynamics
from wrist_fes.identification.excitation import excitation_profile, levels_between
from wrist_fes.identification.trials import Trial
from wrist_fes.model.dynamics import LimbDynamics
from wrist_fes.model.wiener import WienerModel

TRUTH = LimbDynamics(delay_s=0.08, activation_tau_s=0.2, deactivation_tau_s=0.12,
                     natural_frequency_rad_s=7.0, damping_ratio=0.55, gain=1.0)


def _trials(dynamics: LimbDynamics, model: WienerModel, gains, noise_deg: float,
            seed: int = 0) -> list[Trial]:
    rng = np.random.default_rng(seed)
    levels = levels_between(130.0, 280.0, 0.2, 0.6)
    rest = model.rest_angle_deg
    out = []
    for k, g in enumerate(gains):
        pw = np.r_[np.zeros(50), excitation_profile(levels, 6.0, 50.0, seed + k), np.zeros(50)]
        v = (np.asarray(model.static_curve(pw)) - rest) * (pw > 0)
        y = g * dynamics.simulate(v) + noise_deg * rng.standard_normal(pw.size)
        out.append(Trial(f'excitation{k + 1:02d}', np.arange(pw.size) * 0.02, pw, y + 3.0))
    return out


def test_fit_recovers_known_dynamics_despite_per_trial_gain_changes():
    model = WienerModel.paper('S1')
    fit = fit_dynamics(_trials(TRUTH, model, (0.95, 1.05), noise_deg=0.05), model)
    d = fit.dynamics
    assert d.delay_s == pytest.approx(0.08, abs=0.005)
    assert d.activation_tau_s == pytest.approx(0.2, rel=0.1)
    assert d.deactivation_tau_s == pytest.approx(0.12, rel=0.1)
    assert d.natural_frequency_rad_s == pytest.approx(7.0, rel=0.05)
    assert d.damping_ratio == pytest.approx(0.55, abs=0.05)
    assert d.gain == pytest.approx(1.0, abs=0.06)
    assert min(fit.fit_percent) > 98.0 and fit.rms_deg < 0.1
    assert len(fit.held_out_percent) == 2
    assert max(fit.held_out_percent) < 90.0, "a held-out trial is predicted with the others' gain"
    steady = fit_dynamics(_trials(TRUTH, model, (1.0, 1.0), noise_deg=0.05), model)
    assert min(steady.held_out_percent) > 97.0
    values = fit.subject_values()
    assert values['dynamics.fit_percent'] == pytest.approx(fit.score_percent)
    assert fit.to_json()['trials'] == ['excitation01', 'excitation02']


def test_fit_with_one_trial_scores_in_sample_and_refuses_flat_trials():
    model = WienerModel.paper('S1')
    one = fit_dynamics(_trials(TRUTH, model, (1.0,), noise_deg=0.05), model)
    assert one.held_out_percent == () and one.score_percent == one.fit_percent[0]
    flat = _trials(TRUTH, model, (0.0,), noise_deg=0.0)
    with pytest.raises(IdentificationError, match='no usable excitation trial among 1'):
        fit_dynamics(flat, model)
