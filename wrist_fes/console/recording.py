# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Recording on and off from the console: the console's own ``recorder`` process.

``start`` runs the package's ``recorder`` executable with ``output`` set to a new
folder ``<record_dir>/console_<date>_<time>`` (a rosbag2 MCAP bag); ``stop``
sends it SIGINT (the recorder closes the bag cleanly) and SIGKILL after
``STOP_WAIT_S``. Only the recorder this console started can be stopped here; a
recorder started by someone else (the demo's) is shown, not touched. The
process is started through an injected ``spawn`` so tests need no process.
"""

from collections.abc import Callable
from datetime import datetime
import os
from pathlib import Path
import shutil
import signal
import subprocess
import sys
import threading
from typing import Protocol

STOP_WAIT_S = 10.0


class Process(Protocol):
    """The part of ``subprocess.Popen`` used here."""

    pid: int

    def poll(self) -> int | None:
        """Return the exit code, or None while running."""

    def send_signal(self, sig: int) -> None:
        """Send a signal."""

    def wait(self, timeout: float | None = None) -> int:
        """Wait for the exit; return the code."""


def recorder_executable() -> str | None:
    """Return the ``recorder`` executable beside this program (ros2 run, venv) or on PATH."""
    for folder in (Path(sys.argv[0]).resolve().parent, Path(sys.executable).parent):
        candidate = folder / 'recorder'
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return str(candidate)
    return shutil.which('recorder')


def _spawn(argv: list[str], log: Path) -> Process:
    with open(log, 'ab') as handle:
        return subprocess.Popen(argv, stdout=handle, stderr=subprocess.STDOUT,
                                start_new_session=True)


class Recording:
    """
    The console's recorder: at most one at a time.

    :param record_dir: folder that receives one bag folder per recording.
    :param spawn: starts ``argv`` with its output appended to a log file.
    :param executable: the recorder program (None: not found, start refuses).
    :param now: wall clock for the folder's name.
    """

    def __init__(self, record_dir: Path, spawn: Callable[[list[str], Path], Process] = _spawn,
                 executable: str | None = None,
                 now: Callable[[], datetime] = datetime.now) -> None:
        self.record_dir = Path(record_dir)
        self._spawn = spawn
        self._executable = executable
        self._now = now
        self._lock = threading.Lock()
        self.process: Process | None = None
        self.path: Path | None = None

    @property
    def running(self) -> bool:
        """Return True while the console's recorder runs."""
        return self.process is not None and self.process.poll() is None

    def start(self) -> tuple[bool, str]:
        """Start a recorder into a new bag folder; return (ok, message)."""
        with self._lock:
            if self.running:
                return False, f'already recording to {self.path}'
            if self._executable is None:
                return False, 'the recorder executable was not found beside the console'
            stamp = self._now().strftime('%Y%m%d_%H%M%S')
            path, n = self.record_dir / f'console_{stamp}', 1
            while path.exists():
                n += 1
                path = self.record_dir / f'console_{stamp}_{n}'
            try:
                self.record_dir.mkdir(parents=True, exist_ok=True)
                self.process = self._spawn([self._executable, '--ros-args', '-p',
                                            f'output:={path.resolve()}'],
                                           self.record_dir / 'recorder.log')
            except OSError as err:
                return False, f'cannot start the recorder in {self.record_dir}: {err}'
            self.path = path.resolve()
            return True, f'recording to {self.path}'

    def stop(self) -> tuple[bool, str]:
        """Stop the console's recorder (SIGINT, then SIGKILL after STOP_WAIT_S)."""
        with self._lock:
            process, path = self.process, self.path
            if process is None or process.poll() is not None:
                self.process = None
                return False, 'this console is not recording (another recorder is not ' \
                              'stopped from here)'
            process.send_signal(signal.SIGINT)
            try:
                code = process.wait(timeout=STOP_WAIT_S)
            except subprocess.TimeoutExpired:
                process.send_signal(signal.SIGKILL)
                code = process.wait(timeout=STOP_WAIT_S)
            self.process = None
            return code == 0, f'recording stopped (exit {code}); bag {path}'
