# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The nodes' executor choice, and the node tests again on the fallback executor.

The nodes spin on rclpy's EventsExecutor where rclpy has it and on the
SingleThreadedExecutor otherwise (Humble); the second path must keep working, so
the controller's and the bridge's process tests run again with
``WRIST_FES_EXECUTOR=single``.
"""

import os
from pathlib import Path
import subprocess
import sys

import pytest
from rclpy.executors import SingleThreadedExecutor

from wrist_fes.nodes import spinning

REPO = Path(__file__).resolve().parents[2]


def test_events_executor_is_the_default_where_rclpy_has_it(monkeypatch, rclpy_nodes):
    monkeypatch.delenv(spinning.ENV_EXECUTOR, raising=False)
    try:
        from rclpy.experimental import EventsExecutor
    except ImportError:
        assert spinning.executor_kind() == 'single'
        return
    assert spinning.executor_kind() == 'events'
    # rclpy's EventsExecutor is a factory function returning a pybind11 object
    assert callable(EventsExecutor)
    assert type(spinning.make_executor()).__name__ == 'EventsExecutor'


def test_single_is_forced_by_the_environment(monkeypatch, rclpy_nodes):
    monkeypatch.setenv(spinning.ENV_EXECUTOR, 'single')
    assert spinning.executor_kind() == 'single'
    assert isinstance(spinning.make_executor(), SingleThreadedExecutor)


def test_an_unknown_executor_is_refused_naming_the_value(monkeypatch):
    monkeypatch.setenv(spinning.ENV_EXECUTOR, 'multi')
    with pytest.raises(ValueError, match="WRIST_FES_EXECUTOR='multi' is not allowed"):
        spinning.executor_kind()


@pytest.mark.ros
def test_node_process_tests_pass_on_the_single_threaded_executor():
    env = {**os.environ, spinning.ENV_EXECUTOR: 'single'}
    result = subprocess.run(
        [sys.executable, '-m', 'pytest', '-q', '-p', 'no:cacheprovider',
         str(REPO / 'test' / 'nodes' / 'test_wiener_pid.py'),
         str(REPO / 'test' / 'nodes' / 'test_stim_bridge.py')],
        cwd=REPO, env=env, capture_output=True, text=True, timeout=900)
    assert result.returncode == 0, result.stdout[-4000:] + result.stderr[-2000:]
    assert ' passed' in result.stdout and 'failed' not in result.stdout
