# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Iterative learning: convergence on a delayed plant, limits, resets, short repetitions."""

import math

import numpy as np
import pytest

from wrist_fes.control.ilc import IlcConfig, IterativeLearning
from wrist_fes.control.profiles import MinimumJerk, Move
from wrist_fes.errors import ConfigError

DT = 0.02
GAIN_DEG_PER_US = 0.4  # the toy plant's static gain
TAU_S = 0.2
DELAY = 4  # samples


def _reference():
    return MinimumJerk(0.0, (Move(40.0, 1.0, 0.5), Move(0.0, 1.0, 0.5))).values(
        np.arange(150) * DT)


def _repetition(ilc, ref, kp=1.0, offset_us=0.0, pw_max=350.0, key='task', number=1,
                samples=None):
    """Run one repetition of a first-order plant with delay under P control plus the ILC."""
    n = ref.size if samples is None else samples
    ilc.begin(key, number, ref.size)
    y, pending, errors, outputs = 0.0, [0.0] * DELAY, [], []
    a = math.exp(-DT / TAU_S)
    for k in range(n):
        error = ref[k] - y
        base = min(max(offset_us + kp * error, 0.0), pw_max)
        u = min(max(base + ilc.correction_us(k), 0.0), pw_max)
        ilc.record(k, error, 1.0 / GAIN_DEG_PER_US, base, u >= pw_max)
        pending.append(u)
        y = a * y + (1.0 - a) * GAIN_DEG_PER_US * pending.pop(0)
        errors.append(error)
        outputs.append(u)
    return ilc.end(), np.array(errors), np.array(outputs)


def test_learning_cuts_the_error_within_a_few_repetitions():
    ilc = IterativeLearning(IlcConfig(pw_max_us=350.0, gain=0.8, lead_s=0.12, max_step_us=60.0))
    ref = _reference()
    rmse = [_repetition(ilc, ref, number=j + 1)[0].rmse_deg for j in range(10)]
    assert rmse[4] <= 0.3 * rmse[0], rmse
    assert rmse[9] <= rmse[4] * 1.05, rmse
    assert all(b <= a * 1.05 for a, b in zip(rmse, rmse[1:])), rmse  # no blow-up


def test_learning_rate_limit_bounds_each_change():
    ilc = IterativeLearning(IlcConfig(pw_max_us=350.0, gain=1.0, max_step_us=5.0))
    update, _, _ = _repetition(ilc, _reference())
    assert update.learned and update.max_change_us <= 5.0 + 1e-9
    assert update.max_change_us > 4.0


def test_correction_never_pushes_the_command_beyond_pw_max():
    ilc = IterativeLearning(IlcConfig(pw_max_us=80.0, gain=1.0, max_step_us=100.0))
    ref = _reference()  # 40 deg needs 100 us: unreachable under 80 us
    for j in range(6):
        _repetition(ilc, ref, kp=0.5, pw_max=80.0, number=j + 1)
    # the recorded base of the last repetition plus the correction stays within [0, 80]
    ilc.begin('task', 7, ref.size)
    base = np.linspace(0.0, 80.0, ref.size)
    for k in range(ref.size):
        ilc.record(k, 30.0, 3.0, base[k], False)
    update = ilc.end()
    assert np.all(base + ilc.table_us <= 80.0 + 1e-9)
    assert np.all(base + ilc.table_us >= -1e-9)
    assert update.peak_us <= 80.0
    assert np.max(base + ilc.table_us) == pytest.approx(80.0)  # the limit is reached, not more


def test_saturated_samples_do_not_raise_the_correction():
    ilc = IterativeLearning(IlcConfig(pw_max_us=100.0, gain=1.0, lead_s=0.0, q_cutoff_hz=10.0))
    ilc.begin('t', 1, 10)
    for k in range(10):
        ilc.record(k, 5.0, 2.0, 100.0 if k < 5 else 50.0, k < 5)
    ilc.end()
    table = ilc.table_us
    assert np.all(table[:3] <= 1.0)  # held at pw_max: not raised (the filter smears a little)
    assert np.all(table[6:] > 5.0)


def test_a_new_task_or_length_resets_and_a_short_repetition_teaches_nothing():
    ilc = IterativeLearning(IlcConfig(pw_max_us=350.0))
    ref = _reference()
    _repetition(ilc, ref, key='a')
    assert np.max(np.abs(ilc.table_us)) > 1.0
    before = ilc.table_us
    update, _, _ = _repetition(ilc, ref, key='a', number=2, samples=50)
    assert not update.learned and update.coverage == pytest.approx(50 / 150)
    assert np.array_equal(ilc.table_us, before)
    ilc.begin('b', 1, ref.size)
    assert np.all(ilc.table_us == 0.0) and ilc.correction_us(3) == 0.0
    ilc.end()
    ilc.begin('b', 2, 99)
    assert ilc.table_us.size == 99


def test_corrections_outside_a_repetition_are_zero_and_bad_samples_are_ignored():
    ilc = IterativeLearning(IlcConfig(pw_max_us=350.0, lead_s=0.0))
    assert ilc.correction_us(0) == 0.0
    ilc.begin('t', 1, 4)
    ilc.record(0, math.nan, 1.0, 0.0, False)
    ilc.record(9, 1.0, 1.0, 0.0, False)
    for k in range(1, 4):
        ilc.record(k, 1.0, 1.0, 0.0, False)
    assert ilc.correction_us(-1) == 0.0 and ilc.correction_us(4) == 0.0
    update = ilc.end()
    assert update.coverage == pytest.approx(0.75) and not ilc.active


@pytest.mark.parametrize('field, value', [
    ('gain', 0.0), ('gain', 2.0), ('lead_s', -0.1), ('q_cutoff_hz', 30.0),
    ('max_step_us', 0.0), ('pw_max_us', 400.0), ('min_coverage', 0.0),
])
def test_bad_settings_are_refused(field, value):
    with pytest.raises(ConfigError, match=field.split('_')[0]):
        IlcConfig(**{'pw_max_us': 300.0, field: value})


def test_begin_and_end_misuse_is_refused():
    ilc = IterativeLearning(IlcConfig(pw_max_us=300.0))
    with pytest.raises(ConfigError, match='without begin'):
        ilc.end()
    with pytest.raises(ConfigError, match='task_key'):
        ilc.begin('', 1, 10)
    with pytest.raises(ConfigError, match='samples'):
        ilc.begin('t', 1, 1)
