# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Spin a node until shutdown, treating a Ctrl-C that lands mid-iteration as shutdown."""

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node


def spin_until_shutdown(node: Node) -> None:
    """
    Spin ``node`` until the context shuts down.

    rclpy's signal handler may shut the context down while the executor is building
    its wait set; that raises an RCLError ("context is not valid") out of spin().
    When the context is no longer ok, that is the requested shutdown, not a failure;
    any other error is raised.
    """
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    try:
        executor.spin()
    except Exception:  # noqa: B902 - re-raised unless the context is already shut down
        if rclpy.ok(context=node.context):
            raise
