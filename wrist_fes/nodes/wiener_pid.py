# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The ``wiener_pid`` node: holds the wrist at the angle on ``wrist/reference``.

``ros2 run wrist_fes wiener_pid --ros-args --params-file <subject>.yaml``

The controller is :class:`wrist_fes.control.wiener_pid.WienerPid` (the paper's Fig. 3:
sigmoid inverse on reference and measurement, PID in the linear block's domain,
feedforward, saturation to [0, pw_max] us, anti-windup, slew limit); this file only
wires it to ROS.

Topics: subscribes ``wrist/reference`` (std_msgs/Float64, deg, reliable),
``wrist/angle`` (std_msgs/Float64, deg, sensor-data QoS) and ``stim/armed``
(std_msgs/Bool, reliable); publishes ``stim/pulse_width`` (std_msgs/Float64, us,
reliable, depth 10, volatile), ``wiener_pid/state`` (std_msgs/Float64MultiArray;
``layout.dim[0].label`` lists :data:`STATE_FIELDS` in order) and ``diagnostics``
(1 Hz: guard state and reason).

Timing, guards, the oscillation guard and the output check are
:class:`wrist_fes.control.loop.ControlLoop` (pure, time-injected; its docstring
states the rules): this node feeds it the messages and a 50 Hz timer on the steady
clock, publishes the :class:`~wrist_fes.control.loop.Command` it returns, prints
its log lines and asks ``stim/arm`` to disarm when it says so.
``stim/pulse_width`` is published from the angle callback and the timer only.

Session controller (:mod:`wrist_fes.control.session`, ``session.enabled``, default on):
along a played profile (``wrist/reference_preview`` from ``reference_profile``) the
model-inverse feedforward, the capacity estimate in the inverse and the feedforward,
the fatigue policy (a WARN with the time left before the target becomes unreachable;
once unreachable, an ERROR and after ``fatigue.rampdown_after_s`` a ramp-down to 0 us
and a disarm), and with ``ilc.enabled`` the learning over the repetitions of a repeated
task. ``wiener_pid/fatigue`` (Float64MultiArray labelled
:data:`~wrist_fes.control.loop.SESSION_FIELDS`) carries capacity, needed capacity,
time left, fatigue state, learned correction, preview used and ceiling every active
step; the diagnostics show capacity, fatigue state and time left. The ``session.*``,
``ilc.*`` and ``fatigue.*`` parameters are read-only.

Verified gains only: the subject file's ``control.verified`` must match its
model, stimulation and control values (:mod:`wrist_fes.control.verification`:
``wrist-fes check``, the tuning check on the person, writes it); otherwise the
node logs what to run and exits with code 2 without stimulating. ``check_mode``
(a read-only node parameter, default false) runs unverified gains for
``wrist-fes check`` only.

Parameters are declared from :data:`wrist_fes.storage.subject.SCHEMA` (the subject
file's dotted keys). ``control.*`` (kp, ki, kd, n, feedforward, slew_us_per_s,
offset_us) change live with ``ros2 param set`` in check mode only (validated; the
gain change is bumpless); outside it they are refused, because the running gains
are the verified ones. ``control.mode`` (wiener: the Fig. 3 law; plain: PID on
degrees, gains in us per deg), ``model.*``, ``stimulation.*``, ``safety.*``,
``oscillation.*`` and ``subject.id`` are read-only. A missing, mistyped or
out-of-range value at start is logged naming the key and its allowed range, and
the process exits with code 2 without stimulating. Shutdown (SIGINT, SIGTERM,
errors) publishes 0 us before anything else.
"""

from dataclasses import replace
import sys
from typing import Any

from rclpy.client import Client
from rclpy.clock import Clock, ClockType
from rclpy.duration import Duration
from rclpy.node import Node
from std_msgs.msg import Bool, Float64
from std_srvs.srv import SetBool

from wrist_fes.control import session as session_control
from wrist_fes.control.guard import Guard
from wrist_fes.control.loop import Command, ControlLoop, Level, Note
from wrist_fes.control.loop import SESSION_FIELDS, STATE_FIELDS
from wrist_fes.control.oscillation import OscillationSettings
from wrist_fes.control.pid import PidGains
from wrist_fes.control.verification import verification_problem
from wrist_fes.control.wiener_pid import WienerPid, WienerPidConfig
from wrist_fes.errors import ConfigError, UnverifiedGainsError
from wrist_fes.hardware import CONTROL_PERIOD_S
from wrist_fes.model.wiener import WienerModel
from wrist_fes.nodes import conversions, topics
from wrist_fes.nodes.params import declare, NodeParams, on_set, ParamSpec
from wrist_fes.nodes.runtime import run_node, SAFETY_PATH_PRIORITY
from wrist_fes.storage.subject import SCHEMA, subject_from_parameters

CHECK_MODE = ParamSpec('check_mode', 'bool', doc='run gains that are not verified on the '
                       'person yet, for wrist-fes check only (live gain changes allowed)',
                       default=False)
PARAMETERS = (*SCHEMA, CHECK_MODE, *session_control.PARAMETERS)
DIAGNOSTIC_LEVELS = {Level.INFO: 'OK', Level.WARN: 'WARN', Level.ERROR: 'ERROR'}


class WienerPidNode(Node):
    """The Wiener-inverse PID between ``wrist/angle`` and ``stim/pulse_width``."""

    def __init__(self) -> None:
        """
        Declare and validate the subject parameters, then wire topics and timers.

        :raises ConfigError: naming the bad key and its allowed range.
        :raises UnverifiedGainsError: outside check mode, if the gains are not verified.
        """
        super().__init__('wiener_pid')
        self._params = declare(self, PARAMETERS)
        self._check_mode = self._params.flag(CHECK_MODE.name)
        subject = subject_from_parameters(self._params.as_dict(),
                                          where='wiener_pid parameters')
        problem = verification_problem(subject.values)
        if problem and not self._check_mode:
            raise UnverifiedGainsError(
                f'{problem}: closed-loop control refused. Run the tuning check on this '
                'person first: `wrist-fes check SUBJECT.yaml` with stim_bridge and '
                'angle_filter running (or the main job, `wrist-fes demo`), then start '
                'wiener_pid with the file it writes')
        model = WienerModel.from_subject(subject)
        controller = WienerPid(WienerPidConfig.from_subject(subject), model)
        guard = Guard(subject['safety.feedback_timeout_s'], subject['safety.angle_max_deg'])
        settings = session_control.settings_from_values(self._params.as_dict(),
                                                        controller.config.pw_max_us)
        session = (session_control.SessionController(controller, model, settings)
                   if settings is not None else None)
        oscillation = OscillationSettings.from_values(subject.values)
        self._loop = ControlLoop(controller, guard, oscillation, session=session)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._pw_pub = topics.publisher(self, topics.PULSE_WIDTH)
        self._state_pub = topics.publisher(self, topics.CONTROLLER_STATE)
        self._diag_pub = topics.publisher(self, topics.DIAGNOSTICS)
        self._fatigue_pub = topics.publisher(self, topics.CONTROLLER_FATIGUE)
        topics.subscription(self, topics.REFERENCE, self._on_reference)
        topics.subscription(self, topics.REFERENCE_PREVIEW, self._on_preview)
        topics.subscription(self, topics.ANGLE, self._on_angle)
        topics.subscription(self, topics.ARMED, self._on_armed)
        self._arm_client: Client = self.create_client(SetBool, topics.ARM.name)
        self.create_timer(CONTROL_PERIOD_S, self._on_timer)
        self.create_timer(1.0, self._publish_diagnostics)
        on_set(self, self._params, self._apply)
        config = controller.config
        g = config.gains
        self.get_logger().info(
            f'wiener_pid for {subject["subject.id"]}: mode {config.mode}, '
            f'kp {g.kp:g}, ki {g.ki:g}, kd {g.kd:g}, '
            f'N {g.n:g}, feedforward {config.feedforward}, offset '
            f'{config.offset_us:g} us, pw_max '
            f'{subject["stimulation.pw_max_us"]:g} us, angle_max '
            f'{subject["safety.angle_max_deg"]:g} deg, feedback timeout '
            f'{subject["safety.feedback_timeout_s"]:g} s; session controller '
            + ('off' if settings is None else
               f'on (ILC {"on" if settings.ilc else "off"}, feedforward lead '
               f'{settings.ff_lead_s:g} s)')
            + '; 0 us until armed and a reference')
        if self._check_mode:
            self.get_logger().warning(
                'check mode: these gains are not verified on the person' +
                (f' ({problem})' if problem else '') + '; for wrist-fes check only, live '
                'gain changes allowed')

    def _apply(self, checked: dict[str, Any], values: NodeParams) -> None:
        """
        Apply live control changes (bumpless); outside check mode refuse them.

        :raises ConfigError: outside check mode, or for a combination the controller
            refuses (e.g. an offset with feedforward on).
        """
        if not self._check_mode:
            raise ConfigError(f'{", ".join(sorted(checked))}: the running gains are the ones '
                              'verified on the person; change them with a new tuning and '
                              'wrist-fes check (live changes only in check mode)')
        self._loop.reconfigure(replace(
            self._loop.controller.config,
            gains=PidGains(values.number('control.kp'), values.number('control.ki'),
                           values.number('control.kd'), values.number('control.n')),
            feedforward=values.flag('control.feedforward'),
            slew_us_per_s=values.number('control.slew_us_per_s'),
            offset_us=values.number('control.offset_us'),
            setpoint_weight=values.number('control.setpoint_weight')))

    # ------------------------------------------------------------------ inputs

    def _now(self) -> float:
        return self._steady.now().nanoseconds * 1e-9

    def _on_reference(self, msg: Float64) -> None:
        notice = self._loop.on_reference(float(msg.data))
        if notice.warning:
            self.get_logger().warning(notice.warning)

    def _on_armed(self, msg: Bool) -> None:
        self._loop.on_armed(bool(msg.data))

    def _on_preview(self, msg) -> None:
        self._loop.on_preview(conversions.preview_from_msg(msg, self._now()))

    def _on_angle(self, msg: Float64) -> None:
        self._publish(self._loop.on_angle(self._now(), float(msg.data)))

    def _on_timer(self) -> None:
        self._publish(self._loop.on_timer(self._now()))

    # ------------------------------------------------------------------ outputs

    def _publish(self, command: Command | None) -> None:
        if command is None:
            return
        self._pw_pub.publish(conversions.float64_msg(command.pulse_width_us))
        self._state_pub.publish(conversions.labelled_array_msg(STATE_FIELDS, command.state))
        if command.session:
            self._fatigue_pub.publish(conversions.labelled_array_msg(SESSION_FIELDS,
                                                                     command.session))
        for note in command.notes:
            self._log(note)
        if command.disarm:
            self._request_disarm(command.reason)

    def _log(self, note: Note) -> None:
        # one call site per severity: rclpy refuses a severity change at one call site
        logger = self.get_logger()
        if note.level is Level.ERROR:
            logger.error(note.text)
        elif note.level is Level.WARN:
            logger.warning(note.text)
        else:
            logger.info(note.text)

    def _request_disarm(self, reason: str) -> None:
        """After a fault (stale or over-limit angle, oscillation), ask the bridge to disarm."""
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

    def _publish_diagnostics(self) -> None:
        status = self._loop.diagnostics(self._now())
        self._diag_pub.publish(conversions.diagnostic_array_msg(
            self.get_clock().now().to_msg(),
            [('wiener_pid: controller', 'stim/pulse_width', DIAGNOSTIC_LEVELS[status.level],
              status.message, status.values)]))


def main(args=None) -> int:
    """Run the wiener_pid node; return its exit code (2: refused at start, nothing sent)."""
    return run_node(WienerPidNode, 'wiener_pid', args, safe_exit=WienerPidNode.publish_zero,
                    realtime_priority=SAFETY_PATH_PRIORITY)


if __name__ == '__main__':
    sys.exit(main())
