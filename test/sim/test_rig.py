# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The offline virtual rig: person plus sensor, stepped by pulses."""

import math

import pytest

from wrist_fes.errors import ConfigError
from wrist_fes.estimation.imu import ImuReading
from wrist_fes.sim.rig import VirtualRig


def test_pulse_runs_20_ms_and_returns_two_100_hz_samples():
    rig = VirtualRig('S1', seed=0)
    first, second = rig.pulse(0.0)
    assert isinstance(first, ImuReading) and first.is_finite()
    assert first.t_s == pytest.approx(0.01) and second.t_s == pytest.approx(0.02)
    assert rig.t_s == pytest.approx(0.02)
    rig.pulse(0.0)
    assert rig.t_s == pytest.approx(0.04)


def test_rest_returns_one_sample_per_10_ms():
    rig = VirtualRig('S2', seed=0)
    readings = rig.rest(1.0)
    assert len(readings) == 100
    assert readings[-1].t_s == pytest.approx(1.0)
    assert rig.rest(0.0) == []


def test_raw_last_is_the_last_sample_in_counts():
    rig = VirtualRig('S1', seed=1)
    assert rig.raw_last is None
    _, last = rig.pulse(100.0)
    raw = rig.raw_last
    assert last.accel == rig.scale.accel_to_si(raw[:3])
    assert last.gyro == rig.scale.gyro_to_si(raw[3:])


def test_stimulation_flexes_and_the_accelerometer_sees_it():
    rig = VirtualRig('S1', seed=2)
    rest = rig.true_angle_deg
    for _ in range(150):  # 3 s at 50 Hz
        _, reading = rig.pulse(240.0)
    assert rig.true_angle_deg - rest > 20.0
    ax, ay, az = reading.accel
    tilt = math.degrees(math.atan2(ax, math.hypot(ay, az)))
    # offsets (<= 50 mg) and tremor keep the raw tilt within a few degrees of the truth
    assert tilt == pytest.approx(rig.true_angle_deg, abs=4.0)


def test_same_seed_same_readings():
    def run(seed):
        rig = VirtualRig('S2', seed=seed)
        return [rig.pulse(200.0) for _ in range(50)]
    assert run(3) == run(3)
    assert run(3) != run(4)


@pytest.mark.parametrize('pw', [-1.0, 350.5, math.nan, math.inf])
def test_pulse_rejects_widths_outside_0_to_350_us(pw):
    with pytest.raises(ConfigError):
        VirtualRig().pulse(pw)


def test_unknown_subject_and_negative_rest_are_rejected():
    with pytest.raises(ConfigError, match='S3'):
        VirtualRig('S3')
    with pytest.raises(ConfigError):
        VirtualRig().rest(-1.0)
