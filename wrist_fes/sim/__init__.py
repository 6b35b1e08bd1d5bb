# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The virtual device: simulated firmware, wrist and IMU (never on the hardware path)."""
