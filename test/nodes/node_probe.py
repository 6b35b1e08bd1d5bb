# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
A small node run through :func:`wrist_fes.nodes.runtime.run_node`, for process tests.

``python node_probe.py MODE --ros-args ...``; MODE is

* ``subject``: declares every subject-file key (:data:`wrist_fes.storage.subject.SCHEMA`)
  with :func:`wrist_fes.nodes.params.declare` and installs :func:`on_set`, as a node
  that takes a subject file does;
* ``slow-exit``: its safe exit takes 0.5 s and logs whether the context was still
  valid at its start and its end;
* ``bad-start``: its constructor raises ConfigError.
"""

import sys
import time

import rclpy
from rclpy.node import Node

from wrist_fes.errors import ConfigError
from wrist_fes.nodes.params import declare, on_set
from wrist_fes.nodes.runtime import run_node
from wrist_fes.storage.subject import SCHEMA


class Probe(Node):
    """The probe node."""

    def __init__(self, mode: str) -> None:
        super().__init__('probe')
        self.mode = mode
        if mode == 'bad-start':
            raise ConfigError('probe: parameter x=7 is out of range: allowed 0 to 1')
        if mode == 'subject':
            self.params = declare(self, SCHEMA)
            on_set(self, self.params)
        self.get_logger().info(f'probe ready ({mode})')

    def safe_exit(self) -> None:
        """Log the context's state around a slow exit."""
        logger = self.get_logger()
        logger.info(f'safe exit start: context ok {rclpy.ok(context=self.context)}')
        if self.mode == 'slow-exit':
            time.sleep(0.5)
        logger.info(f'safe exit end: context ok {rclpy.ok(context=self.context)}')


def main() -> int:
    """Run the probe in the mode given as the first argument."""
    mode = sys.argv[1]
    return run_node(lambda: Probe(mode), 'probe', sys.argv[1:], safe_exit=Probe.safe_exit)


if __name__ == '__main__':
    sys.exit(main())
