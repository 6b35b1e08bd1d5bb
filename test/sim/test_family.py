# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The seeded family of virtual subjects (sim/family.py)."""

import dataclasses

import numpy as np
import pytest

from wrist_fes.errors import ConfigError
from wrist_fes.sim import family
from wrist_fes.sim.physiology import SUBJECTS, VirtualWrist
from wrist_fes.sim.rig import VirtualRig


def test_the_family_holds_s1_s2_unchanged_and_twenty_named_members():
    members = family.family()
    assert [m.name for m in members] == list(family.NAMES)
    assert len(members) == 22 and family.NAMES[:2] == ('S1', 'S2')
    assert members[0].profile == SUBJECTS['S1'] and members[1].profile == SUBJECTS['S2']
    assert members[0].design is None and members[2].design is not None
    again = family.family()
    assert [m.profile for m in again] == [m.profile for m in members], 'seeded'
    other = family.family(seed=family.FAMILY_SEED + 1)
    assert other[2].profile != members[2].profile


@pytest.mark.parametrize('name', sorted(family.RANGES))
def test_the_latin_hypercube_spans_every_range_end_to_end(name):
    low, high = family.RANGES[name]
    values = sorted(getattr(d, name) for d in family.designs())
    stratum = (high - low) / family.FAMILY_SIZE
    assert low <= values[0] < low + stratum and high - stratum < values[-1] <= high
    bins = np.floor((np.asarray(values) - low) / stratum).astype(int)
    assert sorted(bins) == list(range(family.FAMILY_SIZE)), 'one member per stratum'


@pytest.mark.parametrize('name', ['F01', 'F07', 'F15'])
def test_a_member_has_its_design_delay_limb_and_range(name):
    member = family.virtual_subject(name)
    p, d = member.profile, member.design
    assert p.emd_s == d.emd_s and p.pw_threshold_us == d.pw_threshold_us
    assert p.pw_saturation_us == pytest.approx(d.pw_threshold_us + 6 * d.spread_us)
    assert p.tau_fall_s == pytest.approx(d.fall_ratio * d.tau_rise_s)
    wn, zeta = family.limb_linearisation(p, family.OPERATING_FRACTION * d.max_flexion_deg)
    assert wn == pytest.approx(d.natural_frequency_rad_s, rel=1e-3)
    assert zeta == pytest.approx(d.damping_ratio, rel=1e-3)
    quiet = dataclasses.replace(p, tremor_deg=0.0, drift_nm=0.0, gain_sd=0.0,
                                threshold_sd_us=0.0, saturation_sd_us=0.0,
                                fatigue_time_s=1e9)
    wrist = VirtualWrist(quiet, 0)
    rest = wrist.rest_angle_deg
    for _ in range(400):  # 4 s at the pulse-width ceiling
        wrist.step(350.0, 0.01)
    assert wrist.angle_deg - rest == pytest.approx(d.max_flexion_deg, abs=0.5)


def test_members_carry_their_sensor_mount_into_the_rig():
    member = family.virtual_subject('F07')
    rig = VirtualRig('F07', seed=3)
    assert rig.profile == member.profile and rig.mount == member.mount
    assert rig.imu.tilt_deg == member.design.tilt_deg
    assert rig.imu.gyro_bias_dps[1] == member.design.gyro_bias_dps
    assert abs(member.design.tilt_deg) <= 10.0 and abs(member.design.gyro_bias_dps) <= 3.0
    assert VirtualRig('S1', seed=3).imu.tilt_deg == 0.0


def test_an_unknown_name_is_refused_with_the_known_ones():
    with pytest.raises(ConfigError, match="virtual subject 'F21' unknown: allowed S1, S2, F01"):
        family.virtual_subject('F21')
    with pytest.raises(ConfigError, match='size=0 is out of range'):
        family.designs(0)
