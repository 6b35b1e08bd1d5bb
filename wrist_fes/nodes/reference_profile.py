# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The ``reference_profile`` node: plays a reference profile on ``wrist/reference``.

``ros2 run wrist_fes reference_profile --ros-args --params-file <subject>.yaml
-p profile:='{"kind": "sine", "offset_deg": 30, "amplitude_deg": 12, "frequency_hz":
0.25, "duration_s": 32}'``

The profile (JSON, :mod:`wrist_fes.control.profiles`) is checked when it is set
(at start or with ``ros2 param set``): a bad profile is refused with the reason
before anything moves, and every value is clamped to [0, ``safety.angle_max_deg``]
with a warning. :class:`~wrist_fes.control.player.ProfilePlayer` plays it; this
file only wires it to ROS.

Topics: publishes ``wrist/reference`` (std_msgs/Float64, deg) at the control rate
(50 Hz) while running or paused (paused: the value holds), and one 0 deg at the
end or on stop; ``wrist/reference_preview`` (std_msgs/Float64MultiArray, the
same sample and the next ``preview_s`` of the profile with its repetition:
:func:`wrist_fes.nodes.conversions.preview_msg`) with each reference;
``reference_profile/progress`` (std_msgs/Float64MultiArray labelled
:data:`PROGRESS_FIELDS`) at 10 Hz and on every change; ``reference_profile/profile``
(std_msgs/String, JSON: the profile, its key, duration, sections and clamp
warning) when loaded and at 1 Hz; ``diagnostics`` at 1 Hz. Subscribes ``stim/armed``:
a disarm while running pauses the profile. Services (std_srvs/Trigger):
``reference_profile/start`` (start, or resume when paused), ``reference_profile/pause``,
``reference_profile/stop``. ``wrist/reference`` stays the controller's one input:
``ros2 topic pub`` keeps working while this node is idle.

Parameters: ``profile`` (string, live; refused while a profile runs or is paused),
``safety.angle_max_deg`` (deg, read-only, from the subject file; required),
``profile_file`` (a JSON file read at start instead of ``profile``: a JSON object
is awkward to quote in ``-p``), ``profile_dir`` (folder of relative CSV paths),
``preview_s`` (s, 0.02 to 2),
``autostart`` (start once the profile is loaded). A bad value or profile at start
exits with code 2 (:mod:`wrist_fes.nodes.runtime`). Shutdown publishes 0 deg. The
node asks for SCHED_FIFO priority 5 (``realtime_priority``), below the bridge, the
filter and the controller (10): a late reference costs tracking, a late 0 us costs safety.
"""

import sys
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from std_msgs.msg import Bool, String
from std_srvs.srv import Trigger

from wrist_fes.control.player import PlayerState, ProfilePlayer, Tick
from wrist_fes.control.profiles import check_profile, parse_profile
from wrist_fes.errors import ConfigError, ProfileError
from wrist_fes.hardware import CONTROL_PERIOD_S
from wrist_fes.nodes import conversions, topics
from wrist_fes.nodes.params import declare, NodeParams, on_set, ParamSpec
from wrist_fes.nodes.runtime import run_node
from wrist_fes.storage.subject import SCHEMA_BY_NAME

PROGRESS_FIELDS = ('state', 'elapsed_s', 'duration_s', 'section', 'repetition', 'repetitions',
                   'reference_deg')
PROGRESS_EVERY = 5  # ticks: 10 Hz
PROFILE_PRIORITY = 5  # SCHED_FIFO below the safety path (10): a late reference, not a late stop
ANY_TEXT = r'(?s).*'  # the empty string allowed
PARAMETERS = (
    SCHEMA_BY_NAME['safety.angle_max_deg'],
    ParamSpec('profile', 'str', doc='the profile as JSON (kind step, ramp, sine, minjerk, '
              'csv, samples, sequence, repeat); refused while a profile runs', default='',
              pattern=ANY_TEXT, live=True),
    ParamSpec('profile_file', 'str', doc='a JSON file holding the profile (read at start)',
              default='', pattern=ANY_TEXT),
    ParamSpec('profile_dir', 'str', doc='folder that relative csv paths are read from',
              default='.'),
    ParamSpec('preview_s', 'float', 0.02, 2.0, 's', 'how far ahead each preview reaches',
              default=0.5),
    ParamSpec('autostart', 'bool', doc='start as soon as a profile is loaded', default=False),
)


class ReferenceProfileNode(Node):
    """Publishes a checked profile on ``wrist/reference`` (see the module docstring)."""

    def __init__(self) -> None:
        """
        Declare and check the parameters; load the profile if one is given.

        :raises ConfigError: naming the bad parameter and its allowed range.
        """
        super().__init__('reference_profile')
        params = declare(self, PARAMETERS)
        self.angle_max_deg = params.number('safety.angle_max_deg')
        self.profile_dir = params.text('profile_dir')
        self.autostart = params.flag('autostart')
        preview_s = params.number('preview_s')
        self.player = ProfilePlayer(int(round(preview_s / CONTROL_PERIOD_S)) + 1)
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._ticks = 0
        self._last_state = self.player.state
        self._last_tick: Tick | None = None
        self._armed: bool | None = None
        self._info = ''
        self._reference_pub = topics.publisher(self, topics.REFERENCE)
        self._preview_pub = topics.publisher(self, topics.REFERENCE_PREVIEW)
        self._progress_pub = topics.publisher(self, topics.PROFILE_PROGRESS)
        self._profile_pub = topics.publisher(self, topics.PROFILE)
        self._diag_pub = topics.publisher(self, topics.DIAGNOSTICS)
        topics.subscription(self, topics.ARMED, self._on_armed)
        self.create_service(Trigger, topics.PROFILE_START.name, self._on_start)
        self.create_service(Trigger, topics.PROFILE_PAUSE.name, self._on_pause)
        self.create_service(Trigger, topics.PROFILE_STOP.name, self._on_stop)
        text = self._initial_text(params)
        if text:
            self._load(text)  # a bad profile raises ProfileError: exit 2
        on_set(self, params, self._apply_parameters)
        self.create_timer(CONTROL_PERIOD_S, self._on_timer)
        self.create_timer(1.0, self._on_second)
        self.get_logger().info(
            f'reference_profile: angle_max {self.angle_max_deg:g} deg, preview '
            f'{preview_s:g} s; ' + ('profile loaded' if text else 'no profile yet')
            + ('; autostart' if self.autostart and text else ''))
        if self.autostart and text:
            self.get_logger().info(self.player.start(self._now()))

    @staticmethod
    def _initial_text(params: NodeParams) -> str:
        text, path = params.text('profile'), params.text('profile_file')
        if path and text:
            raise ConfigError('parameters profile and profile_file are both set: give one')
        return _read(path) if path else text

    # ------------------------------------------------------------------ profile

    def _now(self) -> float:
        return self._steady.now().nanoseconds * 1e-9

    def _load(self, text: str) -> str:
        checked = check_profile(parse_profile(text, self.profile_dir), self.angle_max_deg)
        self.player.load(checked)
        if checked.warning:
            self.get_logger().warning(checked.warning)
        profile = checked.profile
        self._info = conversions.profile_info_json(checked)
        self._profile_pub.publish(String(data=self._info))
        summary = (f'profile {profile.kind} loaded: {checked.duration_s:.2f} s, peak '
                   f'{checked.peak_deg:.1f} deg, {self.player.repetitions} repetition(s)')
        self.get_logger().info(summary)
        return summary

    def _apply_parameters(self, checked: dict[str, Any], candidate: NodeParams) -> None:
        """Load a new profile (ConfigError refuses the change, naming why)."""
        if 'profile' in checked:
            try:
                self._load(str(checked['profile']))
            except ProfileError as err:
                self.get_logger().error(f'profile refused: {err}')
                raise

    # ------------------------------------------------------------------ services

    def _answer(self, response: Trigger.Response, action) -> Trigger.Response:
        try:
            message = action(self._now())
            response.success = True
        except ProfileError as err:
            message = str(err)
            response.success = False
        response.message = message
        self.get_logger().info(message)
        return response

    def _on_start(self, request: Trigger.Request, response: Trigger.Response):
        return self._answer(response, self.player.start)

    def _on_pause(self, request: Trigger.Request, response: Trigger.Response):
        return self._answer(response, self.player.pause)

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response):
        return self._answer(response, self.player.stop)

    def _on_armed(self, msg: Bool) -> None:
        armed = bool(msg.data)
        if not armed:  # every 'not armed' (2 Hz): also a run started before an arm was seen
            note = self.player.disarmed(self._now())
            if note:
                self.get_logger().warning(note)
        self._armed = armed

    # ------------------------------------------------------------------ timers

    def _on_timer(self) -> None:
        tick = self.player.tick(self._now())
        self._last_tick = tick
        if tick.publish:
            self._preview_pub.publish(conversions.preview_msg(tick.lookahead, CONTROL_PERIOD_S))
            self._reference_pub.publish(conversions.float64_msg(tick.reference_deg))
        self._ticks += 1
        changed = tick.state != self._last_state
        if changed:
            self.get_logger().info(f'profile {tick.state.name.lower()} at '
                                   f'{tick.elapsed_s:.2f} s')
            self._last_state = tick.state
        if changed or (tick.state != PlayerState.IDLE and self._ticks % PROGRESS_EVERY == 0):
            self._publish_progress(tick)

    def _publish_progress(self, tick: Tick) -> None:
        checked = self.player.checked
        duration = checked.duration_s if checked is not None else 0.0
        self._progress_pub.publish(conversions.labelled_array_msg(PROGRESS_FIELDS, (
            float(tick.state.value), tick.elapsed_s, duration, float(tick.section),
            float(tick.repetition), float(self.player.repetitions), tick.reference_deg)))

    def _on_second(self) -> None:
        if self._info:
            self._profile_pub.publish(String(data=self._info))
        tick = self._last_tick
        state = self.player.state
        values: dict[str, Any] = {'state': state.name.lower(),
                                  'angle_max_deg': self.angle_max_deg,
                                  'repetitions': self.player.repetitions}
        if tick is not None:
            values.update(elapsed_s=f'{tick.elapsed_s:.2f}',
                          reference_deg=f'{tick.reference_deg:.2f}',
                          repetition=tick.repetition)
        level = 'OK' if state != PlayerState.PAUSED else 'WARN'
        self._diag_pub.publish(conversions.diagnostic_array_msg(
            self.get_clock().now().to_msg(),
            [('reference_profile: player', topics.REFERENCE.name, level,
              f'profile {state.name.lower()}', values)]))

    def publish_zero(self) -> None:
        """Publish a 0 deg reference (shutdown path) if a profile was playing."""
        if self.player.state in (PlayerState.RUNNING, PlayerState.PAUSED):
            try:
                self._reference_pub.publish(conversions.float64_msg(0.0))
            except Exception:  # noqa: B902 - the context may be gone already
                pass


def _read(path: str) -> str:
    """Return the text of a profile file (ProfileError naming it if unreadable)."""
    try:
        with open(path, encoding='utf-8') as handle:
            return handle.read()
    except (OSError, UnicodeDecodeError) as err:
        raise ProfileError(f'profile_file {path}: cannot be read: {err}') from None


def main(args=None) -> int:
    """Run the reference_profile node; return its exit code (wrist_fes.nodes.runtime)."""
    return run_node(ReferenceProfileNode, 'reference_profile', args,
                    safe_exit=ReferenceProfileNode.publish_zero,
                    realtime_priority=PROFILE_PRIORITY)


if __name__ == '__main__':
    sys.exit(main())
