# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Shared argument types of the wrist-fes subcommands."""

import argparse

import pytest

from wrist_fes.cli.arguments import int_at_least


def test_int_at_least_accepts_and_refuses_naming_the_value():
    parse = int_at_least(10)
    assert parse('12') == 12
    with pytest.raises(argparse.ArgumentTypeError, match='9 is out of range: allowed >= 10'):
        parse('9')
    with pytest.raises(argparse.ArgumentTypeError, match="'x' is not an integer"):
        parse('x')
