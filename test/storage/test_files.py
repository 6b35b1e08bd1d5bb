# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The default data folder: never the current directory."""

from pathlib import Path

from wrist_fes.storage import files


def test_runs_dir_follows_the_environment(monkeypatch, tmp_path):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setenv('HOME', str(tmp_path / 'home'))
    monkeypatch.delenv(files.RUNS_ENV, raising=False)
    monkeypatch.delenv('ROS_HOME', raising=False)
    assert files.runs_dir() == (tmp_path / 'home' / '.ros' / 'wrist_fes' / 'runs').resolve()
    monkeypatch.setenv('ROS_HOME', str(tmp_path / 'roshome'))
    assert files.runs_dir() == (tmp_path / 'roshome' / 'wrist_fes' / 'runs').resolve()
    monkeypatch.setenv(files.RUNS_ENV, 'data')  # relative: resolved once, here
    assert files.runs_dir() == tmp_path / 'data'
    assert files.runs_dir().is_absolute()
    assert not (Path.cwd() / 'runs').exists()
