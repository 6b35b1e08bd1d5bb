# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""run_node: signals, the safe exit on a valid context, the exit-code table (processes)."""

from pathlib import Path
import signal
import sys

import pytest

from wrist_fes.nodes.runtime import ExitCode

pytestmark = pytest.mark.ros

PROBE = str(Path(__file__).with_name('node_probe.py'))


def test_exit_codes_are_one_table():
    assert [(c.name, c.value) for c in ExitCode] == [
        ('DONE', 0), ('ABORTED', 1), ('BAD_PARAMETER', 2), ('FIT_FAILED', 3)]


@pytest.mark.parametrize('signum', [signal.SIGINT, signal.SIGTERM])
def test_a_signal_runs_the_safe_exit_on_a_valid_context(procs, signum):
    proc = procs.start('probe', [sys.executable, PROBE, 'slow-exit'])
    proc.wait_for('probe ready', 30)
    proc.popen.send_signal(signum)
    proc.wait_for('safe exit start', 10)
    proc.popen.send_signal(signum)  # a second signal must not cut the safe exit short
    assert proc.wait_exit(10) == ExitCode.DONE
    out = proc.output()
    assert 'safe exit start: context ok True' in out
    assert 'safe exit end: context ok True' in out, out
    assert 'Traceback' not in out and 'context is invalid' not in out, out


def test_a_refused_start_is_logged_and_exits_2(procs):
    proc = procs.start('probe', [sys.executable, PROBE, 'bad-start'])
    assert proc.wait_exit(30) == ExitCode.BAD_PARAMETER
    proc.wait_for(r'\[ERROR\] \[[\d.]+\] \[probe\]: bad parameter: probe: parameter x=7 is out '
                  r'of range: allowed 0 to 1; not started, no stimulation sent', 1)
    assert 'safe exit' not in proc.output() and 'Traceback' not in proc.output()
