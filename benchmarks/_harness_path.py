# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Put ``test/`` on ``sys.path``, so that a benchmark imports the shared harness as ``harness``.

The harness (``test/harness``) is test code and is not installed; the tests find it
through ``pythonpath = test`` in setup.cfg, a benchmark script by importing this
module first (``import _harness_path  # noqa: F401``).
"""

from pathlib import Path
import sys

TEST_DIR = str(Path(__file__).resolve().parents[1] / 'test')
if TEST_DIR not in sys.path:
    sys.path.insert(0, TEST_DIR)
