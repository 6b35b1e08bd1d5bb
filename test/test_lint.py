# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The ament linters, as a ROS package's test suite runs them."""

from pathlib import Path

from ament_flake8.main import main_with_errors as flake8_main
from ament_pep257.main import main as pep257_main
import pytest

REPO = Path(__file__).resolve().parents[1]
PATHS = [str(REPO / d) for d in ('wrist_fes', 'test', 'benchmarks', 'launch', 'setup.py')
         if (REPO / d).exists()]


@pytest.mark.linter
def test_flake8_ament_settings():
    rc, errors = flake8_main(argv=PATHS)
    assert rc == 0, f'{len(errors)} flake8 errors:\n' + '\n'.join(errors)


@pytest.mark.linter
def test_pep257_ament_convention():
    rc = pep257_main(argv=PATHS)
    assert rc == 0, 'pep257 (ament convention) found errors, see the output above'
