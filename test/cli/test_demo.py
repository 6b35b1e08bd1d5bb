# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""``wrist-fes demo``: the plan and its options; a STOP on the console ends the demo."""

import argparse
from pathlib import Path

import pytest

from wrist_fes.cli import demo
from wrist_fes.cli.graph import GraphError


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


def test_console_options():
    assert _parse([]).console is False
    args = _parse(['--console', '--console-port', '0'])
    assert args.console and args.console_port == 0
    assert _parse(['--console']).console_port == 8765
    assert demo.STOP_ORDER.index('console') < demo.STOP_ORDER.index('stim_bridge'), \
        'the console may still call stim/stop while it stops'


class _Member:

    def __init__(self, text: str) -> None:
        self.text = text

    def output(self) -> str:
        return self.text


class _Graph:

    def __init__(self, console_log: str | None) -> None:
        self.members = {} if console_log is None else {'console': _Member(console_log)}


def _session(console_log):
    plan = demo.plan_from_args(_parse(['--quick']))
    return demo.DemoSession(plan, Path('.'), _Graph(console_log), demo.Progress(1.0), None,
                            console_port=0)


def test_a_stop_on_the_console_ends_the_demo_before_it_re_arms():
    _session(None).check_console_stop()
    _session('[INFO] console: open http://127.0.0.1:1/?token=x\n').check_console_stop()
    session = _session('[WARN] [console]: STOP from the console: stopped\n')
    with pytest.raises(GraphError, match='STOP was pressed on the operator console'):
        session.check_console_stop()
