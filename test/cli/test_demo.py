# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""``wrist-fes demo``: the plan and its options (the run itself is the main job)."""

import argparse

import pytest

from wrist_fes.cli import demo


def _parse(argv):
    parser = argparse.ArgumentParser()
    demo.add_arguments(parser)
    return parser.parse_args(argv)


def test_any_family_member_can_be_the_virtual_subject():
    plan = demo.plan_from_args(_parse(['--subject', 'F07', '--quick']))
    assert plan.subject == 'F07' and plan.id_trials == 5
    assert plan.excitation_trials == 2 and plan.excitation_s == 6.0
    no_excitation = demo.Plan(**{**plan.__dict__, 'excitation_trials': 0})
    assert plan.estimate_s() - no_excitation.estimate_s() == pytest.approx(
        2 * (6.0 + 2.0 + plan.id_rest_s))


def test_an_unknown_subject_is_refused(capsys):
    with pytest.raises(SystemExit):
        _parse(['--subject', 'F99'])
    assert "invalid choice: 'F99'" in capsys.readouterr().err
