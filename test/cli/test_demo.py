# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The main job's plan: the profiles after the steps, the options that change it."""

import argparse

import pytest

from wrist_fes.cli.demo import add_arguments, demo_profiles, plan_from_args
from wrist_fes.control.profiles import check_profile, Repeat


def _plan(*argv):
    parser = argparse.ArgumentParser()
    add_arguments(parser)
    return plan_from_args(parser.parse_args(list(argv)))


@pytest.mark.parametrize('quick', [False, True])
def test_the_demo_profiles_pass_the_check_of_a_typical_subject(quick):
    profiles = dict(demo_profiles(quick))
    assert set(profiles) == {'trajectory', 'repeated task'}
    for profile in profiles.values():
        checked = check_profile(profile, angle_max_deg=60.0)
        assert checked.warning == '' and checked.peak_deg <= 40.0
    repeated = profiles['repeated task']
    assert isinstance(repeated, Repeat) and repeated.repetitions == (3 if quick else 5)
    assert profiles['trajectory'].duration_s == pytest.approx(13.0 if quick else 21.0)


def test_the_plan_plays_profiles_unless_told_not_to_and_passes_the_fatigue_on():
    full, quick = _plan(), _plan('--quick')
    assert len(full.profiles) == 2 and full.fatigue == 'mild'
    assert full.estimate_s() > quick.estimate_s()
    bare = _plan('--no-profiles', '--fatigue', 'session')
    assert bare.profiles == () and bare.fatigue == 'session'
    assert bare.estimate_s() < full.estimate_s()
