# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The main job from a colcon install, in a Python environment without wrist_fes installed.

A ROS user builds the package with colcon and runs ``ros2 run wrist_fes wrist-fes demo``,
which executes ``<install>/lib/wrist_fes/wrist-fes``. The interpreter's ``bin/`` then
holds none of the node executables; the demo must find them where colcon put them
(``lib/wrist_fes``, through the running command's folder or the ament index on
``AMENT_PREFIX_PATH``).

The environment is an overlay venv that sees this repository's ``.venv`` packages (ROS
wheels, runtime libraries, colcon) but not its editable wrist_fes: a ``.pth`` adds the
site-packages folder as a plain path, so the editable install's own ``.pth`` hook
never runs. colcon runs in the overlay, so the installed scripts' interpreter is the
overlay's.
"""

import os
from pathlib import Path
import subprocess
import sys
import sysconfig

import pytest

REPO = Path(__file__).resolve().parents[1]


def _run(argv, cwd, env, timeout):
    return subprocess.run(argv, cwd=cwd, env=env, capture_output=True, text=True,
                          timeout=timeout)


@pytest.fixture(scope='module')
def overlay(tmp_path_factory):
    """Return (python, clean env) of a venv where wrist_fes is not importable."""
    root = tmp_path_factory.mktemp('overlay')
    base = getattr(sys, '_base_executable', sys.executable)
    made = _run([base, '-m', 'venv', '--without-pip', str(root / 'venv')], root, None, 120)
    assert made.returncode == 0, made.stderr
    python = root / 'venv' / 'bin' / 'python'
    site = _run([str(python), '-c', 'import sysconfig; print(sysconfig.get_paths()["purelib"])'],
                root, None, 60).stdout.strip()
    shared = sysconfig.get_paths()['purelib']
    (Path(site) / 'shared_packages.pth').write_text(f'{shared}\nimport ros_wheels_bootstrapper\n')
    env = {k: v for k, v in os.environ.items() if k not in ('PYTHONPATH', 'AMENT_PREFIX_PATH')}
    env['PATH'] = os.pathsep.join([str(python.parent), '/usr/bin', '/bin'])
    return python, env, root


@pytest.fixture(scope='module')
def install(overlay):
    python, env, root = overlay
    built = _run([str(python), '-m', 'colcon', 'build', '--base-paths', str(REPO),
                  '--build-base', str(root / 'build'), '--install-base', str(root / 'install')],
                 root, env, 600)
    assert built.returncode == 0, built.stdout[-3000:] + built.stderr[-3000:]
    return root / 'install' / 'wrist_fes'


def test_the_overlay_has_no_wrist_fes(overlay):
    python, env, root = overlay
    probe = _run([str(python), '-c', 'import rclpy, numpy, colcon_core; import wrist_fes'],
                 root, env, 60)
    assert probe.returncode != 0 and "No module named 'wrist_fes'" in probe.stderr, probe.stderr


@pytest.mark.ros
def test_demo_quick_runs_from_the_install_to_a_report(overlay, install, ros_env, tmp_path):
    python, env, _ = overlay
    command = install / 'lib' / 'wrist_fes' / 'wrist-fes'
    assert command.read_text().splitlines()[0] == f'#!{python}', 'built outside the overlay'
    site = next(install.glob('lib/python3*/site-packages'))
    ros = ('ROS_DOMAIN_ID', 'ROS_LOCALHOST_ONLY', 'ROS_AUTOMATIC_DISCOVERY_RANGE')
    run_env = {**env, **{k: ros_env[k] for k in ros},
               'PYTHONPATH': str(site), 'AMENT_PREFIX_PATH': str(install)}  # setup.bash's two
    out = tmp_path / 'report'
    result = _run([str(command), 'demo', '--quick', '--out', str(out)], tmp_path, run_env, 1500)
    tail = result.stdout[-3000:] + result.stderr[-3000:]
    assert result.returncode == 0, tail
    assert 'not found' not in result.stderr, tail
    assert (out / 'report.md').is_file(), sorted(p.name for p in out.iterdir())
