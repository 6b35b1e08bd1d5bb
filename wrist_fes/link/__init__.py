# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Serial link to the stimulator and the virtual device (no rclpy)."""
