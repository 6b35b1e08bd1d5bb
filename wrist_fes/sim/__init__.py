# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Simulated devices, pure and time-injected (never imported by the hardware path)."""
