# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Identification of a person's wrist from ramp trials: trials, fit, scoring, export (pure)."""
