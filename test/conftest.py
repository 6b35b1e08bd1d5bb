# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Shared fixtures: an isolated ROS 2 environment and processes that always end.

Every test that starts nodes uses ``ros_env`` (a fresh ROS_DOMAIN_ID and
localhost-only discovery) and ``procs`` (starts processes, waits on their
output instead of sleeping, and kills every one of them at teardown, also when
the test fails).
"""

import os
from pathlib import Path
import random
import re
import signal
import subprocess
import sys
import time
from typing import Dict, List, Optional

import pytest

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent


def pytest_configure(config):
    """Register the markers used in this suite."""
    config.addinivalue_line('markers', 'ros: starts rclpy nodes as processes')
    config.addinivalue_line('markers', 'linter: style checks of the package')


def fresh_domain_id() -> int:
    """Return a ROS_DOMAIN_ID unlikely to be in use by a concurrent run (1..200)."""
    rng = random.Random(os.getpid() * 1000003 + time.monotonic_ns())
    return rng.randint(1, 200)


@pytest.fixture
def ros_env(monkeypatch) -> Dict[str, str]:
    """Return (and apply to this process) an environment isolated to localhost."""
    env = dict(os.environ)
    env.update({
        'ROS_DOMAIN_ID': str(fresh_domain_id()),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        'ROS_LOCALHOST_ONLY': '1',
        'PYTHONUNBUFFERED': '1',
        'RCUTILS_LOGGING_BUFFERED_STREAM': '0',
    })
    env.pop('ROS_STATIC_PEERS', None)
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOCALHOST_ONLY'):
        monkeypatch.setenv(key, env[key])
    return env


class Proc:
    """A started process whose combined output goes to a log file."""

    def __init__(self, name: str, popen: subprocess.Popen, log: Path) -> None:
        self.name = name
        self.popen = popen
        self.log = log

    def output(self) -> str:
        """Return everything the process printed so far."""
        return self.log.read_text(encoding='utf-8', errors='replace')

    def wait_for(self, pattern: str, timeout: float = 20.0) -> re.Match:
        """
        Wait until the output matches ``pattern`` (polls the log; no fixed sleep).

        :raises AssertionError: on timeout or if the process exits first.
        """
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            match = regex.search(self.output())
            if match:
                return match
            if self.popen.poll() is not None:
                match = regex.search(self.output())
                if match:
                    return match
                raise AssertionError(f'{self.name} exited ({self.popen.returncode}) before '
                                     f'printing {pattern!r}:\n{self.output()[-3000:]}')
            time.sleep(0.02)
        raise AssertionError(f'{self.name} did not print {pattern!r} within {timeout} s:\n'
                             f'{self.output()[-3000:]}')

    def wait_exit(self, timeout: float = 20.0) -> int:
        """Wait for the process to exit; return its code."""
        return self.popen.wait(timeout=timeout)

    def kill9(self) -> None:
        """Send SIGKILL."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGKILL)
            self.popen.wait(timeout=10)

    def interrupt(self) -> None:
        """Send SIGINT (Ctrl-C)."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)


class Procs:
    """Start processes for one test; end all of them at teardown."""

    def __init__(self, env: Dict[str, str], logdir: Path) -> None:
        self.env = env
        self.logdir = logdir
        self.started: List[Proc] = []

    def start(self, name: str, args: List[str], env: Optional[Dict[str, str]] = None) -> Proc:
        """Start ``args`` (args[0] looked up in the venv's bin/ first)."""
        exe = BIN / args[0]
        argv = [str(exe) if exe.exists() else args[0], *args[1:]]
        log = self.logdir / f'{name}-{len(self.started)}.log'
        handle = open(log, 'wb')
        popen = subprocess.Popen(argv, stdout=handle, stderr=subprocess.STDOUT,
                                 env={**self.env, **(env or {})}, cwd=str(self.logdir),
                                 start_new_session=True)
        handle.close()
        proc = Proc(name, popen, log)
        self.started.append(proc)
        return proc

    def close(self) -> None:
        """SIGINT everything, then SIGKILL what is left after 5 s."""
        for proc in reversed(self.started):
            proc.interrupt()
        deadline = time.monotonic() + 5.0
        for proc in self.started:
            try:
                proc.popen.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                os.killpg(proc.popen.pid, signal.SIGKILL)
                proc.popen.wait(timeout=5)


@pytest.fixture
def procs(ros_env, tmp_path):
    """Yield a :class:`Procs`; every process it started is ended afterwards."""
    manager = Procs(ros_env, tmp_path)
    try:
        yield manager
    finally:
        manager.close()


@pytest.fixture
def rclpy_nodes(ros_env):
    """
    Initialise rclpy in this process (isolated env); destroy listed nodes and shut down after.

    Append each node the test creates; they are destroyed before ``rclpy.try_shutdown()``.
    """
    import rclpy
    rclpy.init()
    nodes: list = []
    try:
        yield nodes
    finally:
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
