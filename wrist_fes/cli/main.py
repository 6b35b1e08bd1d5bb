# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The ``wrist-fes`` command: one entry point, one module per subcommand.

Each subcommand module defines ``add_arguments(parser)`` and ``run(args) -> int``.
Modules are imported only when their subcommand runs, so ``wrist-fes fit``
never pays for rclpy.
"""

import argparse
from collections.abc import Sequence
import importlib
import sys

from wrist_fes.errors import WristFesError

SUBCOMMANDS = {
    'demo': ('wrist_fes.cli.demo', 'run the whole graph: identify, tune, track, report'),
    'virtual-device': ('wrist_fes.cli.virtual_device', 'simulated stimulator + wrist on a pty'),
    'fit': ('wrist_fes.cli.fit', 'fit the Wiener model to identification bags'),
    'tune': ('wrist_fes.cli.tune', 'tune the PID gains on a subject YAML, in place'),
    'check': ('wrist_fes.cli.check', 'the tuning check on the person: verify the gains'),
    'metrics': ('wrist_fes.cli.metrics', 'tracking metrics per trial from a bag'),
}


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``wrist-fes``; return the process exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if argv and argv[0] in SUBCOMMANDS:
        module = importlib.import_module(SUBCOMMANDS[argv[0]][0])
        parser = argparse.ArgumentParser(prog=f'wrist-fes {argv[0]}',
                                         description=SUBCOMMANDS[argv[0]][1])
        module.add_arguments(parser)
        args = parser.parse_args(argv[1:])
        try:
            return int(module.run(args) or 0)
        except WristFesError as err:
            print(f'wrist-fes {argv[0]}: error: {err}', file=sys.stderr)
            return 2
    parser = argparse.ArgumentParser(prog='wrist-fes')
    parser.add_argument('command', choices=sorted(SUBCOMMANDS))
    lines = [f'  {name:16s} {text}' for name, (_, text) in SUBCOMMANDS.items()]
    parser.epilog = 'subcommands:\n' + '\n'.join(lines)
    parser.formatter_class = argparse.RawDescriptionHelpFormatter
    parser.parse_args(argv or ['--help'])
    return 2


if __name__ == '__main__':
    sys.exit(main())
