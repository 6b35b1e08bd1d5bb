# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The ``ros2 run`` contract, checked without ros2cli.

``colcon build`` (colcon-core + colcon-ros, as on a real ROS machine) installs the
package into a temporary prefix; ``ros2 run wrist_fes <name>`` looks for an
ament index entry and an executable ``lib/wrist_fes/<name>``, so both are
asserted, and every executable is started and must exit cleanly.
"""

import configparser
import os
from pathlib import Path
import signal
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[1]
NODES = ('stim_bridge', 'angle_filter', 'identification', 'wiener_pid', 'recorder',
         'reference_profile', 'console')
COMMANDS = ('wrist-fes', 'virtual_device')


@pytest.fixture(scope='module')
def install(tmp_path_factory):
    base = tmp_path_factory.mktemp('colcon')
    colcon = Path(sys.executable).parent / 'colcon'
    result = subprocess.run(
        [str(colcon), 'build', '--base-paths', str(REPO), '--build-base', str(base / 'build'),
         '--install-base', str(base / 'install')],
        cwd=base, capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    return base / 'install' / 'wrist_fes'


def _console_scripts(prefix: Path):
    egg = next(prefix.glob('lib/python3*/site-packages/wrist_fes-*.egg-info'))
    parser = configparser.ConfigParser()
    parser.read(egg / 'entry_points.txt')
    return sorted(parser['console_scripts'])


def test_ament_index_and_share_files(install):
    assert (install / 'share/ament_index/resource_index/packages/wrist_fes').is_file()
    assert (install / 'share/wrist_fes/package.xml').is_file()
    for folder in ('config', 'launch'):
        source = sorted(p.name for p in (REPO / folder).iterdir() if p.is_file())
        installed = sorted(p.name for p in (install / 'share/wrist_fes' / folder).iterdir())
        assert source and installed == source, f'{folder}: {installed} != {source}'


def test_the_console_page_is_installed_with_the_package(install):
    site = next(install.glob('lib/python3*/site-packages'))
    static = next(site.glob('**/wrist_fes/console/static'))
    source = sorted(p.name for p in (REPO / 'wrist_fes/console/static').iterdir())
    assert sorted(p.name for p in static.iterdir()) == source
    assert {'index.html', 'console.js', 'console.css'} <= set(source)


@pytest.mark.ros
def test_the_installed_console_serves_its_page(install, procs, ros_env):
    import urllib.request
    proc = procs.start('console', [str(install / 'lib/wrist_fes/console'), '--ros-args', '-p',
                                   'port:=0'], env=_env(install, ros_env))
    base, token = proc.wait_for(r'console: open (http://127\.0\.0\.1:\d+)/\?token=([\w-]+)',
                                timeout=30).groups()
    for path in ('/', '/static/console.js', '/static/console.css'):
        with urllib.request.urlopen(f'{base}{path}?token={token}', timeout=5) as response:
            assert response.status == 200 and len(response.read()) > 500, path
    proc.interrupt()
    assert proc.wait_exit(timeout=15) == 0, proc.output()[-2000:]


def test_every_node_is_an_executable_where_ros2_run_looks(install):
    scripts = _console_scripts(install)
    assert set(NODES) | set(COMMANDS) <= set(scripts)
    for name in scripts:
        exe = install / 'lib' / 'wrist_fes' / name
        assert exe.is_file() and os.access(exe, os.X_OK), f'{exe} missing or not executable'


def _env(install: Path, ros_env):
    site = next(install.glob('lib/python3*/site-packages'))
    env = dict(ros_env)
    env['PYTHONPATH'] = os.pathsep.join([str(site), env.get('PYTHONPATH', '')])
    env['AMENT_PREFIX_PATH'] = os.pathsep.join([str(install), env.get('AMENT_PREFIX_PATH', '')])
    return env


@pytest.mark.parametrize('name', COMMANDS)
def test_commands_answer_help(install, ros_env, name):
    result = subprocess.run([str(install / 'lib/wrist_fes' / name), '--help'],
                            capture_output=True, text=True, timeout=60,
                            env=_env(install, ros_env), cwd=install)
    assert result.returncode == 0, result.stderr
    assert 'usage' in result.stdout.lower()


@pytest.mark.ros
@pytest.mark.parametrize('name', NODES)
def test_node_starts_and_exits_cleanly_on_sigint(install, procs, ros_env, name):
    args = [str(install / 'lib/wrist_fes' / name)]
    # these need a subject file
    if name in ('wiener_pid', 'stim_bridge', 'identification', 'reference_profile'):
        args += ['--ros-args', '--params-file',
                 str(install / 'share/wrist_fes/config/paper_S1.yaml')]
    if name == 'wiener_pid':  # the shipped gains are not verified: only check mode runs them
        args += ['-p', 'check_mode:=true']
    if name == 'console':  # any free port: another run may hold the default
        args += ['--ros-args', '-p', 'port:=0']
    proc = procs.start(name, args, env=_env(install, ros_env))
    proc.wait_for(r'\[', timeout=30)  # the node's first log line
    assert proc.popen.poll() is None, f'{name} exited early:\n{proc.output()}'
    proc.interrupt()
    proc.wait_exit(timeout=15)
    output = proc.output()
    assert 'Traceback' not in output, output
    assert proc.popen.returncode in (0, -signal.SIGINT, 130), \
        f'{name} -> {proc.popen.returncode}\n{output}'


def test_the_test_harness_is_not_installed(install):
    site = next(install.glob('lib/python3*/site-packages'))
    installed = sorted(p.name for p in site.iterdir())
    assert 'wrist_fes' in installed
    assert not {'harness', 'test', 'benchmarks'} & set(installed), installed
