# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Start, watch and stop the graph's processes (one OS process per node).

Each process gets the same isolated ROS environment and a log file of its own
(a restarted name gets a new file, so waiting on its output sees only the new
process); the graph can wait on a log line, notice a process that died, measure
each process's CPU, and stop everything in a safe order (the controller before
the bridge, the bridge before the device) or end everything at once. The demo
runs on it, and so do the tests' and benchmarks' harness (``test/harness``).
"""

from collections.abc import Mapping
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

import psutil

from wrist_fes.errors import WristFesError


class GraphError(WristFesError):
    """A process of the graph failed; the message names it and the cause."""


def fresh_domain_id() -> int:
    """Return a ROS_DOMAIN_ID (1-200) drawn from the OS's entropy, unlikely to be in use."""
    return random.SystemRandom().randint(1, 200)


def isolated_ros_env(domain_id: int | None = None) -> dict[str, str]:
    """
    Return an environment with its own ROS_DOMAIN_ID and localhost-only discovery.

    With ``domain_id`` the graph is fully isolated: that domain and localhost
    discovery replace whatever this process's environment says, and static peers
    are dropped. Without it (the demo) a ROS_DOMAIN_ID and discovery settings
    already set are kept, so that a user's shell can watch the graph, and a random
    domain (1-200) is drawn otherwise.
    """
    env = dict(os.environ)
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        env['ROS_LOCALHOST_ONLY'] = '1'
        env.pop('ROS_STATIC_PEERS', None)
    env.setdefault('ROS_DOMAIN_ID', str(fresh_domain_id()))
    env.setdefault('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')
    env.setdefault('ROS_LOCALHOST_ONLY', '1')
    env['PYTHONUNBUFFERED'] = '1'
    env['RCUTILS_LOGGING_BUFFERED_STREAM'] = '0'
    return env


PACKAGE = 'wrist_fes'
AMENT_MARKER = Path('share') / 'ament_index' / 'resource_index' / 'packages' / PACKAGE


def executable_dirs() -> list[Path]:
    """
    Return the folders that may hold the package's executables, in the order searched.

    The folder of the running command (``lib/wrist_fes`` when started by ``ros2 run``
    or from a colcon install), the interpreter's ``bin/`` (a pip or venv install), then
    ``<prefix>/lib/wrist_fes`` of every prefix on ``AMENT_PREFIX_PATH`` whose ament
    index lists the package (a sourced ROS workspace).
    """
    dirs = []
    if sys.argv and sys.argv[0]:
        dirs.append(Path(sys.argv[0]).resolve().parent)
    dirs.append(Path(sys.executable).parent)
    for prefix in os.environ.get('AMENT_PREFIX_PATH', '').split(os.pathsep):
        if prefix and (Path(prefix) / AMENT_MARKER).is_file():
            dirs.append(Path(prefix) / 'lib' / PACKAGE)
    return list(dict.fromkeys(dirs))


def executable(name: str) -> str:
    """
    Return the path of one of the package's executables (see :func:`executable_dirs`).

    :raises GraphError: naming the folders searched, if none holds it and PATH neither.
    """
    dirs = executable_dirs()
    for folder in dirs:
        candidate = folder / name
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return str(candidate)
    found = shutil.which(name)
    if found is None:
        raise GraphError(f'executable {name!r} not found in {", ".join(map(str, dirs))} or on '
                         'PATH: install the package (pip install, or colcon build and source '
                         'install/setup.bash)')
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

    def wait_for(self, pattern: str, timeout: float = 20.0) -> re.Match:
        """
        Wait until the output matches ``pattern`` (polls the log every 20 ms).

        A process that printed the line and then exited still matches.

        :raises GraphError: if the process exits first or ``timeout`` (s) passes.
        """
        regex = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while True:
            exited = self.popen.poll() is not None
            match = regex.search(self.output())
            if match:
                return match
            if exited:
                raise GraphError(f'{self.name} exited with code {self.popen.returncode} '
                                 f'before printing {pattern!r}:\n{self.tail()}')
            if time.monotonic() > deadline:
                raise GraphError(f'{self.name} did not print {pattern!r} within '
                                 f'{timeout:g} s:\n{self.tail()}')
            time.sleep(0.02)

    def wait_exit(self, timeout: float = 20.0) -> int:
        """Wait for the process to exit; return its code."""
        return self.popen.wait(timeout=timeout)

    def interrupt(self) -> None:
        """Send SIGINT (Ctrl-C) if it still runs."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGINT)

    def kill9(self) -> None:
        """Send SIGKILL if it still runs and reap it."""
        if self.popen.poll() is None:
            self.popen.send_signal(signal.SIGKILL)
            self.popen.wait(timeout=10)


class Graph:
    """The processes of one run."""

    def __init__(self, env: dict[str, str], logdir: Path, cwd: Path | None = None) -> None:
        self.env = env
        self.logdir = logdir
        self.cwd = cwd
        self.members: dict[str, Member] = {}
        self.started: list[Member] = []
        self.cpu: dict[str, dict[str, float]] = {}
        logdir.mkdir(parents=True, exist_ok=True)

    def start(self, name: str, argv: list[str],
              env: Mapping[str, str] | None = None) -> Member:
        """
        Start a process (``argv[0]`` looked up by :func:`executable`) named ``name``.

        Its output goes to ``<logdir>/<name>.log``; a second start of the same name
        (a restart) to ``<name>-2.log`` and so on. ``env`` adds to the graph's
        environment for this process only. ``members[name]`` is the newest process
        of that name; ``started`` holds every process in start order.
        """
        count = sum(1 for m in self.started if m.name == name)
        log = self.logdir / (f'{name}.log' if count == 0 else f'{name}-{count + 1}.log')
        with open(log, 'wb') as handle:
            popen = subprocess.Popen([executable(argv[0]), *argv[1:]], stdout=handle,
                                     stderr=subprocess.STDOUT, env={**self.env, **(env or {})},
                                     cwd=None if self.cwd is None else str(self.cwd),
                                     start_new_session=True)
        member = Member(name, popen, log, time.monotonic())
        self.members[name] = member
        self.started.append(member)
        return member

    def wait_for(self, name: str, pattern: str, timeout_s: float) -> re.Match:
        """
        Wait for a line matching ``pattern`` in a process's output.

        :raises GraphError: if it exits first or the timeout passes.
        """
        return self.members[name].wait_for(pattern, timeout_s)

    def check_alive(self, names: list[str] | None = None) -> None:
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

    def stop(self, name: str, timeout_s: float = 10.0) -> int | None:
        """SIGINT a process, SIGKILL it after ``timeout_s``; return its exit code."""
        member = self.members.get(name)
        if member is None:
            return None
        self.sample_cpu(name)
        if member.popen.poll() is None:
            _end(member, timeout_s)
        return member.popen.returncode

    def stop_all(self, order: list[str]) -> None:
        """Stop the named processes in order, then any others (older ones of a name too)."""
        for name in order + [n for n in self.members if n not in order]:
            self.stop(name)
        for member in self.started:
            if member.popen.poll() is None:
                _end(member, timeout_s=10.0)

    def end_all(self, grace_s: float = 5.0) -> None:
        """SIGINT every process at once (newest first), SIGKILL what is left after ``grace_s``."""
        for member in reversed(self.started):
            member.interrupt()
        deadline = time.monotonic() + grace_s
        for member in self.started:
            try:
                member.popen.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                _kill_group(member)


def _end(member: Member, timeout_s: float) -> None:
    """SIGINT one process, SIGKILL its process group after ``timeout_s``."""
    member.interrupt()
    try:
        member.popen.wait(timeout=timeout_s)
    except subprocess.TimeoutExpired:
        _kill_group(member)


def _kill_group(member: Member) -> None:
    """SIGKILL a process's group (its session: it was started in a new one) and reap it."""
    try:
        os.killpg(member.popen.pid, signal.SIGKILL)
    except ProcessLookupError:
        pass
    member.popen.wait(timeout=5)
