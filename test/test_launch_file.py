# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Static check of the launch file (launch is not installable here)."""

import ast
import configparser
from pathlib import Path
import re

REPO = Path(__file__).resolve().parents[1]
LAUNCH = REPO / 'launch' / 'wrist_fes.launch.py'


def _package_executables():
    text = (REPO / 'setup.py').read_text()
    return set(re.findall(r"'([\w-]+) = wrist_fes\.", text))


def _node_calls(tree):
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and getattr(node.func, 'id', '') == 'Node':
            yield {k.arg: k.value for k in node.keywords}


def test_launch_names_only_package_executables():
    tree = ast.parse(LAUNCH.read_text())
    calls = list(_node_calls(tree))
    names = {ast.literal_eval(c['executable']) for c in calls}
    assert names == {'stim_bridge', 'angle_filter', 'wiener_pid', 'reference_profile',
                     'console'}
    assert names <= _package_executables()
    assert all(ast.literal_eval(c['package']) == 'wrist_fes' for c in calls)


def test_files_the_launch_file_passes_exist_and_are_installed():
    text = LAUNCH.read_text()
    for folder, name in re.findall(r"'(config|launch)',\s*'([\w.]+)'", text):
        assert (REPO / folder / name).is_file(), f'{folder}/{name} missing'
    setup = (REPO / 'setup.py').read_text()
    assert "glob('config/*.yaml')" in setup and "glob('launch/*.launch.py')" in setup


def test_the_subject_file_has_no_default():
    tree = ast.parse(LAUNCH.read_text())
    declared = {ast.literal_eval(n.args[0]): {k.arg for k in n.keywords}
                for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, 'id', '') == 'DeclareLaunchArgument'}
    assert 'subject' in declared and 'default_value' not in declared['subject']
    assert 'default_value' in declared['port']


def test_the_console_starts_only_with_its_argument():
    tree = ast.parse(LAUNCH.read_text())
    declared = {ast.literal_eval(n.args[0]): {k.arg: k.value for k in n.keywords}
                for n in ast.walk(tree) if isinstance(n, ast.Call)
                and getattr(n.func, 'id', '') == 'DeclareLaunchArgument'}
    assert ast.literal_eval(declared['console']['default_value']) == 'false'
    assert ast.literal_eval(declared['console_port']['default_value']) == '8765'
    console = [c for c in _node_calls(tree) if ast.literal_eval(c['executable']) == 'console']
    assert len(console) == 1
    condition = console[0]['condition']
    assert condition.func.id == 'IfCondition' and condition.args[0].id == 'console'
    others = [c for c in _node_calls(tree) if ast.literal_eval(c['executable']) != 'console']
    assert all('condition' not in c for c in others)


def test_launch_defaults_to_localhost_discovery():
    text = LAUNCH.read_text()
    assert "SetEnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST')" in text
    assert "SetEnvironmentVariable('ROS_LOCALHOST_ONLY', '1')" in text


def test_setup_cfg_installs_scripts_where_ros2_run_looks():
    cfg = configparser.ConfigParser()
    cfg.read(REPO / 'setup.cfg')
    assert cfg['install']['install_scripts'] == '$base/lib/wrist_fes'
    assert cfg['develop']['script_dir'] == '$base/lib/wrist_fes'


def test_package_xml_declares_every_package_the_launch_file_imports():
    import xml.etree.ElementTree as ElementTree
    tree = ast.parse(LAUNCH.read_text())
    imported = {node.module.split('.')[0] for node in ast.walk(tree)
                if isinstance(node, ast.ImportFrom) and node.module}
    imported |= {alias.name.split('.')[0] for node in ast.walk(tree)
                 if isinstance(node, ast.Import) for alias in node.names}
    manifest = ElementTree.parse(REPO / 'package.xml').getroot()
    exec_depends = {e.text for e in manifest.iter('exec_depend')}
    assert imported == {'launch', 'launch_ros'}
    assert imported <= exec_depends, f'missing exec_depend: {sorted(imported - exec_depends)}'
    assert 'ros2launch' in exec_depends  # the `ros2 launch` verb itself
