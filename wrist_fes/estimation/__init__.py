# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Wrist angle from the IMU: complementary filter, rest calibration, offsets (pure)."""
