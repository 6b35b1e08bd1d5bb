# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Bridge, angle filter, controller and reference_profile for one subject, on a real ROS 2 install.

ros2 launch wrist_fes wrist_fes.launch.py subject:=/path/S1.yaml port:=/dev/ttyACM0
``subject`` is required: the subject file identified for this person.
``reference_profile`` starts idle beside them (it publishes ``wrist/reference`` only
while it plays a profile: loaded and started from the console page, or with
``ros2 param set`` and its services).
``console:=true`` also starts the operator console (``console_port``, default 8765);
its log line ``console: open http://127.0.0.1:PORT/?token=...`` is the URL to open.
Discovery is localhost-only unless you change it (see docs/safety.md).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, SetEnvironmentVariable
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    """Declare the four nodes (and optionally the console) with one subject YAML."""
    subject = LaunchConfiguration('subject')
    port = LaunchConfiguration('port')
    console = LaunchConfiguration('console')
    console_port = LaunchConfiguration('console_port')
    return LaunchDescription([
        # No default: the file must be the one identified for this person (the shipped
        # config/paper_S*.yaml hold the paper's models with untuned placeholder gains).
        DeclareLaunchArgument('subject',
                              description='subject YAML (ROS parameter format), required'),
        DeclareLaunchArgument('port', default_value='/tmp/wrist_fes/ttyVFES0',
                              description='stimulator serial port or virtual device link'),
        DeclareLaunchArgument('console', default_value='false',
                              description='true: also start the operator console (web page)'),
        DeclareLaunchArgument('console_port', default_value='8765',
                              description='TCP port of the console on 127.0.0.1'),
        SetEnvironmentVariable('ROS_AUTOMATIC_DISCOVERY_RANGE', 'LOCALHOST'),
        SetEnvironmentVariable('ROS_LOCALHOST_ONLY', '1'),
        Node(package='wrist_fes', executable='stim_bridge', name='stim_bridge',
             parameters=[subject, {'port': port}], output='screen'),
        Node(package='wrist_fes', executable='angle_filter', name='angle_filter',
             parameters=[subject], output='screen'),
        Node(package='wrist_fes', executable='wiener_pid', name='wiener_pid',
             parameters=[subject], output='screen'),
        Node(package='wrist_fes', executable='reference_profile', name='reference_profile',
             parameters=[subject], output='screen'),
        Node(package='wrist_fes', executable='console', name='console',
             parameters=[subject, {'port': console_port}], output='screen',
             condition=IfCondition(console)),
    ])
