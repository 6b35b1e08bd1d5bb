# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The layering shows in the tree, and every layer's imports point one way.

pure packages (no rclpy, no device) -> link (serial) -> nodes -> cli. The operator
console's package (``console``: page server on the standard library, no rclpy, no
device) sits beside link: only ``nodes/console.py`` wires it to ROS. The real
hardware path (protocol, link, nodes) never imports the simulation (``sim``) or
the plotting (``report``, matplotlib), not even indirectly.
"""

import ast
from pathlib import Path
import subprocess
import sys

import pytest

PKG = Path(__file__).resolve().parents[1] / 'wrist_fes'
PURE = ('errors', 'gc_pauses', 'hardware', 'numeric', 'paper', 'param_spec', 'scheduling',
        'validate',
        'protocol', 'estimation', 'model', 'identification', 'control', 'storage', 'sim',
        'report')
# what each layer may not import (module prefixes, checked on every module's own imports)
ROS = ('rclpy', 'rosidl_runtime_py', 'std_msgs', 'sensor_msgs', 'std_srvs',
       'diagnostic_msgs', 'rcl_interfaces')
UPPER = ('wrist_fes.link', 'wrist_fes.nodes', 'wrist_fes.cli')
OFF_HARDWARE = ('wrist_fes.sim', 'wrist_fes.report', 'matplotlib')
RULES = {
    **{name: ROS + UPPER + ('serial',) + (() if name in ('sim', 'report') else OFF_HARDWARE)
       for name in PURE},
    'sim': ROS + UPPER + ('serial', 'wrist_fes.report', 'matplotlib'),
    'report': ROS + UPPER + ('serial',),
    'link': ROS + ('wrist_fes.nodes', 'wrist_fes.cli') + OFF_HARDWARE,
    'console': ROS + UPPER + ('serial',) + OFF_HARDWARE,
    'nodes': ('wrist_fes.cli',) + OFF_HARDWARE,
    'cli': (),
}


def _layer_modules(layer: str) -> list[Path]:
    target = PKG / layer
    if target.is_dir():
        return sorted(target.rglob('*.py'))
    return [target.with_suffix('.py')] if target.with_suffix('.py').exists() else []


def _module_name(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix('')
    parts = list(rel.parts)
    if parts[-1] == '__init__':
        parts.pop()
    return '.'.join(parts)


def _imports(path: Path):
    tree = ast.parse(path.read_text(encoding='utf-8'))
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            yield from (alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom) and node.module:
            yield node.module
            yield from (f'{node.module}.{alias.name}' for alias in node.names)


def test_every_module_belongs_to_a_layer():
    layered = {p for layer in RULES for p in _layer_modules(layer)}
    stray = sorted(str(p.relative_to(PKG)) for p in PKG.rglob('*.py')
                   if p not in layered and p != PKG / '__init__.py')
    assert not stray, f'modules outside every layer (add them to RULES): {stray}'


@pytest.mark.parametrize('layer', sorted(RULES))
def test_imports_point_one_way(layer):
    forbidden = RULES[layer]
    offenders = [f'{p.relative_to(PKG)} imports {name}' for p in _layer_modules(layer)
                 for name in _imports(p)
                 if any(name == f or name.startswith(f + '.') for f in forbidden)]
    assert not offenders, offenders


def _loaded_after_import(names: list[str]) -> list[str]:
    code = ('import importlib, json, sys\n'
            f'for n in {names!r}: importlib.import_module(n)\n'
            'print(json.dumps(sorted(sys.modules)))\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=120)
    assert result.returncode == 0, result.stderr
    import json
    return json.loads(result.stdout.strip().splitlines()[-1])


@pytest.mark.parametrize('layer', [name for name in PURE if (PKG / name).is_dir()]
                         + ['link', 'console'])
def test_importing_a_pure_layer_does_not_import_ros(layer):
    names = [_module_name(p) for p in _layer_modules(layer)]
    assert names, f'no modules found in wrist_fes/{layer}'
    loaded = _loaded_after_import(names)
    bad = [m for m in loaded if m.split('.')[0] in ROS]
    assert not bad, f'{layer} pulled in ROS modules: {bad}'


def test_hardware_path_never_loads_simulation_or_plotting():
    """Importing every node (and so the protocol and link below them) loads no sim, no plot."""
    names = [_module_name(p) for p in _layer_modules('nodes')]
    loaded = _loaded_after_import(names)
    bad = [m for m in loaded if any(m == f or m.startswith(f + '.') for f in OFF_HARDWARE)]
    assert not bad, f'the hardware path loaded: {bad}'


def test_every_node_module_has_a_main():
    helpers = ('conversions.py', 'spinning.py', 'operator.py', 'params.py', 'topics.py',
               'runtime.py', '__init__.py')
    missing = [p.name for p in _layer_modules('nodes') if p.name not in helpers
               and 'def main(' not in p.read_text(encoding='utf-8')]
    assert not missing, f'node modules without main(): {missing}'
