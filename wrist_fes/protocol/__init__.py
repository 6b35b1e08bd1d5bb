# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Wire protocols of the stimulators: frames, codecs and the pulse-width command guard (pure)."""
