# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
wrist_fes.cli.graph: the isolated environment, per-process logs, waits, stopping everything.

And where the main job finds the node executables: venv bin/, the command's folder, ament.
"""

import os
from pathlib import Path
import sys
import time

import pytest

from wrist_fes.cli import graph as cli_graph
from wrist_fes.cli.graph import fresh_domain_id, Graph, GraphError, isolated_ros_env

PY = sys.executable


def _script(text: str) -> list[str]:
    return [PY, '-c', text]


def test_a_given_domain_replaces_the_callers_and_isolates_discovery(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', '7')
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    monkeypatch.setenv('ROS_LOCALHOST_ONLY', '0')
    monkeypatch.setenv('ROS_STATIC_PEERS', '192.0.2.1')
    env = isolated_ros_env(42)
    assert env['ROS_DOMAIN_ID'] == '42'
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert env['ROS_LOCALHOST_ONLY'] == '1'
    assert 'ROS_STATIC_PEERS' not in env
    assert env['PYTHONUNBUFFERED'] == '1'


def test_without_a_domain_the_callers_settings_are_kept(monkeypatch):
    monkeypatch.setenv('ROS_DOMAIN_ID', '7')
    monkeypatch.setenv('ROS_AUTOMATIC_DISCOVERY_RANGE', 'SUBNET')
    assert isolated_ros_env()['ROS_DOMAIN_ID'] == '7'
    assert isolated_ros_env()['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    monkeypatch.delenv('ROS_DOMAIN_ID')
    assert 1 <= int(isolated_ros_env()['ROS_DOMAIN_ID']) <= 200


def test_fresh_domain_ids_are_in_range_and_not_all_equal():
    ids = {fresh_domain_id() for _ in range(50)}
    assert ids <= set(range(1, 201)) and len(ids) > 1


def test_a_restarted_name_gets_its_own_log_and_waits_see_only_its_output(tmp_path):
    graph = Graph({}, tmp_path / 'logs', cwd=tmp_path)
    try:
        first = graph.start('node', _script("print('ready 1', flush=True)"))
        first.wait_for('ready 1', 10)
        first.wait_exit(10)
        second = graph.start('node', _script(
            "import time; time.sleep(0.3); print('ready 2', flush=True); time.sleep(30)"))
        assert [m.log.name for m in graph.started] == ['node.log', 'node-2.log']
        assert graph.members['node'] is second
        assert 'ready 1' not in second.output()
        second.wait_for('ready 2', 10)
        assert (tmp_path / 'logs' / 'node.log').read_text().strip() == 'ready 1'
    finally:
        graph.end_all(grace_s=2.0)
    assert all(m.popen.poll() is not None for m in graph.started)


def test_wait_for_matches_a_line_printed_just_before_exit_and_names_an_early_exit(tmp_path):
    graph = Graph({}, tmp_path)
    done = graph.start('done', _script("print('bye', flush=True)"))
    done.wait_exit(10)
    assert done.wait_for('bye', 1).group(0) == 'bye'
    failed = graph.start('failed', _script("import sys; print('oops'); sys.exit(3)"))
    with pytest.raises(GraphError, match=r"failed exited with code 3 before printing 'ready'"):
        failed.wait_for('ready', 10)
    quiet = graph.start('quiet', _script('import time; time.sleep(30)'))
    with pytest.raises(GraphError, match=r"quiet did not print 'ready' within 0.2 s"):
        quiet.wait_for('ready', 0.2)
    graph.end_all(grace_s=2.0)


def test_end_all_interrupts_everything_and_kills_what_ignores_sigint(tmp_path):
    graph = Graph({}, tmp_path, cwd=tmp_path)
    polite = graph.start('polite', _script(  # prints its SIGINT disposition (a diagnosis)
        "import signal, time\ntry:\n    print('up', signal.getsignal(signal.SIGINT), flush=True)"
        "\n    time.sleep(30)\nexcept KeyboardInterrupt:\n    print('interrupted', flush=True)"))
    stubborn = graph.start('stubborn', _script(
        'import signal, time; signal.signal(signal.SIGINT, signal.SIG_IGN); '
        "print('up', flush=True); time.sleep(30)"))
    polite.wait_for('up', 10)
    stubborn.wait_for('up', 10)
    start = time.monotonic()
    graph.end_all(grace_s=1.0)
    assert time.monotonic() - start < 5.0
    assert polite.popen.returncode == 0 and 'interrupted' in polite.output(), \
        f'polite: code {polite.popen.returncode}, output {polite.output()!r}'
    assert stubborn.popen.returncode == -9


def test_stop_all_stops_an_older_process_of_a_restarted_name_too(tmp_path):
    graph = Graph({}, tmp_path)
    old = graph.start('node', _script('import time; time.sleep(30)'))
    new = graph.start('node', _script('import time; time.sleep(30)'))
    graph.stop_all(['node'])
    assert old.popen.poll() is not None and new.popen.poll() is not None


# ------------------------------------------------------------ finding the executables

def _prefix(root: Path, name: str = 'stim_bridge', indexed: bool = True) -> Path:
    """Make an install prefix holding lib/wrist_fes/<name> (and the ament index entry)."""
    lib = root / 'lib' / 'wrist_fes'
    lib.mkdir(parents=True)
    exe = lib / name
    exe.write_text('#!/bin/sh\n')
    exe.chmod(0o755)
    if indexed:
        marker = root / cli_graph.AMENT_MARKER
        marker.parent.mkdir(parents=True)
        marker.write_text('')
    return root


@pytest.fixture
def elsewhere(tmp_path, monkeypatch):
    """Run as if the interpreter and the command lived in folders without the nodes."""
    bare = tmp_path / 'bare' / 'bin'
    bare.mkdir(parents=True)
    monkeypatch.setattr(sys, 'executable', str(bare / 'python3'))
    monkeypatch.setattr(sys, 'argv', [str(bare / 'python3')])
    monkeypatch.setenv('PATH', str(bare))
    monkeypatch.delenv('AMENT_PREFIX_PATH', raising=False)
    return tmp_path


def test_found_through_the_ament_prefix_path(elsewhere, monkeypatch):
    other = _prefix(elsewhere / 'other', 'unrelated')
    install = _prefix(elsewhere / 'install')
    monkeypatch.setenv('AMENT_PREFIX_PATH', os.pathsep.join([str(other), str(install)]))
    assert cli_graph.executable('stim_bridge') == str(install / 'lib/wrist_fes/stim_bridge')


def test_a_prefix_whose_index_lacks_the_package_is_not_used(elsewhere, monkeypatch):
    install = _prefix(elsewhere / 'install', indexed=False)
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(install))
    missing = r"executable 'stim_bridge' not found in .* or on PATH"
    with pytest.raises(cli_graph.GraphError, match=missing):
        cli_graph.executable('stim_bridge')


def test_found_beside_the_running_command(elsewhere, monkeypatch):
    # ros2 run wrist_fes wrist-fes demo runs <prefix>/lib/wrist_fes/wrist-fes
    install = _prefix(elsewhere / 'install')
    monkeypatch.setattr(sys, 'argv', [str(install / 'lib/wrist_fes/wrist-fes'), 'demo'])
    assert cli_graph.executable('stim_bridge') == str(install / 'lib/wrist_fes/stim_bridge')


def test_the_venv_bin_comes_first(elsewhere, monkeypatch):
    venv_bin = elsewhere / 'venv' / 'bin'
    venv_bin.mkdir(parents=True)
    (venv_bin / 'stim_bridge').write_text('#!/bin/sh\n')
    (venv_bin / 'stim_bridge').chmod(0o755)
    monkeypatch.setattr(sys, 'executable', str(venv_bin / 'python3'))
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(_prefix(elsewhere / 'install')))
    assert cli_graph.executable('stim_bridge') == str(venv_bin / 'stim_bridge')
