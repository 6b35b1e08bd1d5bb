# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Argument types shared by the ``wrist-fes`` subcommands."""

import argparse
from collections.abc import Callable


def int_at_least(low: int) -> Callable[[str], int]:
    """Return an argparse type: an integer >= ``low``, else an error naming the value."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'{text!r} is not an integer (>= {low})') from None
        if value < low:
            raise argparse.ArgumentTypeError(f'{value} is out of range: allowed >= {low}')
        return value
    return parse
