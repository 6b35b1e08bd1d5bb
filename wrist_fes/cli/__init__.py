# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The ``wrist-fes`` command and its subcommands."""
