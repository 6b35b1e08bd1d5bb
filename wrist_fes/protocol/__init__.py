# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Wire protocols spoken with stimulators, pure codecs (no serial port, no rclpy)."""
