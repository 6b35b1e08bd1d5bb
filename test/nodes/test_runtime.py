# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""run_node: signals, the safe exit on a valid context, the exit-code table (processes)."""

import os
from pathlib import Path
import signal
import sys

import pytest

from wrist_fes.nodes.runtime import ExitCode
from wrist_fes.storage.subject import write_stimulation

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


def _stimulation(tmp_path: Path) -> list[str]:
    """Return the --params-file arguments of a stimulation-only file (the bridge needs one)."""
    path = write_stimulation(tmp_path / 'stimulation.yaml', {
        'stimulation.amplitude_ma': 25.0, 'stimulation.frequency_hz': 50.0,
        'stimulation.pw_max_us': 350.0})
    return ['--params-file', str(path)]


def _thread_policies(pid: int) -> set[int]:
    return {os.sched_getscheduler(int(tid.name)) for tid in Path(f'/proc/{pid}/task').iterdir()}


def test_a_safety_path_node_runs_every_thread_at_its_realtime_priority(procs, tmp_path):
    device = procs.start('vdev', ['wrist-fes', 'virtual-device', '--link', str(tmp_path / 'tty')])
    device.wait_for('virtual device ready', 30)
    bridge = procs.start('bridge', ['stim_bridge', '--ros-args', *_stimulation(tmp_path), '-p',
                                    f'port:={tmp_path / "tty"}'])
    match = bridge.wait_for(r'(real-time scheduling: SCHED_FIFO priority 10 on \d+ thread|'
                            r'real-time scheduling refused)', 30)
    bridge.wait_for('configure: ok', 30)
    policies = _thread_policies(bridge.popen.pid)
    if match.group(0).startswith('real-time scheduling refused'):
        assert os.SCHED_FIFO not in policies  # the log said what was (not) applied
    else:
        assert policies == {os.SCHED_FIFO}, f'threads not all SCHED_FIFO: {policies}'
        assert os.sched_getparam(bridge.popen.pid).sched_priority == 10


def test_realtime_priority_zero_keeps_normal_scheduling(procs, tmp_path):
    device = procs.start('vdev', ['wrist-fes', 'virtual-device', '--link', str(tmp_path / 'tty'),
                                  '--realtime-priority', '0'])
    device.wait_for('virtual device ready', 30)
    bridge = procs.start('bridge', ['stim_bridge', '--ros-args', *_stimulation(tmp_path), '-p',
                                    f'port:={tmp_path / "tty"}', '-p', 'realtime_priority:=0'])
    bridge.wait_for(r'normal scheduling \(realtime_priority is 0\)', 30)
    bridge.wait_for('configure: ok', 30)
    assert os.SCHED_FIFO not in _thread_policies(bridge.popen.pid)
    assert os.SCHED_FIFO not in _thread_policies(device.popen.pid)


def test_an_out_of_range_realtime_priority_is_a_refused_start(procs, tmp_path):
    bridge = procs.start('bridge', ['stim_bridge', '--ros-args', *_stimulation(tmp_path),
                                    '-p', f'port:={tmp_path}/tty', '-p', 'realtime_priority:=80'])
    assert bridge.wait_exit(30) == ExitCode.BAD_PARAMETER
    assert 'realtime_priority' in bridge.output() and 'Traceback' not in bridge.output()
