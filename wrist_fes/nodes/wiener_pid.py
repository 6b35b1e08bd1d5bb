# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The ``wiener_pid`` node: holds the wrist at the angle on ``wrist/reference``.

``ros2 run wrist_fes wiener_pid --ros-args --params-file <subject>.yaml``

The controller is :class:`wrist_fes.control.wiener_pid.WienerPid` (the paper's Fig. 3:
sigmoid inverse on reference and measurement, PID in the linear block's domain,
feedforward, saturation to [0, pw_max] us, anti-windup, slew limit) and its
:class:`~wrist_fes.control.wiener_pid.Guard`; this file only wires them to ROS.

Topics: subscribes ``wrist/reference`` (std_msgs/Float64, deg, reliable),
``wrist/angle`` (std_msgs/Float64, deg, sensor-data QoS) and ``stim/armed``
(std_msgs/Bool, reliable); publishes ``stim/pulse_width`` (std_msgs/Float64, us,
reliable, depth 10, volatile), ``wiener_pid/state`` (std_msgs/Float64MultiArray;
``layout.dim[0].label`` lists :data:`STATE_FIELDS` in order) and ``diagnostics``
(1 Hz: guard state and reason).

Timing: the controller steps when a new ``wrist/angle`` arrives, decimated to the
50 Hz control rate: the angle comes at 100 Hz and a step runs on every sample that
arrives at least 15 ms (steady clock) after the previous step, so each command
follows its sample at once (the latency budget is IMU sample -> command). A 50 Hz
timer is the guard: when no step ran in the last 30 ms (the feedback stopped) it
asks the guard, and if the angle is older than ``safety.feedback_timeout_s`` it
publishes 0 us with the reason, every period. ``stim/pulse_width`` is published
from these two places only, at 50 Hz.

Guards (each gives 0 us, an integrator reset, a log line and the diagnostics
reason): no angle yet, stale angle, non-finite angle, angle above
``safety.angle_max_deg``, bridge not armed, no reference yet. Control resumes only
on a reference message after the cause began (not armed, no reference, no angle
yet) or after it cleared (stale or excessive angle). A NaN/inf reference is
rejected; one outside [0, angle_max] is clamped with a warning.

Parameters are declared from :data:`wrist_fes.storage.subject.SCHEMA` (the subject
file's dotted keys). ``control.*`` (kp, ki, kd, n, feedforward, slew_us_per_s, offset_us)
change live with ``ros2 param set`` (validated; the gain change is bumpless);
``control.mode`` (wiener: the Fig. 3 law; plain: PID on degrees, gains in us per
deg), ``model.*``, ``stimulation.*``, ``safety.*`` and ``subject.id`` are read-only.
A missing, mistyped or out-of-range value at start is logged naming the key and
its allowed range, and the process exits with code 2 without stimulating.
Shutdown (SIGINT, SIGTERM, errors) publishes 0 us before anything else.
"""

import array
from dataclasses import replace
import math
import re
import signal
import sys
from typing import Any, Dict, Optional

from rcl_interfaces.msg import ParameterDescriptor, SetParametersResult
import rclpy
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.signals import SignalHandlerOptions
from std_msgs.msg import Bool, Float64, Float64MultiArray
from std_srvs.srv import SetBool

from wrist_fes.control.pid import PidGains
from wrist_fes.control.wiener_pid import ControlStep, Guard, WAIT_CAUSES, WienerPid
from wrist_fes.control.wiener_pid import WienerPidConfig
from wrist_fes.errors import ConfigError, WristFesError
from wrist_fes.model.wiener import WienerModel
from wrist_fes.nodes import conversions
from wrist_fes.nodes.spinning import spin_until_shutdown
from wrist_fes.storage.subject import check_value, SCHEMA, SCHEMA_BY_NAME, subject_from_parameters

CONTROL_PERIOD_S = 0.02  # the paper's sample time: 50 Hz
MIN_STEP_INTERVAL_S = 0.015  # step on the first angle at least this long after the last step
GUARD_SILENCE_S = 0.03  # the timer acts when no step ran for this long
MAX_DT_S = 0.1  # a longer gap since the last step restarts with the nominal period
STATE_FIELDS = ('reference_deg', 'measurement_deg', 'x_ref', 'x_meas', 'error', 'p', 'i', 'd',
                'feedforward_us', 'output_us', 'angle_age_s')
LIVE_KEYS = ('control.kp', 'control.ki', 'control.kd', 'control.n', 'control.feedforward',
             'control.slew_us_per_s', 'control.offset_us')
EXIT_CONFIG = 2


def _plain(value: Any) -> Any:
    """Return a parameter value with arrays as lists (rclpy may give array.array)."""
    return list(value) if isinstance(value, (array.array, tuple)) else value


_NUMBERS = re.compile(r'[-+]?\d+(\.\d+)?')


class WienerPidNode(Node):
    """The Wiener-inverse PID between ``wrist/angle`` and ``stim/pulse_width``."""

    def __init__(self) -> None:
        """
        Declare and validate the subject parameters, then wire topics and timers.

        :raises ConfigError: naming the bad key and its allowed range.
        """
        super().__init__('wiener_pid')
        self._values = self._declare_parameters()
        subject = subject_from_parameters(self._values, where='wiener_pid parameters')
        self._values = dict(subject.values)
        self._model = WienerModel.from_subject(subject)
        self._controller = WienerPid(WienerPidConfig.from_subject(subject), self._model)
        self._guard = Guard(subject['safety.feedback_timeout_s'],
                            subject['safety.angle_max_deg'])
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._reference: Optional[float] = None
        self._angle: Optional[float] = None
        self._angle_t: Optional[float] = None
        self._armed = False
        self._last_step_t: Optional[float] = None
        self._was_active = False
        self._reason = ''
        self._last: Optional[ControlStep] = None
        self._steps = 0
        self._pw_pub = self.create_publisher(Float64, 'stim/pulse_width', 10)
        self._state_pub = self.create_publisher(Float64MultiArray, 'wiener_pid/state', 10)
        self._diag_pub = self.create_publisher(conversions.DiagnosticArray, 'diagnostics', 10)
        self.create_subscription(Float64, 'wrist/reference', self._on_reference, 10)
        self.create_subscription(Float64, 'wrist/angle', self._on_angle, qos_profile_sensor_data)
        self.create_subscription(Bool, 'stim/armed', self._on_armed, 10)
        self._arm_client = self.create_client(SetBool, 'stim/arm')
        self.create_timer(CONTROL_PERIOD_S, self._on_timer)
        self.create_timer(1.0, self._publish_diagnostics)
        self.add_on_set_parameters_callback(self._on_set_parameters)
        g = self._controller.config.gains
        self.get_logger().info(
            f'wiener_pid for {subject["subject.id"]}: mode {self._controller.config.mode}, '
            f'kp {g.kp:g}, ki {g.ki:g}, kd {g.kd:g}, '
            f'N {g.n:g}, feedforward {self._controller.config.feedforward}, offset '
            f'{self._controller.config.offset_us:g} us, pw_max '
            f'{subject["stimulation.pw_max_us"]:g} us, angle_max '
            f'{subject["safety.angle_max_deg"]:g} deg, feedback timeout '
            f'{subject["safety.feedback_timeout_s"]:g} s; 0 us until armed and a reference')

    # ------------------------------------------------------------------ parameters

    def _declare_parameters(self) -> Dict[str, Any]:
        values: Dict[str, Any] = {}
        for key in SCHEMA:
            live = key.name in LIVE_KEYS
            text = (f'{key.doc}; {key.unit}; allowed {key.range_text()}; '
                    + ('live (ros2 param set)' if live else 'read-only'))
            try:
                value = self.declare_parameter(
                    key.name, key.default, ParameterDescriptor(
                        description=text, read_only=not live, dynamic_typing=True)).value
            except ParameterException as err:
                raise ConfigError(f'parameter {key.name}: {err}; expected {text}') from err
            if value is not None:
                values[key.name] = _plain(value)
        return values

    def _on_set_parameters(self, params) -> SetParametersResult:
        changes = {p.name: _plain(p.value) for p in params if p.name in SCHEMA_BY_NAME}
        frozen = sorted(set(changes) - set(LIVE_KEYS))
        if frozen:
            return SetParametersResult(successful=False, reason=(
                f'{", ".join(frozen)}: read-only; restart with a new subject file'))
        try:
            checked = {name: check_value(SCHEMA_BY_NAME[name], value, 'parameter set')
                       for name, value in changes.items()}
            values = {**self._values, **checked}
            config = replace(self._controller.config,
                             gains=PidGains(values['control.kp'], values['control.ki'],
                                            values['control.kd'], values['control.n']),
                             feedforward=values['control.feedforward'],
                             slew_us_per_s=values['control.slew_us_per_s'],
                             offset_us=values['control.offset_us'])
        except (ConfigError, TypeError) as err:
            return SetParametersResult(successful=False, reason=str(err))
        self._controller.reconfigure(config)
        self._values = values
        if checked:
            self.get_logger().info(f'parameters changed (bumpless): {checked}')
        return SetParametersResult(successful=True)

    # ------------------------------------------------------------------ inputs

    def _now(self) -> float:
        return self._steady.now().nanoseconds * 1e-9

    def _on_reference(self, msg: Float64) -> None:
        value = conversions.finite_or_none(msg)
        if value is None:
            self.get_logger().warning(f'reference {msg.data!r} deg rejected: allowed finite 0 '
                                      f'to safety.angle_max_deg={self._guard.angle_max_deg:g}')
            return
        clamped = self._controller.clamp_reference(value)
        if clamped != value:
            self.get_logger().warning(f'reference {value:g} deg clamped to {clamped:g} deg '
                                      f'(allowed 0 to {self._guard.angle_max_deg:g})')
        self._reference = clamped
        self._guard.reference_received()

    def _on_armed(self, msg: Bool) -> None:
        self._armed = bool(msg.data)

    def _on_angle(self, msg: Float64) -> None:
        now = self._now()
        self._angle, self._angle_t = float(msg.data), now
        if self._last_step_t is None or now - self._last_step_t >= MIN_STEP_INTERVAL_S:
            self._step(now)

    # ------------------------------------------------------------------ control

    def _step(self, now: float) -> None:
        """Run one control step on the newest angle and publish the command."""
        status = self._guard.check(now, self._angle, self._angle_t, self._armed)
        reference = math.nan if self._reference is None else self._reference
        measured = math.nan if self._angle is None else self._angle
        if status.active:
            dt = CONTROL_PERIOD_S
            if self._was_active and self._last_step_t is not None:
                elapsed = now - self._last_step_t
                dt = elapsed if 0.0 < elapsed <= MAX_DT_S else CONTROL_PERIOD_S
            step = self._controller.update(reference, measured, dt)
        else:
            step = self._controller.hold(reference, measured, status.reason)
        self._last_step_t = now
        self._was_active = status.active
        self._publish(step, now, status.reason or step.reason, status.cause)

    def _on_timer(self) -> None:
        """Guard: without a recent step (no angles), publish 0 us once the angle is stale."""
        now = self._now()
        if self._last_step_t is not None and now - self._last_step_t <= GUARD_SILENCE_S:
            return
        status = self._guard.check(now, self._angle, self._angle_t, self._armed)
        if status.active:
            return  # the angle is late but within the timeout: the next sample steps
        self._was_active = False
        step = self._controller.hold(math.nan if self._reference is None else self._reference,
                                     math.nan if self._angle is None else self._angle,
                                     status.reason)
        self._publish(step, now, status.reason, status.cause)

    def _publish(self, step: ControlStep, now: float, reason: str, cause: str) -> None:
        output = step.output_us
        if not (math.isfinite(output) and 0.0 <= output <= self._controller.config.pw_max_us):
            output = 0.0  # unreachable by construction; never command it
        self._pw_pub.publish(conversions.float64_msg(output))
        age = math.nan if self._angle_t is None else now - self._angle_t
        self._state_pub.publish(conversions.labelled_array_msg(STATE_FIELDS, (
            step.reference_deg, step.measurement_deg, step.x_ref, step.x_meas, step.error,
            step.p, step.i, step.d, step.feedforward_us, output, age)))
        self._last = step
        self._steps += 1
        self._log_reason(reason, cause)

    def _log_reason(self, reason: str, cause: str) -> None:
        # Log (and disarm) once per kind of reason: the numbers in it (the angle's age,
        # the angle) change every period, the kind does not.
        same_kind = _NUMBERS.sub('#', reason) == _NUMBERS.sub('#', self._reason)
        self._reason = reason
        if same_kind:
            return
        logger = self.get_logger()
        if not reason:
            logger.info(f'control running: reference {self._reference:g} deg')
        elif cause and cause not in WAIT_CAUSES:
            logger.error(f'0 us: {reason}')
            self._request_disarm(reason)
        else:
            logger.info(f'0 us: {reason}')

    def _request_disarm(self, reason: str) -> None:
        """After a fault (stale or over-limit angle), also ask the bridge to disarm."""
        if not self._armed:
            return
        if not self._arm_client.service_is_ready():
            self.get_logger().error(f'cannot disarm after "{reason}": stim/arm not available')
            return
        self._arm_client.call_async(SetBool.Request(data=False))
        self.get_logger().warning(f'disarm requested after: {reason}')

    def publish_zero(self) -> None:
        """Publish 0 us now (shutdown path) and wait briefly until it is delivered."""
        try:
            self._pw_pub.publish(conversions.float64_msg(0.0))
            self._pw_pub.wait_for_all_acked(Duration(seconds=0.2))
        except Exception:  # noqa: B902 - the context may be gone already; nothing else to do
            pass

    def destroy_node(self) -> None:
        """Publish 0 us first, then destroy."""
        self.publish_zero()
        super().destroy_node()

    # ------------------------------------------------------------------ diagnostics

    def _publish_diagnostics(self) -> None:
        now = self._now()
        cause = self._guard.cause(now, self._angle, self._angle_t, self._armed)
        if not self._reason:
            level, message = 'OK', 'control running'
        elif cause and cause not in WAIT_CAUSES:
            level, message = 'ERROR', f'0 us: {self._reason}'
        else:
            level, message = 'WARN', f'0 us: {self._reason}'
        g = self._controller.config.gains
        last = self._last
        values = {
            'reason': self._reason or 'none', 'armed': self._armed,
            'reference_deg': 'none' if self._reference is None else f'{self._reference:.2f}',
            'angle_deg': 'none' if self._angle is None else f'{self._angle:.2f}',
            'angle_age_s': 'none' if self._angle_t is None else f'{now - self._angle_t:.3f}',
            'output_us': 'none' if last is None else f'{last.output_us:.1f}',
            'steps': self._steps, 'kp': g.kp, 'ki': g.ki, 'kd': g.kd, 'n': g.n,
            'feedforward': self._controller.config.feedforward,
            'offset_us': self._controller.config.offset_us,
        }
        self._diag_pub.publish(conversions.diagnostic_array_msg(
            self.get_clock().now().to_msg(),
            [('wiener_pid: controller', 'stim/pulse_width', level, message, values)]))


def main(args=None) -> int:
    """Run the wiener_pid node; return 2 on a bad parameter (nothing stimulated)."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = 0
    spinning = {'now': False, 'stop': False}

    def on_signal(_signum, _frame) -> None:
        # Leave spin with the context still alive, so 0 us can still go out; a signal
        # during start-up or shutdown only marks the stop (no traceback mid-exit).
        spinning['stop'] = True
        if spinning['now']:
            spinning['now'] = False
            raise KeyboardInterrupt

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        node = WienerPidNode()
        if not spinning['stop']:
            spinning['now'] = True
            spin_until_shutdown(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (WristFesError, ParameterException) as err:
        spinning['now'] = False
        rclpy.logging.get_logger('wiener_pid').error(f'bad parameter: {err}; not started, '
                                                     'no stimulation sent')
        code = EXIT_CONFIG
    finally:
        spinning['now'] = False
        if node is not None:
            node.publish_zero()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
