# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Where identification and the recorder write by default: the data folder, not the cwd."""

from pathlib import Path

import pytest

pytestmark = pytest.mark.ros


def _env(tmp_path, variable):
    if variable == 'WRIST_FES_RUNS':
        return {'WRIST_FES_RUNS': str(tmp_path / 'data')}, tmp_path / 'data'
    return ({'HOME': str(tmp_path / 'home'), 'WRIST_FES_RUNS': '', 'ROS_HOME': ''},
            tmp_path / 'home' / '.ros' / 'wrist_fes' / 'runs')


@pytest.mark.parametrize('variable', ['WRIST_FES_RUNS', 'HOME'])
def test_recorder_default_bag_folder(procs, tmp_path, variable):
    env, expected = _env(tmp_path, variable)
    proc = procs.start('recorder', ['recorder', '--ros-args', '-p', 'topics:=[wrist/angle]'],
                       env=env)
    match = proc.wait_for(r'recording 1 topics to (\S+):', 30)
    proc.interrupt()
    assert proc.wait_exit(timeout=20) == 0, proc.output()[-2000:]
    bag = Path(match.group(1))
    assert bag.parent == expected and bag.name.startswith('record_')
    assert (bag / 'metadata.yaml').is_file()
    assert not (tmp_path / 'runs').exists(), 'runs/ created in the current directory'


@pytest.mark.parametrize('variable', ['WRIST_FES_RUNS', 'HOME'])
def test_identification_default_session_folder(procs, tmp_path, variable):
    env, expected = _env(tmp_path, variable)
    proc = procs.start('identification', [
        'identification', '--ros-args', '-p', 'min_free_mb:=1', '-p', 'subject_id:=D1',
        '-p', 'stimulation.amplitude_ma:=25.0', '-p', 'stimulation.frequency_hz:=50.0'], env=env)
    match = proc.wait_for(r'session folder (\S+);', 30)
    proc.interrupt()
    proc.wait_exit(timeout=20)
    assert Path(match.group(1)).parent == expected / 'identification'
    assert not (tmp_path / 'runs').exists(), 'runs/ created in the current directory'
