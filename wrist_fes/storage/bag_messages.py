# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Message objects of the graph's types built in the ``rosbags`` typestore, and their CDR bytes.

Used to write bags without ROS (tests, the offline tools); times are integer ns.
"""

from collections.abc import Sequence
from typing import Any

import numpy as np

from wrist_fes.storage.bag_format import BOOL, FLOAT64, FLOAT64_ARRAY, IMU, STRING, TYPESTORE


def _time(t_ns: int) -> Any:
    """Return a builtin_interfaces/Time for ``t_ns`` (ns >= 0)."""
    cls = TYPESTORE.types['builtin_interfaces/msg/Time']
    return cls(sec=int(t_ns) // 1_000_000_000, nanosec=int(t_ns) % 1_000_000_000)


def float64(value: float) -> Any:
    """Return a typestore std_msgs/Float64 holding ``value``."""
    return TYPESTORE.types[FLOAT64](data=float(value))


def bool_msg(value: bool) -> Any:
    """Return a typestore std_msgs/Bool holding ``value``."""
    return TYPESTORE.types[BOOL](data=bool(value))


def string(text: str) -> Any:
    """Return a typestore std_msgs/String holding ``text``."""
    return TYPESTORE.types[STRING](data=str(text))


def labelled_array(labels: Sequence[str], values: Sequence[float]) -> Any:
    """Return a typestore std_msgs/Float64MultiArray whose dim[0].label names the values."""
    types = TYPESTORE.types
    dim_type = types['std_msgs/msg/MultiArrayDimension']
    dim = dim_type(label=','.join(labels), size=len(values), stride=len(values))
    layout = types['std_msgs/msg/MultiArrayLayout'](dim=[dim], data_offset=0)
    return types[FLOAT64_ARRAY](layout=layout, data=np.asarray(values, dtype=np.float64))


def imu(stamp_ns: int, accel: Sequence[float], gyro: Sequence[float],
        frame_id: str = 'imu') -> Any:
    """
    Return a typestore sensor_msgs/Imu without orientation (covariance[0] = -1).

    :param stamp_ns: header stamp (ns since the epoch).
    :param accel: linear acceleration x, y, z (m/s^2).
    :param gyro: angular velocity x, y, z (rad/s).
    """
    types = TYPESTORE.types
    vec = types['geometry_msgs/msg/Vector3']
    header = types['std_msgs/msg/Header'](stamp=_time(stamp_ns), frame_id=frame_id)
    orientation_cov = np.zeros(9)
    orientation_cov[0] = -1.0
    return types[IMU](header=header,
                      orientation=types['geometry_msgs/msg/Quaternion'](x=0.0, y=0.0, z=0.0,
                                                                        w=1.0),
                      orientation_covariance=orientation_cov,
                      angular_velocity=vec(x=float(gyro[0]), y=float(gyro[1]),
                                           z=float(gyro[2])),
                      angular_velocity_covariance=np.zeros(9),
                      linear_acceleration=vec(x=float(accel[0]), y=float(accel[1]),
                                              z=float(accel[2])),
                      linear_acceleration_covariance=np.zeros(9))


def serialize(message: Any) -> bytes:
    """Return the CDR bytes of a typestore message (what rosbag2 stores)."""
    return bytes(TYPESTORE.serialize_cdr(message, message.__msgtype__))
