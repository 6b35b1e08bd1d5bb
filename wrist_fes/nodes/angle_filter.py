# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The ``angle_filter`` node: ``imu/data_raw`` -> the wrist flexion angle (paper Eq. 4-6).

Subscribes ``imu/data_raw`` (sensor_msgs/Imu, SI, sensor-data QoS). For every sample
that gives a valid angle it publishes ``wrist/angle`` (std_msgs/Float64, deg, flexion
positive) and ``joint_states`` (sensor_msgs/JointState ``wrist_flexion``, rad and rad/s,
stamped with the IMU sample's own stamp). ``diagnostics`` at 1 Hz. Service
``angle_filter/calibrate`` (std_srvs/Trigger) recomputes gyro bias and tare from the
last ``calibration_s`` seconds and refuses if the wrist moved in them, or if a pulse
above 0 us was delivered (``stim/applied_pulse_width``) within them plus 0.5 s.

Start-up: with ``calibration_s`` > 0 nothing is published until the first
``calibration_s`` seconds at rest have given a bias and a tare, so every angle the
controller or the identification ever sees is bias-corrected and tared. The filter
itself is :mod:`wrist_fes.estimation.complementary`.

Accelerometer offsets in situ (``arc_offsets``, default true): every reading also goes
into an :class:`~wrist_fes.estimation.offsets.ArcAccumulator`, which keeps slow,
smoothed samples in bins of angle (bounded memory). When ``angle_filter/calibrate``
succeeds at rest and the circle fit to that arc is good (e.g. after the identification
ramps), the fitted offsets are applied too and bias and tare are recomputed with them,
so the angle at rest stays 0 deg. The offsets change nowhere else. The response and the
log say what was applied (mg, arc span) or why not. A nonzero ``accel_offset_g`` (bench
calibration) wins: the arc fit is then never applied.
"""

from dataclasses import replace
import math
import sys
from typing import Any, Dict, Mapping, Optional, Tuple

from rclpy.node import Node
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from wrist_fes.estimation.complementary import FilterConfig, FilterCounters, FilterState, update
from wrist_fes.estimation.complementary import SETTINGS, Status, VALID_STATUSES
from wrist_fes.estimation.offsets import arc_plane_axes, ArcAccumulator, ArcFit
from wrist_fes.estimation.rest import apply_calibration, BiasCalibrator, calibrate_at_rest
from wrist_fes.estimation.rest import CalibrationResult
from wrist_fes.nodes import conversions, topics
from wrist_fes.nodes.params import declare, NodeParams, on_set, ParamSpec
from wrist_fes.nodes.runtime import run_node, SAFETY_PATH_PRIORITY
from wrist_fes.param_spec import by_name, check_all

JOINT_NAME = 'wrist_flexion'
_FILTER = by_name(SETTINGS)
CONFIG_FIELDS = ('alpha', 'accel_axis', 'gyro_axis', 'sign', 'gyro_sign', 'rest_accel_threshold_g',
                 'rest_rate_threshold_dps', 'rest_drift_threshold_dps',
                 'accel_norm_tolerance_g', 'accel_norm_timeout_s', 'accel_offset_g')
# The filter's own settings (defaults, ranges, live or not) plus three of the node's.
PARAMETERS: Tuple[ParamSpec, ...] = (
    *(_FILTER[name] for name in CONFIG_FIELDS),
    ParamSpec('nominal_rate_hz', 'float', 1.0, 1000.0, 'Hz', 'nominal IMU rate; a gap of '
              'more than 5 periods re-initialises from the accelerometer', default=100.0),
    ParamSpec('calibration_s', 'float', 0.0, 60.0, 's', 'seconds at rest for gyro bias + '
              'tare, at start and for angle_filter/calibrate (0 disables)', default=2.0),
    ParamSpec('arc_offsets', 'bool', doc='fit the accelerometer offsets to the arc of slow '
              'flexion (identification ramps) and apply them in angle_filter/calibrate at '
              'rest; a nonzero accel_offset_g wins', default=True),
)
STIM_QUIET_S = 0.5  # calibrate refuses if a pulse > 0 us came within window + this, s
ARC_FIT_PERIOD_S = 5.0  # diagnostics refit the arc at most this often, s
TROUBLES = ('reinitialised', 'dropped_dt', 'rejected_nonfinite', 'rejected_range',
            'rejected_accel_norm')


def _troubles(counters: FilterCounters) -> int:
    """Return the number of samples dropped, rejected or re-initialised so far."""
    return sum(getattr(counters, k) for k in TROUBLES)


def config_from_parameters(values: Mapping[str, Any]) -> Tuple[FilterConfig, float]:
    """
    Turn the node's parameter values into a filter config and the calibration time (s).

    :raises ConfigError: naming the bad parameter and its allowed range.
    """
    checked = check_all(PARAMETERS, values)
    config = FilterConfig(nominal_dt_s=1.0 / checked['nominal_rate_hz'],
                          **{name: checked[name] for name in CONFIG_FIELDS})
    return config, checked['calibration_s']


class AngleFilterNode(Node):
    """The complementary filter between ``imu/data_raw`` and ``wrist/angle``."""

    def __init__(self) -> None:
        """
        Declare and validate parameters, then wire topics, service and timer.

        :raises ConfigError: if a parameter is of the wrong type or out of range.
        """
        super().__init__('angle_filter')
        params = declare(self, PARAMETERS)
        self._config, calibration_s = config_from_parameters(params.as_dict())
        arc_on = params.flag('arc_offsets')
        self._state = FilterState()
        self._calibrator = (BiasCalibrator(self._config, calibration_s)
                            if calibration_s > 0.0 else None)
        self._offsets_fixed = self._config.accel_offset_g != (0.0, 0.0, 0.0)
        self._offsets_source = 'parameter' if self._offsets_fixed else 'none'
        self._arc = (ArcAccumulator(self._config)
                     if arc_on and self._calibrator is not None else None)
        self._arc_fit: Optional[ArcFit] = None
        self._arc_fit_t: Optional[float] = None
        self._arc_note = 'no calibrate call yet'
        self._calibration = 'calibrating' if self._calibrator else 'disabled'
        self._last_calibration = CalibrationResult(False, 'not calibrated')
        self._last_status: Status | None = None
        self._n_samples = 0
        self._n_published = 0
        self._diag_samples = 0
        self._diag_counters = self._state.counters
        self._diag_t = self.get_clock().now()
        self._angle_pub = topics.publisher(self, topics.ANGLE)
        self._joint_pub = topics.publisher(self, topics.JOINT_STATES)
        self._diag_pub = topics.publisher(self, topics.DIAGNOSTICS)
        topics.subscription(self, topics.IMU, self._on_imu)
        self.create_service(Trigger, topics.CALIBRATE.name, self._on_calibrate)
        # Calibrating under stimulation would tare a held flexion as 0 deg; the bridge's
        # delivered pulse width tells when that was (see _stimulated_recently).
        self._last_stim_s: Optional[float] = None
        topics.subscription(self, topics.APPLIED_PULSE_WIDTH, self._on_applied,
                            qos=topics.RELIABLE)  # not one delivered pulse may be missed
        self.create_timer(1.0, self._publish_diagnostics)
        on_set(self, params, self._apply_parameters)
        what = (f'calibrating: keep the wrist still for {calibration_s:g} s'
                if self._calibrator else 'calibration disabled')
        self.get_logger().info(
            f'angle_filter ready: alpha {self._config.alpha:g}, accel axis '
            f'{self._config.accel_axis}, gyro axis {self._config.gyro_axis}, sign '
            f'{self._config.sign:+d}, accel offsets {self._config.accel_offset_g} g '
            f'({self._arc_mode()}); {what}; waiting for imu/data_raw')

    def _on_imu(self, msg: conversions.Imu) -> None:
        reading = conversions.reading_from_imu_msg(msg)
        self._n_samples += 1
        if self._calibrator is not None:
            self._calibrator.add(reading)
        if self._arc is not None:
            self._arc.add(reading, self._state.bias_rad_s)
        self._state, out = update(self._config, self._state, reading)
        self._last_status = out.status
        if self._calibration == 'calibrating':
            self._try_startup_calibration()
            return
        if not out.valid:
            return
        self._angle_pub.publish(conversions.float64_msg(out.angle_deg))
        self._joint_pub.publish(conversions.joint_state_msg_at(
            msg.header.stamp, JOINT_NAME, math.radians(out.angle_deg),
            math.radians(out.rate_dps)))
        self._n_published += 1

    def _try_startup_calibration(self) -> None:
        if self._calibrator is None or not self._calibrator.full:
            return
        result = self._calibrator.evaluate()
        if result.ok:
            self._apply(result)
        else:
            self.get_logger().warning(f'start-up calibration waiting: {result.reason}',
                                      throttle_duration_sec=2.0)

    def _apply(self, result: CalibrationResult) -> None:
        self._state = apply_calibration(self._state, result)
        self._last_calibration = result
        self._calibration = 'done'
        self.get_logger().info(
            f'calibrated over {result.duration_s:.2f} s: gyro bias {result.bias_dps:+.3f} '
            f'deg/s, tare {result.tare_deg:+.2f} deg (now 0 deg); publishing wrist/angle')

    def _on_applied(self, msg: Float64) -> None:
        if msg.data > 0.0:
            self._last_stim_s = self._now_s()

    def _stimulated_recently(self) -> Optional[float]:
        """Return how long ago (s) a pulse above 0 us was delivered, if within the window."""
        if self._last_stim_s is None or self._calibrator is None:
            return None
        age = self._now_s() - self._last_stim_s
        return age if age <= self._calibrator.duration_s + STIM_QUIET_S else None

    def _on_calibrate(self, request: Trigger.Request,
                      response: Trigger.Response) -> Trigger.Response:
        stim_age = self._stimulated_recently()
        if self._calibrator is None:
            response.success = False
            response.message = 'refused: calibration is disabled (calibration_s = 0)'
        elif stim_age is not None:
            response.success = False
            response.message = (f'refused: stimulation was delivered {stim_age:.2f} s ago '
                                '(stim/applied_pulse_width > 0 us); calibrate only with the '
                                'stimulator at 0 us for the whole window (offsets, bias and '
                                'tare unchanged)')
        else:
            done = calibrate_at_rest(self._config, self._calibrator, self._arc,
                                     self._offsets_fixed)
            result = done.calibration
            response.success = result.ok
            if result.ok:
                if done.arc_applied:  # the only place the offsets ever change
                    self._config = done.config
                    self._calibrator.config = done.config
                    self._offsets_source = 'arc'
                if done.arc is not None:
                    self._arc_fit, self._arc_fit_t = done.arc, self._now_s()
                self._arc_note = done.arc_note
                self._apply(result)
                response.message = (f'calibrated: gyro bias {result.bias_dps:+.3f} deg/s, '
                                    f'tare {result.tare_deg:+.2f} deg; {done.arc_note}')
            else:
                response.message = f'refused: {result.reason} (offsets unchanged)'
        if response.success:  # one call site per severity: rclpy requires it
            self.get_logger().info(f'angle_filter/calibrate: {response.message}')
        else:
            self.get_logger().warning(f'angle_filter/calibrate: {response.message}')
        return response

    def _now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _arc_mode(self) -> str:
        if self._arc is None:
            return 'arc offsets off'
        if self._offsets_fixed:
            return 'arc offsets not applied: accel_offset_g is set'
        return 'arc offsets on'

    def _arc_values(self) -> Dict[str, Any]:
        """Return the arc fit's diagnostic keys (refit at most every ARC_FIT_PERIOD_S)."""
        values: Dict[str, Any] = {
            'arc_offsets': self._arc_mode(), 'accel_offsets_source': self._offsets_source,
            'accel_offset_mg': ', '.join(f'{1e3 * v:+.1f}' for v in self._config.accel_offset_g),
            'arc_last_calibrate': self._arc_note}
        if self._arc is None:
            return values
        now = self._now_s()
        if self._arc_fit_t is None or now - self._arc_fit_t >= ARC_FIT_PERIOD_S:
            j = arc_plane_axes(self._config)[2]
            self._arc_fit = self._arc.fit(out_of_plane_offset_g=self._config.accel_offset_g[j])
            self._arc_fit_t = now
        fit = self._arc_fit
        if fit is None:
            return values
        values.update({
            'arc_fit': fit.reason, 'arc_span_deg': f'{fit.span_deg:.1f}',
            'arc_points': fit.n_samples, 'arc_radius_g': f'{fit.radius_g:.4f}',
            'arc_residual_mg': f'{1e3 * fit.residual_g:.2f}',
            'arc_fit_offset_mg': ', '.join(f'{v:+.1f}' for v in fit.offset_mg)})
        return values

    def _apply_parameters(self, changes: Dict[str, Any], _params: NodeParams) -> None:
        """Apply live changes (all are filter settings); ConfigError refuses them."""
        config = replace(self._config, **changes)
        self._config = config
        if self._calibrator is not None:
            self._calibrator.config = config

    def _publish_diagnostics(self) -> None:
        now = self.get_clock().now()
        elapsed = max((now - self._diag_t).nanoseconds * 1e-9, 1e-9)
        rate = (self._n_samples - self._diag_samples) / elapsed
        counters = self._state.counters
        rejected = _troubles(counters) > _troubles(self._diag_counters)
        self._diag_t, self._diag_samples, self._diag_counters = now, self._n_samples, counters
        level, message = self._diagnostic_level(rate, rejected)
        values = {
            'imu_rate_hz': f'{rate:.1f}', 'samples': self._n_samples,
            'published': self._n_published, 'calibration': self._calibration,
            'bias_dps': f'{math.degrees(self._state.bias_rad_s):.4f}',
            'tare_deg': f'{math.degrees(self._state.tare_rad):.3f}',
            'angle_deg': f'{self._state.angle_deg:.3f}',
            'last_status': self._last_status.value if self._last_status else 'none',
            'alpha': self._config.alpha,
            'count_gyro_only': counters.gyro_only,
            **{f'count_{k}': getattr(counters, k) for k in TROUBLES},
            **self._arc_values(),
        }
        self._diag_pub.publish(conversions.diagnostic_array_msg(
            now.to_msg(), [('angle_filter: wrist angle', topics.IMU.name, level, message,
                            values)]))

    def _diagnostic_level(self, rate: float, rejected: bool) -> Tuple[str, str]:
        if rate <= 0.0:
            return 'STALE', 'no samples on imu/data_raw in the last second'
        if self._calibration == 'calibrating' and self._calibrator is not None:
            why = self._calibrator.evaluate().reason
            return 'WARN', f'calibrating, not publishing: {why}'
        if self._last_status is None or self._last_status not in VALID_STATUSES:
            last = 'none' if self._last_status is None else self._last_status.value
            return 'ERROR', f'not publishing: last sample {last}'
        if rejected:
            return 'WARN', 'samples dropped, rejected or re-initialised in the last second'
        return 'OK', 'publishing wrist/angle'


def main(args=None) -> int:
    """Run the angle_filter node; return its exit code (wrist_fes.nodes.runtime)."""
    return run_node(AngleFilterNode, 'angle_filter', args,
                    realtime_priority=SAFETY_PATH_PRIORITY)


if __name__ == '__main__':
    sys.exit(main())
