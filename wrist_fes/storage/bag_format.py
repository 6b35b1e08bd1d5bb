# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The session bag's format: message type names, metadata version, the parts record.

wrist_fes reads and writes rosbag2 bags through the pure-Python ``rosbags`` library
(:mod:`wrist_fes.storage.bag_reader`, :mod:`wrist_fes.storage.bag_writer`). A *session bag* is
one rosbag2 directory whose ``metadata.yaml`` lists one MCAP file per closed part and
records the parts (:class:`PartInfo`) under ``custom_data[PARTS_KEY]``. Times are
integer nanoseconds (``t_ns``) or float seconds (``t_s``). Never imports rclpy.
"""

from dataclasses import dataclass
from pathlib import Path

from rosbags.typesys import get_typestore, Stores


FLOAT64 = 'std_msgs/msg/Float64'
BOOL = 'std_msgs/msg/Bool'
STRING = 'std_msgs/msg/String'
FLOAT64_ARRAY = 'std_msgs/msg/Float64MultiArray'
IMU = 'sensor_msgs/msg/Imu'
JOINT_STATE = 'sensor_msgs/msg/JointState'
BAG_VERSION = 8  # rosbag2 metadata v8: v9's QoS list does not parse on Humble
PARTS_KEY = 'wrist_fes.parts'  # custom_data key: JSON list of PartInfo fields
PARTIAL_DIR = '.partial'
TIME_BASES = ('receive', 'relative')
TYPESTORE = get_typestore(Stores.ROS2_HUMBLE)


@dataclass(frozen=True)
class PartInfo:
    """
    One closed file (part) of a bag: an identification trial or a recorder chunk.

    ``start_ns``/``end_ns`` are the first and last message times (ns since the
    epoch, receive time); ``excluded`` marks a part that analyses must skip
    (e.g. a trial whose angle never rose: electrode off), ``reason`` says why.
    """

    bag: Path
    file: str
    index: int
    label: str
    start_ns: int
    end_ns: int
    message_count: int
    excluded: bool = False
    reason: str = ''

    @property
    def start_s(self) -> float:
        """Return the first message time (s since the epoch)."""
        return self.start_ns * 1e-9

    @property
    def end_s(self) -> float:
        """Return the last message time (s since the epoch)."""
        return self.end_ns * 1e-9
