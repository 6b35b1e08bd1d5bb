# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The ``angle_filter`` node: ``imu/data_raw`` -> the wrist flexion angle (paper Eq. 4-6).

Subscribes ``imu/data_raw`` (sensor_msgs/Imu, SI, sensor-data QoS; another topic from
any ROS IMU driver with ``imu_topic``, its axes and signs set by the filter's
parameters and checked against gravity, docs/angle_filter.md). For every sample
that gives a valid angle it publishes ``wrist/angle`` (std_msgs/Float64, deg, flexion
positive) and ``joint_states`` (sensor_msgs/JointState ``wrist_flexion``, rad and rad/s,
stamped with the IMU sample's own stamp). ``diagnostics`` at 1 Hz. Service
``angle_filter/calibrate`` (std_srvs/Trigger) recomputes gyro bias and tare from the
last ``calibration_s`` seconds and refuses if the wrist moved in them, or if a pulse
above 0 us was delivered (``stim/applied_pulse_width``) within them plus 0.5 s.

Start-up: with ``calibration_s`` > 0 nothing is published until the first
``calibration_s`` seconds at rest have given a bias and a tare. With ``arc_offsets``
(default true) a successful calibrate at rest also applies the accelerometer offsets
fitted to the arc of slow flexion; a nonzero ``accel_offset_g`` wins. The filter and
that policy are :class:`~wrist_fes.estimation.estimator.AngleEstimator`; this node
only wires it to parameters, topics, the service, the timer and the log. A refused
IMU axis mapping is logged as an error and ends the node with ``BAD_PARAMETER``.
"""

from collections.abc import Mapping
from dataclasses import replace
import math
import sys
from typing import Any

from rclpy.node import Node
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from wrist_fes.estimation.complementary import FilterConfig, SETTINGS
from wrist_fes.estimation.estimator import AngleEstimator
from wrist_fes.nodes import conversions, topics
from wrist_fes.nodes.params import declare, NodeParams, on_set, ParamSpec
from wrist_fes.nodes.runtime import ExitCode, run_node, SAFETY_PATH_PRIORITY
from wrist_fes.param_spec import by_name, check_all

JOINT_NAME = 'wrist_flexion'
_FILTER = by_name(SETTINGS)
CONFIG_FIELDS = ('alpha', 'accel_axis', 'gyro_axis', 'sign', 'gyro_sign', 'rest_accel_threshold_g',
                 'rest_rate_threshold_dps', 'rest_drift_threshold_dps',
                 'accel_norm_tolerance_g', 'accel_norm_timeout_s', 'accel_offset_g')
# The filter's own settings (defaults, ranges, live or not) plus four of the node's.
PARAMETERS: tuple[ParamSpec, ...] = (
    *(_FILTER[name] for name in CONFIG_FIELDS),
    ParamSpec('imu_topic', 'str', doc='sensor_msgs/Imu input: from stim_bridge or from any ROS '
              'IMU driver (m/s^2, rad/s, header stamp = sample time); set the axes and signs '
              'for its convention (docs/angle_filter.md)', default=topics.IMU.name),
    ParamSpec('nominal_rate_hz', 'float', 1.0, 1000.0, 'Hz', 'nominal IMU rate; a gap of '
              'more than 5 periods re-initialises from the accelerometer', default=100.0),
    ParamSpec('calibration_s', 'float', 0.0, 60.0, 's', 'seconds at rest for gyro bias + '
              'tare, at start and for angle_filter/calibrate (0 disables)', default=2.0),
    ParamSpec('arc_offsets', 'bool', doc='fit the accelerometer offsets to the arc of slow '
              'flexion (identification ramps) and apply them in angle_filter/calibrate at '
              'rest; a nonzero accel_offset_g wins', default=True),
)


def config_from_parameters(values: Mapping[str, Any]) -> tuple[FilterConfig, float]:
    """
    Turn the node's parameter values into a filter config and the calibration time (s).

    :raises ConfigError: naming the bad parameter and its allowed range.
    """
    checked = check_all(PARAMETERS, values)
    config = FilterConfig(nominal_dt_s=1.0 / checked['nominal_rate_hz'],
                          **{name: checked[name] for name in CONFIG_FIELDS})
    return config, checked['calibration_s']


class AngleFilterNode(Node):
    """The :class:`AngleEstimator` between ``imu/data_raw`` and ``wrist/angle``."""

    def __init__(self) -> None:
        """
        Declare and validate parameters, then wire topics, service and timer.

        :raises ConfigError: if a parameter is of the wrong type or out of range.
        """
        super().__init__('angle_filter')
        params = declare(self, PARAMETERS)
        config, calibration_s = config_from_parameters(params.as_dict())
        self._estimator = AngleEstimator(config, calibration_s, params.flag('arc_offsets'),
                                         self._now_s())
        self._angle_pub = topics.publisher(self, topics.ANGLE)
        self._joint_pub = topics.publisher(self, topics.JOINT_STATES)
        self._diag_pub = topics.publisher(self, topics.DIAGNOSTICS)
        self._imu_topic = replace(topics.IMU, name=params.text('imu_topic'))
        topics.subscription(self, self._imu_topic, self._on_imu)
        self.create_service(Trigger, topics.CALIBRATE.name, self._on_calibrate)
        # The calibrate service refuses after a delivered pulse: not one may be missed.
        topics.subscription(self, topics.APPLIED_PULSE_WIDTH, self._on_applied,
                            qos=topics.RELIABLE)
        self.create_timer(1.0, self._publish_diagnostics)
        on_set(self, params, self._apply_parameters)
        self.get_logger().info(f'angle_filter ready: {self._estimator.describe()}; waiting '
                               f'for {self._imu_topic.name}')

    @property
    def mapping_error(self) -> str | None:
        """Return why the IMU axis mapping was refused, or None while it stands."""
        return self._estimator.mapping_error

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_imu(self, msg: conversions.Imu) -> None:
        step = self._estimator.on_imu(conversions.reading_from_imu_msg(msg))
        if step.calibrated:
            self.get_logger().info(step.calibrated)
        if step.waiting:
            self.get_logger().warning(step.waiting, throttle_duration_sec=2.0)
        if step.mapping_error:
            self.get_logger().error(step.mapping_error)
        out = step.output
        if out is None:
            return
        self._angle_pub.publish(conversions.float64_msg(out.angle_deg))
        self._joint_pub.publish(conversions.joint_state_msg_at(
            msg.header.stamp, JOINT_NAME, math.radians(out.angle_deg),
            math.radians(out.rate_dps)))

    def _on_applied(self, msg: Float64) -> None:
        self._estimator.on_applied_pulse_width(self._now_s(), msg.data)

    def _on_calibrate(self, request: Trigger.Request,
                      response: Trigger.Response) -> Trigger.Response:
        answer = self._estimator.calibrate(self._now_s())
        response.success, response.message = answer.ok, answer.message
        if answer.calibrated:
            self.get_logger().info(answer.calibrated)
        if answer.ok:  # one call site per severity: rclpy requires it
            self.get_logger().info(f'angle_filter/calibrate: {answer.message}')
        else:
            self.get_logger().warning(f'angle_filter/calibrate: {answer.message}')
        return response

    def _apply_parameters(self, changes: dict[str, Any], _params: NodeParams) -> None:
        """Apply live changes (all are filter settings); ConfigError refuses them."""
        self._estimator.apply_changes(changes)

    def _publish_diagnostics(self) -> None:
        now = self.get_clock().now()
        diag = self._estimator.diagnostics(now.nanoseconds * 1e-9)
        self._diag_pub.publish(conversions.diagnostic_array_msg(
            now.to_msg(), [('angle_filter: wrist angle', self._imu_topic.name, diag.level,
                            diag.message, diag.values)]))


def main(args=None) -> int:
    """Run the angle_filter node; return its exit code (wrist_fes.nodes.runtime)."""
    return run_node(AngleFilterNode, 'angle_filter', args, finished=_mapping_refused,
                    realtime_priority=SAFETY_PATH_PRIORITY)


def _mapping_refused(node: AngleFilterNode) -> int | None:
    """Return BAD_PARAMETER once the IMU axis mapping was refused (the spin then ends)."""
    return int(ExitCode.BAD_PARAMETER) if node.mapping_error is not None else None


if __name__ == '__main__':
    sys.exit(main())
