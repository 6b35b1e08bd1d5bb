# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Start, watch and stop the graph's processes (one OS process per node).

Each process gets the same isolated ROS environment and its own log file; the
graph can wait on a log line, notice a process that died, measure each
process's CPU, and stop everything in a safe order (the controller before the
bridge, the bridge before the device).
"""

from dataclasses import dataclass
import os
from pathlib import Path
import random
import re
import shutil
import signal
import subprocess
import sys
import time
from typing import Dict, List, Optional

import psutil

from wrist_fes.errors import WristFesError


class GraphError(WristFesError):
    """A process of the graph failed; the message names it and the cause."""


def isolated_ros_env(domain_id: Optional[int] = None) -> Dict[str, str]:
    """Return an environment with its own ROS_DOMAIN_ID and localhost-only discovery."""
    env = dict(os.environ)
    env.setdefault('ROS_DOMAIN_ID', str(domain_id if domain_id is not None
                                        else random.randint(1, 200)))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('ROS_LOCALHOST_ONLY', '1')
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
    return env


def executable(name: str) -> str:
    """Return the path of one of the package's executables (venv bin/ first)."""
    candidate = Path(sys.executable).parent / name
    if candidate.exists():
        return str(candidate)
    found = shutil.which(name)
    if found is None:
        raise GraphError(f'executable {name!r} not found next to {sys.executable} or on PATH')
    return found


@dataclass
class Member:
    """One running process of the graph."""

    name: str
    popen: subprocess.Popen
    log: Path
    started: float

    def output(self) -> str:
        """Return what the process printed so far."""
        try:
            return self.log.read_text(encoding='utf-8', errors='replace')
        except OSError:
            return ''

    def tail(self, lines: int = 15) -> str:
        """Return the last lines of the process's output."""
        return '\n'.join(self.output().splitlines()[-lines:])


class Graph:
    """The processes of one run."""

    def __init__(self, env: Dict[str, str], logdir: Path) -> None:
        self.env = env
        self.logdir = logdir
        self.members: Dict[str, Member] = {}
        self.cpu: Dict[str, Dict[str, float]] = {}
        logdir.mkdir(parents=True, exist_ok=True)

    def start(self, name: str, argv: List[str]) -> Member:
        """Start a process; its output goes to ``<logdir>/<name>.log``."""
        log = self.logdir / f'{name}.log'
        with open(log, 'ab') as handle:
            popen = subprocess.Popen([executable(argv[0]), *argv[1:]], stdout=handle,
                                     stderr=subprocess.STDOUT, env=self.env,
                                     start_new_session=True)
        member = Member(name, popen, log, time.monotonic())
        self.members[name] = member
        return member

    def wait_for(self, name: str, pattern: str, timeout_s: float) -> re.Match:
        """
        Wait for a line matching ``pattern`` in a process's output.

        :raises GraphError: if it exits first or the timeout passes.
        """
        member = self.members[name]
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout_s
        while True:
            match = regex.search(member.output())
            if match:
                return match
            if member.popen.poll() is not None:
                raise GraphError(f'{name} exited with code {member.popen.returncode} before '
                                 f'it was ready:\n{member.tail()}')
            if time.monotonic() > deadline:
                raise GraphError(f'{name} was not ready within {timeout_s:.0f} s '
                                 f'(waited for {pattern!r}):\n{member.tail()}')
            time.sleep(0.05)

    def check_alive(self, names: Optional[List[str]] = None) -> None:
        """Raise GraphError naming the first listed process that has exited."""
        for name in names or list(self.members):
            member = self.members.get(name)
            if member is not None and member.popen.poll() is not None:
                raise GraphError(f'{name} exited unexpectedly with code '
                                 f'{member.popen.returncode}:\n{member.tail()}')

    def sample_cpu(self, name: str) -> None:
        """Record a process's CPU time and wall time so far (call before stopping it)."""
        member = self.members.get(name)
        if member is None or member.popen.poll() is not None:
            return
        try:
            proc = psutil.Process(member.popen.pid)
            times = proc.cpu_times()
            rss = proc.memory_info().rss
        except psutil.Error:
            return
        wall = time.monotonic() - member.started
        self.cpu[name] = {'cpu_s': times.user + times.system, 'wall_s': wall,
                          'cpu_pct': 100.0 * (times.user + times.system) / max(wall, 1e-9),
                          'rss_mb': rss / 2**20}

    def stop(self, name: str, timeout_s: float = 10.0) -> Optional[int]:
        """SIGINT a process, SIGKILL it after ``timeout_s``; return its exit code."""
        member = self.members.get(name)
        if member is None:
            return None
        self.sample_cpu(name)
        if member.popen.poll() is None:
            member.popen.send_signal(signal.SIGINT)
            try:
                member.popen.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                os.killpg(member.popen.pid, signal.SIGKILL)
                member.popen.wait(timeout=5)
        return member.popen.returncode

    def stop_all(self, order: List[str]) -> None:
        """Stop the named processes in order, then any others."""
        for name in order + [n for n in self.members if n not in order]:
            self.stop(name)
