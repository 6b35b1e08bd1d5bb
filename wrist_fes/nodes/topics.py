# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The graph's topics and services, in one table: name, message type, QoS, unit.

Every node creates its publishers and subscriptions through :func:`publisher` and
:func:`subscription`, so a topic's name, type and QoS are written here only;
``docs/architecture.md`` shows the same table (``test/test_topics.py`` checks that
they agree).

QoS: every publisher is reliable, keep-last 10, volatile: a stale command is never
replayed to a late joiner. Subscribers to sensor streams (``SENSOR``) use the
sensor-data profile (best effort, keep-last 5), which matches a reliable publisher
and never queues old samples; subscribers to commands and states (``RELIABLE``) are
reliable, keep-last 10.
"""

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.publisher import Publisher
from rclpy.qos import qos_profile_sensor_data, QoSProfile
from rclpy.subscription import Subscription
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Bool, Float64, Float64MultiArray, String
from std_srvs.srv import SetBool, Trigger

SENSOR = 'sensor'
RELIABLE = 'reliable'
QOS_KINDS = (SENSOR, RELIABLE)
DEPTH = 10


def _interface_name(cls: type, kind: str) -> str:
    """Return 'pkg/<kind>/Name' for a generated rclpy message or service class."""
    return f'{cls.__module__.split(".")[0]}/{kind}/{cls.__name__}'


@dataclass(frozen=True)
class Topic:
    """One topic of the graph: name, message class, subscriber QoS kind, unit, data flow."""

    name: str
    msg_type: type
    qos: str
    unit: str
    flow: str

    def __post_init__(self) -> None:
        """Check the QoS kind (a programming error raises at import)."""
        if self.qos not in QOS_KINDS:
            raise ValueError(f'topic {self.name}: qos {self.qos!r} is not one of {QOS_KINDS}')

    @property
    def type_name(self) -> str:
        """Return the interface name as rosbag2 and ``ros2 topic`` spell it: pkg/msg/Type."""
        return _interface_name(self.msg_type, 'msg')

    @property
    def sensor(self) -> bool:
        """Return True for a sensor stream (best-effort subscriptions)."""
        return self.qos == SENSOR

    def subscriber_qos(self, depth: int = DEPTH, qos: str | None = None) -> QoSProfile:
        """
        Return the QoS profile a subscriber of this topic uses.

        :param depth: queue depth of a reliable subscription.
        :param qos: a subscriber that must not miss one message of a sensor stream asks
            for RELIABLE here (the publisher is reliable anyway).
        """
        kind = qos or self.qos
        return qos_profile_sensor_data if kind == SENSOR else QoSProfile(depth=depth)

    @staticmethod
    def publisher_qos() -> QoSProfile:
        """Return the QoS profile of every publisher: reliable, keep-last 10, volatile."""
        return QoSProfile(depth=DEPTH)


@dataclass(frozen=True)
class Service:
    """One service of the graph: name, service class, who serves it."""

    name: str
    srv_type: type
    flow: str

    @property
    def type_name(self) -> str:
        """Return the interface name: pkg/srv/Type."""
        return _interface_name(self.srv_type, 'srv')


IMU = Topic('imu/data_raw', Imu, SENSOR, 'm/s^2, rad/s',
            'stim_bridge -> angle_filter, identification, recorder')
APPLIED_PULSE_WIDTH = Topic('stim/applied_pulse_width', Float64, SENSOR, 'us',
                            'stim_bridge (device-reported, 100 Hz)')
ARMED = Topic('stim/armed', Bool, RELIABLE, '-', 'stim_bridge, on change and at 2 Hz')
PULSE_WIDTH = Topic('stim/pulse_width', Float64, RELIABLE, 'us',
                    'wiener_pid or identification -> stim_bridge (one writer only)')
ANGLE = Topic('wrist/angle', Float64, SENSOR, 'deg, flexion +',
              'angle_filter -> wiener_pid, identification')
JOINT_STATES = Topic('joint_states', JointState, SENSOR, 'rad, rad/s',
                     "angle_filter (stamped with the IMU sample's stamp)")
REFERENCE = Topic('wrist/reference', Float64, RELIABLE, 'deg',
                  'operator/demo, console or reference_profile -> wiener_pid')
REFERENCE_PREVIEW = Topic('wrist/reference_preview', Float64MultiArray, RELIABLE, 'deg',
                          'reference_profile -> wiener_pid (the profile ahead, with each '
                          'reference)')
PROFILE_PROGRESS = Topic('reference_profile/progress', Float64MultiArray, RELIABLE, 'see node',
                         'reference_profile, 10 Hz and on change')
PROFILE = Topic('reference_profile/profile', String, RELIABLE, 'JSON',
                'reference_profile, on load and at 1 Hz')
CONTROLLER_STATE = Topic('wiener_pid/state', Float64MultiArray, RELIABLE, 'see node',
                         'wiener_pid')
DIAGNOSTICS = Topic('diagnostics', DiagnosticArray, RELIABLE, '-', 'every node, 1 Hz -> console')
CONTROLLER_FATIGUE = Topic('wiener_pid/fatigue', Float64MultiArray, RELIABLE, 'see node',
                           'wiener_pid (session controller), every active step')
TOPICS = (IMU, APPLIED_PULSE_WIDTH, ARMED, PULSE_WIDTH, ANGLE, JOINT_STATES, REFERENCE,
          CONTROLLER_STATE, DIAGNOSTICS, REFERENCE_PREVIEW, PROFILE_PROGRESS, PROFILE,
          CONTROLLER_FATIGUE)
BY_NAME = {t.name: t for t in TOPICS}
COMMANDS = (PULSE_WIDTH, REFERENCE)  # replaying these drives the stimulator

ARM = Service('stim/arm', SetBool, 'service of stim_bridge')
STOP = Service('stim/stop', Trigger, 'service of stim_bridge (latches ESTOP)')
CALIBRATE = Service('angle_filter/calibrate', Trigger, 'service of angle_filter')
IDENTIFICATION_START = Service('identification/start', Trigger, 'service of identification')
IDENTIFICATION_STOP = Service('identification/stop', Trigger,
                              'service of identification (0 us, disarm, abort)')
PROFILE_START = Service('reference_profile/start', Trigger,
                        'service of reference_profile (start, or resume when paused)')
PROFILE_PAUSE = Service('reference_profile/pause', Trigger,
                        'service of reference_profile (the reference holds)')
PROFILE_STOP = Service('reference_profile/stop', Trigger,
                       'service of reference_profile (0 deg once)')
SERVICES = (ARM, STOP, CALIBRATE, IDENTIFICATION_START, IDENTIFICATION_STOP, PROFILE_START,
            PROFILE_PAUSE, PROFILE_STOP)


def publisher(node: Node, topic: Topic) -> Publisher:
    """Create the publisher of ``topic`` on ``node`` (its type, the publisher QoS)."""
    return node.create_publisher(topic.msg_type, topic.name, topic.publisher_qos())


def subscription(node: Node, topic: Topic, callback: Callable[[Any], None], *,
                 depth: int = DEPTH, qos: str | None = None,
                 raw: bool = False) -> Subscription:
    """Create a subscription to ``topic`` on ``node`` (QoS: see :meth:`Topic.subscriber_qos`)."""
    return node.create_subscription(topic.msg_type, topic.name, callback,
                                    topic.subscriber_qos(depth, qos), raw=raw)
