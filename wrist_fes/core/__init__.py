# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Pure algorithm and protocol modules.

Nothing below this package imports rclpy or opens a device: the modules are
usable offline, from a notebook and in benchmarks faster than real time.
"""
