# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Message <-> core type conversion, in one place.

Nodes call these and never build messages field by field themselves.
"""

from collections.abc import Iterable, Mapping
import json
import math

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64

from wrist_fes.estimation.imu import ImuReading

DIAG_LEVELS = {'OK': DiagnosticStatus.OK, 'WARN': DiagnosticStatus.WARN,
               'ERROR': DiagnosticStatus.ERROR, 'STALE': DiagnosticStatus.STALE}


def stamp_from_seconds(t_s: float) -> Time:
    """Return a builtin_interfaces/Time for ``t_s`` seconds (t_s >= 0)."""
    ns = int(round(t_s * 1e9))
    return Time(sec=ns // 1_000_000_000, nanosec=ns % 1_000_000_000)


def seconds_from_stamp(stamp: Time) -> float:
    """Return a stamp as float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def imu_msg_from_reading(reading: ImuReading, frame_id: str,
                         accel_variance: float, gyro_variance: float) -> Imu:
    """Build a sensor_msgs/Imu (no orientation: covariance[0] = -1) from a reading."""
    msg = Imu()
    msg.header.stamp = stamp_from_seconds(reading.t_s)
    msg.header.frame_id = frame_id
    msg.orientation_covariance[0] = -1.0
    (msg.linear_acceleration.x, msg.linear_acceleration.y,
     msg.linear_acceleration.z) = reading.accel
    (msg.angular_velocity.x, msg.angular_velocity.y, msg.angular_velocity.z) = reading.gyro
    for i in (0, 4, 8):
        msg.linear_acceleration_covariance[i] = accel_variance
        msg.angular_velocity_covariance[i] = gyro_variance
    return msg


def reading_from_imu_msg(msg: Imu) -> ImuReading:
    """Return the core reading (s, m/s^2, rad/s) of a sensor_msgs/Imu."""
    a, w = msg.linear_acceleration, msg.angular_velocity
    return ImuReading(t_s=seconds_from_stamp(msg.header.stamp),
                      accel=(a.x, a.y, a.z), gyro=(w.x, w.y, w.z))


def float64_msg(value: float) -> Float64:
    """Wrap a float in std_msgs/Float64."""
    return Float64(data=float(value))


def finite_or_none(msg: Float64):
    """Return the message's value if finite, else None."""
    value = float(msg.data)
    return value if math.isfinite(value) else None


def joint_state_msg(t_s: float, name: str, position_rad: float,
                    velocity_rad_s: float) -> JointState:
    """Build a one-joint sensor_msgs/JointState stamped at ``t_s``."""
    msg = JointState()
    msg.header.stamp = stamp_from_seconds(t_s)
    msg.name = [name]
    msg.position = [float(position_rad)]
    msg.velocity = [float(velocity_rad_s)]
    return msg


def diagnostic_array_msg(
        stamp: Time,
        statuses: Iterable[tuple[str, str, str, str, Mapping[str, object]]]) -> DiagnosticArray:
    """
    Build a DiagnosticArray.

    :param stamp: header stamp.
    :param statuses: (name, hardware_id, level 'OK'|'WARN'|'ERROR'|'STALE', message,
        key/values) per status.
    """
    msg = DiagnosticArray()
    msg.header.stamp = stamp
    for name, hardware_id, level, message, values in statuses:
        status = DiagnosticStatus(level=DIAG_LEVELS[level], name=name, message=message,
                                  hardware_id=hardware_id)
        status.values = [KeyValue(key=str(k), value=str(v)) for k, v in values.items()]
        msg.status.append(status)
    return msg


def joint_state_msg_at(stamp: Time, name: str, position_rad: float,
                       velocity_rad_s: float) -> JointState:
    """Build a one-joint sensor_msgs/JointState carrying ``stamp`` exactly (no float trip)."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.name = [name]
    msg.position = [float(position_rad)]
    msg.velocity = [float(velocity_rad_s)]
    return msg


def labelled_array_msg(labels: Iterable[str], values: Iterable[float]):
    """
    Build a std_msgs/Float64MultiArray whose layout.dim[0].label names the fields.

    :param labels: field names in order; joined with ',' into the label.
    :param values: one value per label.
    """
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    msg = Float64MultiArray()
    msg.data = [float(v) for v in values]
    msg.layout.dim = [MultiArrayDimension(label=','.join(labels), size=len(msg.data),
                                          stride=len(msg.data))]
    return msg


def labelled_values(msg) -> dict[str, float]:
    """Return a :func:`labelled_array_msg` as {field: value} (fields beyond the data dropped)."""
    labels = msg.layout.dim[0].label.split(',') if msg.layout.dim else []
    return {name: float(v) for name, v in zip(labels, msg.data)}


def profile_info_json(checked) -> str:
    """
    Return ``reference_profile/profile``: a checked profile described as JSON text.

    Keys: ``profile`` (its JSON form), ``key``, ``duration_s`` (s), ``peak_deg`` (deg,
    after clamping), ``warning`` (the clamp warning, '' if none), ``sections``.
    """
    profile = checked.profile
    return json.dumps({
        'profile': profile.to_dict(), 'key': profile.key(),
        'duration_s': checked.duration_s, 'peak_deg': checked.peak_deg,
        'warning': checked.warning, 'sections': [
            {'label': s.label, 'start_s': s.start_s, 'end_s': s.end_s,
             'repetition': s.repetition, 'task_key': s.task_key}
            for s in checked.sections]})


PREVIEW_HEADER = ('task', 'repetition', 'index', 'samples', 'period_s')


def preview_msg(lookahead, period_s: float):
    """
    Build ``wrist/reference_preview``: a Float64MultiArray of two labelled dimensions.

    ``dim[0]`` ('task,repetition,index,samples,period_s', 5 values): the task key (hex,
    as an integer: exact in a float64), the repetition (0 outside one), the sample
    within it, its length, the sample period (s); ``dim[1]`` ('preview_deg'): the
    references from now on, one per period (deg).
    """
    from std_msgs.msg import Float64MultiArray, MultiArrayDimension
    task = float(int(lookahead.task_key, 16)) if lookahead.task_key else 0.0
    head = [task, float(lookahead.repetition), float(lookahead.index),
            float(lookahead.samples), float(period_s)]
    values = [float(v) for v in lookahead.values_deg]
    msg = Float64MultiArray()
    msg.data = head + values
    msg.layout.dim = [
        MultiArrayDimension(label=','.join(PREVIEW_HEADER), size=len(head), stride=len(head)),
        MultiArrayDimension(label='preview_deg', size=len(values), stride=len(values))]
    return msg


def preview_from_msg(msg, received_s: float):
    """
    Return the :class:`~wrist_fes.control.session.Preview` of a preview message, or None.

    None for a message of another layout or with a non-finite value.
    """
    from wrist_fes.control.session import Preview
    data = list(msg.data)
    dims = list(msg.layout.dim)
    if len(dims) != 2 or dims[0].label != ','.join(PREVIEW_HEADER) or dims[0].size != 5 \
            or len(data) != 5 + dims[1].size or dims[1].size < 1:
        return None
    if not all(math.isfinite(v) for v in data):
        return None
    task, repetition, index, samples, period = data[:5]
    if not 0.0 < period <= 1.0:
        return None
    key = f'{int(task):012x}' if task > 0.0 else ''
    return Preview(tuple(data[5:]), received_s, period, key, int(repetition), int(index),
                   int(samples))


def statuses_from_diagnostic_array(msg: DiagnosticArray, received_s: float) -> list:
    """Return the console's NodeStatus of every status in a DiagnosticArray."""
    from wrist_fes.console.session import NodeStatus
    names = {v: k for k, v in DIAG_LEVELS.items()}
    return [NodeStatus(name=s.name, level=names.get(s.level, 'ERROR'), message=s.message,
                       values={kv.key: kv.value for kv in s.values},
                       received=received_s) for s in msg.status]
