# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Recording on and off from the console, with a fake process."""

from datetime import datetime
import signal
import subprocess

from wrist_fes.console.recording import Recording


class FakeProcess:
    """A recorder that exits on SIGINT (or only on SIGKILL if ``stubborn``)."""

    pid = 4242

    def __init__(self, stubborn: bool = False) -> None:
        self.code = None
        self.signals: list = []
        self.stubborn = stubborn

    def poll(self):
        return self.code

    def send_signal(self, sig):
        self.signals.append(sig)
        if sig == signal.SIGKILL or not self.stubborn:
            self.code = 0 if sig == signal.SIGINT else -9

    def wait(self, timeout=None):
        if self.code is None:
            raise subprocess.TimeoutExpired('recorder', timeout)
        return self.code


def _recording(tmp_path, process, executable='/opt/ros/lib/wrist_fes/recorder'):
    started = []

    def spawn(argv, log):
        started.append((argv, log))
        return process
    made = Recording(tmp_path / 'bags', spawn, executable,
                     now=lambda: datetime(2026, 1, 2, 3, 4, 5))
    return made, started


def test_start_names_a_new_bag_folder_and_stop_closes_it(tmp_path):
    process = FakeProcess()
    recording, started = _recording(tmp_path, process)
    ok, text = recording.start()
    assert ok and recording.running
    argv, log = started[0]
    expected = (tmp_path / 'bags' / 'console_20260102_030405').resolve()
    assert argv == ['/opt/ros/lib/wrist_fes/recorder', '--ros-args', '-p', f'output:={expected}']
    assert text == f'recording to {expected}' and log.parent == tmp_path / 'bags'
    assert recording.start() == (False, f'already recording to {expected}')
    ok, text = recording.stop()
    assert ok and process.signals == [signal.SIGINT] and not recording.running
    assert 'exit 0' in text and str(expected) in text


def test_an_existing_folder_is_never_reused(tmp_path):
    (tmp_path / 'bags' / 'console_20260102_030405').mkdir(parents=True)
    recording, started = _recording(tmp_path, FakeProcess())
    recording.start()
    assert started[0][0][-1].endswith('console_20260102_030405_2')


def test_stop_kills_a_recorder_that_ignores_sigint(tmp_path, monkeypatch):
    monkeypatch.setattr('wrist_fes.console.recording.STOP_WAIT_S', 0.0)
    process = FakeProcess(stubborn=True)
    recording, _ = _recording(tmp_path, process)
    recording.start()
    ok, text = recording.stop()
    assert not ok and process.signals == [signal.SIGINT, signal.SIGKILL] and 'exit -9' in text


def test_refusals_name_the_reason(tmp_path):
    recording, _ = _recording(tmp_path, FakeProcess(), executable=None)
    assert recording.start() == (False, 'the recorder executable was not found beside the '
                                        'console')
    ok, text = recording.stop()
    assert not ok and 'not recording' in text
