# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Estimating the wrist angle from an IMU (pure)."""
