# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Thin rclpy nodes that wire the core to topics, parameters and timers."""
