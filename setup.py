# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Build script of the wrist_fes ament_python package."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'wrist_fes'

NODES = [
    'stim_bridge = wrist_fes.nodes.stim_bridge:main',
    'angle_filter = wrist_fes.nodes.angle_filter:main',
    'identification = wrist_fes.nodes.identification:main',
    'wiener_pid = wrist_fes.nodes.wiener_pid:main',
    'recorder = wrist_fes.nodes.recorder:main',
    'reference_profile = wrist_fes.nodes.reference_profile:main',
    'console = wrist_fes.nodes.console:main',
]
COMMANDS = [
    'wrist-fes = wrist_fes.cli.main:main',
    'virtual_device = wrist_fes.cli.virtual_device:main',
]

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(exclude=['test', 'benchmarks']),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml']),
        ('share/' + package_name + '/config', glob('config/*.yaml')),
        ('share/' + package_name + '/launch', glob('launch/*.launch.py')),
    ],
    # The ROS 2 wheels are deliberately not listed (see requirements-ros.txt).
    install_requires=[
        'setuptools', 'numpy', 'scipy', 'pyserial', 'cobs', 'rosbags', 'matplotlib',
        'ruamel.yaml', 'PyYAML', 'psutil',
    ],
    # The NARX baseline of the identification; without it only the Wiener structures fit.
    # The P24 backend (device:=p24) drives its stimulator through science-mode-4, which
    # needs Python 3.11+ (Humble runs 3.10): without it the other backends work as before.
    extras_require={'narx': ['sysidentpy'], 'p24': ['science-mode-4>=0.0.23']},
    # py.typed; the operator console's page: plain HTML/JS/CSS, no build step, no CDN.
    package_data={'wrist_fes': ['py.typed'], 'wrist_fes.console': ['static/*']},
    zip_safe=True,
    maintainer='wrist_fes maintainers',
    maintainer_email='wrist_fes@example.org',
    description='Closed-loop FES of wrist flexion with a Wiener-inverse PID.',
    license='Apache-2.0',
    tests_require=['pytest'],
    python_requires='>=3.10',
    entry_points={'console_scripts': NODES + COMMANDS},
)
