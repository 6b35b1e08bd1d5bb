# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Where the main job finds the node executables: venv bin/, the command's folder, ament."""

import os
from pathlib import Path
import sys

import pytest

from wrist_fes.cli import graph


def _prefix(root: Path, name: str = 'stim_bridge', indexed: bool = True) -> Path:
    """Make an install prefix holding lib/wrist_fes/<name> (and the ament index entry)."""
    lib = root / 'lib' / 'wrist_fes'
    lib.mkdir(parents=True)
    exe = lib / name
    exe.write_text('#!/bin/sh\n')
    exe.chmod(0o755)
    if indexed:
        marker = root / graph.AMENT_MARKER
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
    assert graph.executable('stim_bridge') == str(install / 'lib/wrist_fes/stim_bridge')


def test_a_prefix_whose_index_lacks_the_package_is_not_used(elsewhere, monkeypatch):
    install = _prefix(elsewhere / 'install', indexed=False)
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(install))
    with pytest.raises(graph.GraphError, match=r"executable 'stim_bridge' not found in .* or "
                                               'on PATH'):
        graph.executable('stim_bridge')


def test_found_beside_the_running_command(elsewhere, monkeypatch):
    # ros2 run wrist_fes wrist-fes demo runs <prefix>/lib/wrist_fes/wrist-fes
    install = _prefix(elsewhere / 'install')
    monkeypatch.setattr(sys, 'argv', [str(install / 'lib/wrist_fes/wrist-fes'), 'demo'])
    assert graph.executable('stim_bridge') == str(install / 'lib/wrist_fes/stim_bridge')


def test_the_venv_bin_comes_first(elsewhere, monkeypatch):
    venv_bin = elsewhere / 'venv' / 'bin'
    venv_bin.mkdir(parents=True)
    (venv_bin / 'stim_bridge').write_text('#!/bin/sh\n')
    (venv_bin / 'stim_bridge').chmod(0o755)
    monkeypatch.setattr(sys, 'executable', str(venv_bin / 'python3'))
    monkeypatch.setenv('AMENT_PREFIX_PATH', str(_prefix(elsewhere / 'install')))
    assert graph.executable('stim_bridge') == str(venv_bin / 'stim_bridge')
