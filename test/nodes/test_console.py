# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The console node as a process: its URL, its parameters, its subject, a clean exit."""

import json
import re
import urllib.error
import urllib.request

import pytest

from wrist_fes.storage.subject import paper_subject, write_subject

URL = r'console: open (http://127\.0\.0\.1:\d+)/\?token=([\w-]+)'


def _state(base: str, token: str) -> dict:
    with urllib.request.urlopen(f'{base}/api/state?token={token}', timeout=5) as response:
        return json.loads(response.read())


@pytest.mark.ros
def test_url_subject_limit_and_sigint(procs, tmp_path):
    subject = write_subject(tmp_path / 'S1.yaml', paper_subject('S1'))
    proc = procs.start('console', ['console', '--ros-args', '--params-file', str(subject),
                                   '-p', 'port:=0'])
    base, token = proc.wait_for(URL, 30).groups()
    state = _state(base, token)
    assert state['angle_max_deg'] == pytest.approx(paper_subject('S1')['safety.angle_max_deg'])
    assert state['subject']['subject.id'] == 'paper_S1'
    assert state['subject']['source'] == 'subject file'
    assert state['summary']['state'] == 'unknown', 'no bridge: the state is not known'
    proc.interrupt()
    assert proc.wait_exit(20) == 0, proc.output()[-2000:]
    assert 'Traceback' not in proc.output()


@pytest.mark.ros
def test_without_a_subject_file_no_reference_is_sent(procs):
    proc = procs.start('console', ['console', '--ros-args', '-p', 'port:=0'])
    base, token = proc.wait_for(URL, 30).groups()
    request = urllib.request.Request(f'{base}/api/reference?token={token}', data=b'{"value": 10}',
                                     method='POST')
    with pytest.raises(urllib.error.HTTPError) as err:
        urllib.request.urlopen(request, timeout=5)
    assert err.value.code == 409 and 'not known yet' in json.loads(err.value.read())['message']


@pytest.mark.ros
@pytest.mark.parametrize('args,words', [
    (['-p', 'port:=70000'], r'port.*70000'),
    (['-p', 'rate_hz:=20'], r'rate_hz.*decimal point'),
    (['-p', 'disconnect_timeout_s:=0.05'], r'disconnect_timeout_s.*0\.05'),
    (['-p', 'safety.angle_max_deg:=120.0'], r'safety\.angle_max_deg.*120'),
])
def test_bad_parameters_are_refused_naming_them(procs, args, words):
    proc = procs.start('console', ['console', '--ros-args', *args])
    assert proc.wait_exit(30) == 2, proc.output()[-2000:]
    assert re.search(words, proc.output()), proc.output()[-2000:]
    assert 'console: open' not in proc.output()
