# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The shipped subject files: wiener_pid refuses them, and their gains never oscillate.

Their gains are the tuner's conservative fallback (integral action only); they are
not verified on anybody (``control.verified: none``). Offline, on every virtual
subject and on a late, under-damped person, steps with them neither oscillate nor
overshoot nor wake the oscillation guard.
"""

from dataclasses import replace
from pathlib import Path

import pytest

from wrist_fes.control.check import judge_step
from wrist_fes.control.verification import verification_problem
from wrist_fes.model.wiener import WienerModel
from wrist_fes.sim.closed_loop import make_loop, run_step, VirtualPerson
from wrist_fes.sim.physiology import SUBJECTS
from wrist_fes.storage.subject import load_subject

CONFIG = Path(__file__).resolve().parents[1] / 'config'
FILES = sorted(CONFIG.glob('*.yaml'))
LATE_SOFT = replace(SUBJECTS['S1'], code='late_soft', emd_s=0.085, pw_threshold_us=175.0,
                    pw_saturation_us=235.0, inertia_kgm2=0.0245, damping_nms_per_rad=0.13,
                    active_damping_nms_per_rad=0.05)
PEOPLE = {**SUBJECTS, 'late_soft': LATE_SOFT}


def test_every_shipped_file_is_unverified():
    assert FILES
    for path in FILES:
        assert verification_problem(load_subject(path).values), path


@pytest.mark.parametrize('path', FILES, ids=lambda p: p.name)
@pytest.mark.parametrize('person', sorted(PEOPLE))
def test_shipped_gains_never_oscillate_on_a_virtual_subject(path, person):
    subject = load_subject(path)
    values = dict(subject.values)
    model = WienerModel.from_subject(subject)
    someone = VirtualPerson('S1', 11, PEOPLE[person])
    loop = make_loop(values, model)
    for reference in (30.0, 50.0):
        trace = run_step(someone, loop, reference, 10.0)
        step = judge_step(trace.t_s, trace.true_deg, reference, 0.0)
        assert trace.first_stop_s is None and loop.oscillation.events == 0
        assert step.sign_changes < 3 and step.overshoot_pct <= 5.0, (reference, step)
        someone.rest(5.0)
