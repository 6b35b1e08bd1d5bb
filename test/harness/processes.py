# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Processes of one test or benchmark run, each graph on a ROS domain of its own.

Every graph gets a fresh ROS_DOMAIN_ID and localhost-only discovery
(:func:`wrist_fes.cli.graph.isolated_ros_env`), passed to every process it starts
and joined by this process (its operator node) through :func:`join_here`. The
processes are :class:`wrist_fes.cli.graph.Graph` members: each has its own log file,
waits poll that log (no fixed sleeps), and every process is ended at the end.
"""

from collections.abc import Callable
import os
from pathlib import Path

from wrist_fes.cli.graph import fresh_domain_id, Graph, isolated_ros_env

# What this process's rclpy reads to join the graph's domain.
JOIN_KEYS = ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOCALHOST_ONLY')


def isolated_env() -> dict[str, str]:
    """Return an environment on a fresh domain (1-200) with localhost-only discovery."""
    return isolated_ros_env(fresh_domain_id())


def join_here(env: dict[str, str],
              setenv: Callable[[str, str], None] = os.environ.__setitem__) -> None:
    """Put this process on ``env``'s domain (``setenv``: e.g. pytest's monkeypatch.setenv)."""
    for key in JOIN_KEYS:
        setenv(key, env[key])


def isolated_graph(logdir: Path, cwd: Path | None = None) -> Graph:
    """Return an empty graph on a fresh domain that this process has joined."""
    env = isolated_env()
    join_here(env)
    return Graph(env, logdir, cwd=cwd)


class Procs(Graph):
    """
    The processes of one test: started in its tmp folder, every one ended at teardown.

    ``start(name, argv, env=None)`` returns a :class:`wrist_fes.cli.graph.Member`
    (``wait_for``, ``wait_exit``, ``output``, ``interrupt``, ``kill9``); a name may
    be started again (a restart), with a log of its own.
    """

    def __init__(self, env: dict[str, str], tmp_path: Path) -> None:
        super().__init__(env, tmp_path, cwd=tmp_path)

    def close(self) -> None:
        """SIGINT everything at once, then SIGKILL what is left after 5 s."""
        self.end_all(grace_s=5.0)
