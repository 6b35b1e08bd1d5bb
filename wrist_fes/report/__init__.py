# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Reports: figures (matplotlib) and the paper's published tables (never on the hardware path)."""
