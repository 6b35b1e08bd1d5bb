# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The controller on a virtual person, offline: the oscillation guard and the tuning check."""

from dataclasses import replace

import numpy as np
import pytest

from wrist_fes.control.check import CheckSettings
from wrist_fes.control.guard import Cause
from wrist_fes.control.pid import PidGains
from wrist_fes.model.wiener import WienerModel
from wrist_fes.sim.closed_loop import make_loop, run_check, run_step, VirtualPerson
from wrist_fes.sim.physiology import SUBJECTS
from wrist_fes.storage.subject import paper_subject, validate

PLAIN = validate({**paper_subject('S1'), 'control.mode': 'plain', 'control.feedforward': False,
                  'control.kp': 1.0, 'control.ki': 4.0, 'control.offset_us': 100.0})
MODEL = WienerModel.from_subject(PLAIN)
# the person of the robustness issue: 85 ms delay, steep recruitment, under-damped limb
LATE_SOFT = replace(SUBJECTS['S1'], code='late_soft', emd_s=0.085, pw_threshold_us=175.0,
                    pw_saturation_us=235.0, inertia_kgm2=0.0245, damping_nms_per_rad=0.13,
                    active_damping_nms_per_rad=0.05)
UNSTABLE = PidGains(kp=8.0, ki=40.0, kd=0.0, n=20.0)  # us per deg: ~8x too much


def test_stable_gains_track_without_the_guard():
    trace = run_step(VirtualPerson('S1', 1), make_loop(PLAIN, MODEL), 30.0, 10.0)
    assert trace.first_stop_s is None
    assert not any('gains reduced' in n for n in trace.notes)
    assert abs(np.mean(trace.true_deg[-100:]) - 30.0) < 1.0


@pytest.mark.parametrize('subject,profile', [('S1', None), ('S2', None), ('S1', LATE_SOFT)])
def test_the_guard_reduces_then_stops_unstable_gains_within_bounded_time(subject, profile):
    person = VirtualPerson(subject, 2, profile)
    trace = run_step(person, make_loop(PLAIN, MODEL, UNSTABLE), 30.0, 10.0)
    assert trace.first_stop_s is not None, 'the guard never stopped the oscillation'
    assert trace.first_stop_s <= 4.0  # window 3 s, 4 sign changes, twice
    assert any('gains reduced x0.5' in n for n in trace.notes)
    stop = trace.t_s.index(trace.first_stop_s)
    assert trace.causes[stop] is Cause.OSCILLATION
    assert 'stimulation stopped' in trace.reasons[stop]
    assert all(pw == 0.0 for pw in trace.pw_us[stop:])  # 0 us from the stop on
    assert all(trace.reasons[stop:])  # and it stays stopped without a new reference


def test_the_offline_check_detunes_gains_that_overshoot_and_verifies_the_result():
    aggressive = {**PLAIN, 'control.kp': 3.0, 'control.ki': 14.0}
    check = run_check(VirtualPerson('S1', 3), aggressive, MODEL, 20.0,
                      CheckSettings(max_rounds=4))
    assert check.rounds[0].passed is False
    assert check.verified is not None and check.verified.factor < 1.0
    assert all(s.overshoot_pct <= 5.0 for s in check.verified.steps)
