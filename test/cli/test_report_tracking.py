# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The main job's tracking table: the step trials only, never a profile's references."""

import json
from pathlib import Path
import types

import numpy as np

from wrist_fes.cli import report
from wrist_fes.storage.bag_reader import Series


def _recording():
    """Two 10 s steps (30, 50 deg) at t 0-25 s, then a 20 s sine profile (50 Hz)."""
    t = np.arange(0.0, 50.0, 0.02)
    ref = np.where(t < 10.0, 30.0, np.where(t < 12.0, 0.0, np.where(t < 22.0, 50.0, 0.0)))
    sine = (t >= 27.0) & (t < 47.0)
    ref = np.where(sine, 30.0 + 12.0 * np.sin(2 * np.pi * 0.25 * (t - 27.0)), ref)
    t_angle = np.arange(0.0, 50.0, 0.01)
    target = np.interp(t_angle, t, ref)
    angle = np.zeros_like(target)  # a first-order wrist, time constant 0.3 s
    for k in range(1, target.size):
        angle[k] = angle[k - 1] + (target[k - 1] - angle[k - 1]) * 0.01 / 0.3
    return {'wrist/reference': Series(t + 1000.0, ref),
            'wrist/angle': Series(t_angle + 1000.0, angle)}


def test_the_tracking_table_counts_the_step_trials_not_the_profile(tmp_path, monkeypatch):
    monkeypatch.setattr(report, 'read_series', lambda bags, topics: _recording())
    session = types.SimpleNamespace(out=tmp_path, plan=types.SimpleNamespace(track_s=10.0,
                                                                             subject='S1'),
                                    tracking_wall_s=[999.0, 1025.0])
    (tmp_path / 'figures').mkdir()
    lines = report.tracking_section(session, tmp_path / 'figures')
    assert '2 trials;' in lines[2]
    data = json.loads(Path(tmp_path / 'tracking_report.json').read_text())
    assert sorted(t['reference_deg'] for t in data['trials']) == [30.0, 50.0]
    # without the window every sample of the sine was a "trial" (the bug)
    session.tracking_wall_s = []
    lines = report.tracking_section(session, tmp_path / 'figures')
    assert int(lines[2].split()[0]) > 100
