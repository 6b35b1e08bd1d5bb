# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Models of the stimulated wrist: the Wiener model and the identified structures (pure)."""
