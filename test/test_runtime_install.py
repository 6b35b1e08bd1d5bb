# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
An install with the runtime requirements only (no test tools, no extras) runs the fit.

The README's ROS section installs the ROS packages and the runtime libraries, nothing
from ``requirements-dev.txt``: ``wrist-fes fit`` with default arguments and the
identification node's fit at the end of a session must work there (the optional
NARX baseline is skipped, not a traceback).
"""

import json
import os
from pathlib import Path
import subprocess
import sys

import numpy as np
import pytest

from wrist_fes.storage import bag_format, bag_messages, bag_writer
from wrist_fes.storage.subject import write_stimulation

REPO = Path(__file__).resolve().parents[1]
T0_NS = 1_700_000_000_000_000_000


def _run(argv: list[str], timeout: float, env: dict | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(argv, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, **(env or {})})


@pytest.fixture(scope='module')
def runtime_venv(tmp_path_factory) -> Path:
    """Return the bin/ of a venv with requirements-ros.txt + requirements.txt + wrist_fes."""
    venv = tmp_path_factory.mktemp('runtime') / 'venv'
    base = getattr(sys, '_base_executable', sys.executable)
    created = _run([base, '-m', 'venv', str(venv)], 300)
    assert created.returncode == 0, created.stderr
    pip = [str(venv / 'bin' / 'python'), '-m', 'pip', 'install', '-q',
           '--disable-pip-version-check']
    deps = _run([*pip, '-r', str(REPO / 'requirements-ros.txt'),
                 '-r', str(REPO / 'requirements.txt'), 'setuptools', 'wheel'], 900)
    assert deps.returncode == 0, deps.stderr[-3000:]
    package = _run([*pip, '--no-deps', '--no-build-isolation', str(REPO)], 600)
    assert package.returncode == 0, package.stderr[-3000:]
    return venv / 'bin'


def _write_session(path: Path) -> Path:
    """Write two ramp trials 0 -> 250 -> 0 us with a sigmoid answer, as a session bag."""
    t = np.arange(0.0, 2 * 14.0, 0.02)
    ramp = np.concatenate([np.zeros(100), np.linspace(0, 250, 250), np.linspace(250, 0, 250),
                           np.zeros(100)])
    pw = np.concatenate([ramp, ramp])[:t.size]
    angle = 5.0 + 40.0 / (1.0 + np.exp(-(pw - 150.0) / 20.0)) - 40.0 / (1 + np.exp(7.5))
    with bag_writer.BagWriter(path) as writer:
        writer.add_topic('stim/applied_pulse_width', bag_format.FLOAT64)
        writer.add_topic('wrist/angle', bag_format.FLOAT64)
        for ti, p, a in zip(t, pw, angle):
            t_ns = T0_NS + int(round(ti * 1e9))
            writer.write('stim/applied_pulse_width', t_ns, bag_messages.float64(float(p)))
            writer.write('wrist/angle', t_ns + 3_000_000, bag_messages.float64(float(a)))
    return path


@pytest.mark.ros
def test_runtime_venv_lacks_the_dev_tools(runtime_venv):
    probe = _run([str(runtime_venv / 'python'), '-c',
                  'import importlib.util as u; print([m for m in ("sysidentpy", "pytest") '
                  'if u.find_spec(m)])'], 120)
    assert probe.returncode == 0, probe.stderr
    assert probe.stdout.strip().splitlines()[-1] == '[]'


@pytest.mark.ros
def test_fit_with_default_arguments_runs_without_the_narx_extra(runtime_venv, tmp_path):
    bag = _write_session(tmp_path / 'session')
    out = tmp_path / 'R1.yaml'
    result = _run([str(runtime_venv / 'wrist-fes'), 'fit', str(bag), '-o', str(out), '--json',
                   '--subject-id', 'R1'], 600)
    assert result.returncode == 0, result.stderr[-3000:]
    report = json.loads(result.stdout.strip().splitlines()[-1])
    assert 'narx' not in report['structures']
    assert set(report['structures']) >= {'wiener1', 'hammerstein_wiener'}
    assert out.exists() and out.with_name('R1.fit.json').exists()


@pytest.mark.ros
def test_forcing_narx_without_the_extra_is_a_clear_error(runtime_venv, tmp_path):
    bag = _write_session(tmp_path / 'session')
    result = _run([str(runtime_venv / 'wrist-fes'), 'fit', str(bag), '--structures',
                   'wiener1,narx'], 600)
    assert result.returncode == 2, result.stderr[-3000:]
    assert 'wrist_fes[narx]' in result.stderr and 'Traceback' not in result.stderr


@pytest.mark.ros
def test_identification_node_fits_at_the_end_of_a_session_in_the_runtime_venv(
        runtime_venv, procs, tmp_path):
    link = tmp_path / 'tty'
    device = procs.start('vdev', [str(runtime_venv / 'wrist-fes'), 'virtual-device',
                                  '--link', str(link)])
    device.wait_for('virtual device ready', 60)
    # This test is about the install, not timing: generous watchdog and command timeout, so
    # that a loaded CI machine does not trip them (their bounds are tested elsewhere).
    stimulation = write_stimulation(tmp_path / 'stimulation.yaml', {
        'stimulation.amplitude_ma': 25.0, 'stimulation.frequency_hz': 50.0,
        'stimulation.pw_max_us': 350.0})
    bridge = procs.start('bridge', [str(runtime_venv / 'stim_bridge'), '--ros-args',
                                    '--params-file', str(stimulation),
                                    '-p', f'port:={link}', '-p', 'watchdog_ms:=1000',
                                    '-p', 'command_timeout_s:=0.5'])
    procs.start('filter', [str(runtime_venv / 'angle_filter'), '--ros-args',
                           '-p', 'calibration_s:=0.5'])
    bridge.wait_for('configure: ok', 60)
    node = procs.start('identification', [
        str(runtime_venv / 'identification'), '--ros-args', '--params-file', str(stimulation),
        '-p', 'trials:=2',
        '-p', 'rest_s:=0.5', '-p', 'peak_us:=300.0', '-p', 'step_us:=5.0',
        '-p', 'baseline_s:=0.3', '-p', 'min_free_mb:=1', '-p', 'fit:=true',
        '-p', 'wait_timeout_s:=60.0', '-p', 'feedback_timeout_s:=2.0',
        '-p', f'output_dir:={tmp_path}/out', '-p', 'subject_id:=R2'])
    assert node.wait_exit(timeout=300) == 0, node.output()[-3000:]
    assert 'Traceback' not in node.output()
    written = list((tmp_path / 'out').rglob('R2.yaml'))
    assert written, node.output()[-3000:]
    assert written[0].with_name('R2.fit.json').exists()
