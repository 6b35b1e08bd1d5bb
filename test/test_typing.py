# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The package type-checks: mypy with the settings of mypy.ini finds nothing."""

from pathlib import Path
import subprocess
import sys

import pytest

REPO = Path(__file__).resolve().parents[1]


@pytest.mark.linter
def test_mypy_finds_no_type_errors_in_the_package():
    result = subprocess.run([sys.executable, '-m', 'mypy', '--config-file',
                             str(REPO / 'mypy.ini')], capture_output=True, text=True,
                            cwd=str(REPO), timeout=900)
    assert result.returncode == 0, f'mypy found errors:\n{result.stdout}{result.stderr}'
    assert 'Success' in result.stdout
