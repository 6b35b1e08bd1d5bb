# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Closed-loop functional electrical stimulation of wrist flexion."""

__version__ = '0.1.0'
