# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Files: rosbag2 bags (read, write, messages), the subject YAML, file-system helpers (pure)."""
