# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Shared fixtures: an isolated ROS 2 environment and processes that always end.

Every test that starts nodes uses ``ros_env`` (a fresh ROS_DOMAIN_ID and
localhost-only discovery) and ``procs`` (starts processes, waits on their
output instead of sleeping, and ends every one of them at teardown, also when
the test fails). Both come from the harness shared with the benchmarks
(``test/harness``, importable as ``harness`` through ``pythonpath`` in setup.cfg).
"""

from harness.processes import isolated_env, join_here, Procs
import pytest


def pytest_configure(config):
    """Register the markers used in this suite."""
    config.addinivalue_line('markers', 'ros: starts rclpy nodes as processes')
    config.addinivalue_line('markers', 'linter: style checks of the package')


@pytest.fixture
def ros_env(monkeypatch) -> dict[str, str]:
    """Return (and apply to this process) an environment isolated to localhost."""
    env = isolated_env()
    join_here(env, monkeypatch.setenv)
    return env


@pytest.fixture
def procs(ros_env, tmp_path):
    """Yield a :class:`harness.processes.Procs`; every process it started is ended afterwards."""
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
