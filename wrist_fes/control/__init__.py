# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Closed-loop control of the wrist angle: PID, Wiener-inverse PID, tuning, step metrics (pure)."""
