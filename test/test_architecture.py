# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The layering shows in the tree: core and link never import rclpy."""

import ast
from pathlib import Path
import subprocess
import sys

import pytest

PKG = Path(__file__).resolve().parents[1] / 'wrist_fes'


def _modules(sub: str):
    return sorted(p for p in (PKG / sub).glob('*.py') if p.name != '__init__.py')


def _imports(path: Path):
    tree = ast.parse(path.read_text(encoding='utf-8'))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module


@pytest.mark.parametrize('layer', ['core', 'link', 'console'])
def test_importing_layer_does_not_import_rclpy(layer):
    names = [f'wrist_fes.{layer}.{p.stem}' for p in _modules(layer)]
    assert names, f'no modules found in wrist_fes/{layer}'
    code = ('import importlib, sys\n'
            f'for n in {names!r}: importlib.import_module(n)\n'
            "bad = sorted(m for m in sys.modules if m.split('.')[0] in "
            "('rclpy', 'rosidl_runtime_py', 'std_msgs', 'sensor_msgs'))\n"
            'print(bad)\n'
            'sys.exit(1 if bad else 0)\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, f'{layer} pulled in ROS modules: {result.stdout}{result.stderr}'


@pytest.mark.parametrize('layer,forbidden', [
    ('core', ('wrist_fes.link', 'wrist_fes.nodes', 'wrist_fes.cli', 'serial')),
    ('link', ('wrist_fes.nodes', 'wrist_fes.cli')),
    ('console', ('wrist_fes.link', 'wrist_fes.nodes', 'wrist_fes.cli', 'serial')),
])
def test_imports_point_one_way(layer, forbidden):
    offenders = [f'{p.name} imports {name}' for p in _modules(layer) for name in _imports(p)
                 if any(name == f or name.startswith(f + '.') for f in forbidden)]
    assert not offenders, offenders


def test_every_node_module_has_a_main():
    nodes = _modules('nodes')
    missing = [p.name for p in nodes if p.name not in ('conversions.py', 'spinning.py')
               and 'def main(' not in p.read_text(encoding='utf-8')]
    assert not missing, f'node modules without main(): {missing}'
