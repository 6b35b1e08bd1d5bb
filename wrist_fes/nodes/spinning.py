# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Spin a node until shutdown, on the cheapest executor this rclpy has.

The executor is rclpy's EventsExecutor where it exists (``rclpy.experimental``:
Jazzy from rclpy 7.1.4, Kilted), else the SingleThreadedExecutor that every
distribution has (Humble). The EventsExecutor dispatches each message from the
middleware's event instead of rebuilding a wait set over every entity: in the
closed-loop graph each node costs 0.30-0.45 of the CPU it costs on the classic
executor (benchmarks/bench_graph.py measures both side by side).
``WRIST_FES_EXECUTOR=single`` forces the classic executor; the test suite runs the
nodes with both.

The loop returns to Python every 0.1 s at most, so Python signal handlers (Ctrl-C,
SIGTERM) run promptly on either executor.
"""

from collections.abc import Callable
import os
from typing import Any

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

ENV_EXECUTOR = 'WRIST_FES_EXECUTOR'
EXECUTORS = ('events', 'single')
SPIN_SLICE_S = 0.1


def executor_kind() -> str:
    """
    Return the executor the nodes use: 'events' if rclpy has it, else 'single'.

    :raises ValueError: if ``WRIST_FES_EXECUTOR`` names neither.
    """
    wanted = os.environ.get(ENV_EXECUTOR, 'events') or 'events'
    if wanted not in EXECUTORS:
        raise ValueError(f'{ENV_EXECUTOR}={wanted!r} is not allowed: one of '
                         + ', '.join(EXECUTORS))
    if wanted == 'events':
        try:
            from rclpy.experimental import EventsExecutor  # noqa: F401 - Jazzy 7.1.4+, Kilted
        except ImportError:
            return 'single'
    return wanted


def make_executor() -> Any:
    """
    Return a new executor of :func:`executor_kind`.

    Both kinds have ``add_node`` and ``spin_once``; rclpy's EventsExecutor is a
    pybind11 object, not a subclass of ``rclpy.executors.Executor``.
    """
    if executor_kind() == 'events':
        from rclpy.experimental import EventsExecutor
        return EventsExecutor()
    return SingleThreadedExecutor()


def spin_until_shutdown(node: Node, stop: Callable[[], bool] = lambda: False) -> None:
    """
    Spin ``node`` until its context shuts down or ``stop()`` is true.

    rclpy's signal handler may shut the context down while the executor is waiting;
    that can raise an RCLError ("context is not valid"). When the context is no
    longer ok, that is the requested shutdown, not a failure; any other error is
    raised.
    """
    executor = make_executor()
    executor.add_node(node)
    try:
        while rclpy.ok(context=node.context) and not stop():
            executor.spin_once(timeout_sec=SPIN_SLICE_S)
    except Exception:  # noqa: B902 - re-raised unless the context is already shut down
        if rclpy.ok(context=node.context):
            raise
