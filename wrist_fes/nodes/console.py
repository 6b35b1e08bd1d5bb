# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The ``console`` node: the operator's web page on 127.0.0.1, wired to the graph.

Serves :mod:`wrist_fes.console` (page, WebSocket) on ``host:port`` with a new
token per start and logs the URL to open. Subscribes ``joint_states`` (the
angle and its IMU stamp), ``stim/applied_pulse_width``, ``wrist/reference``,
``stim/armed``, ``diagnostics``, ``reference_profile/progress`` and
``reference_profile/profile``; calls ``stim/stop``, ``stim/arm`` (retrying only the
bridge's ``NO_WRITER`` refusal, for a few s), ``identification/start``,
``reference_profile/start|pause|stop`` and ``reference_profile/set_parameters``
(its ``profile``); publishes ``wrist/reference`` (deg, checked against
the subject's ``safety.angle_max_deg``, refused while a profile plays); starts and
stops its own ``recorder`` process into ``record_dir``. It never publishes
``stim/pulse_width``. The subject in use is read from the controller's
parameters (``controller_node``, 2 s period) and from this node's own subject
parameters if a subject file is given; the lower angle limit of the two wins.
If the page that armed the stimulator loses its connection for more than
``disconnect_timeout_s`` while armed, the node calls ``stim/stop``
(``stop_on_disconnect``, default true). On shutdown it first calls
``stim/stop`` if its page had armed the stimulator.
"""

from dataclasses import replace
import math
from pathlib import Path
import sys
import threading
import time

from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import GetParameters, SetParameters
import rclpy
from rclpy.client import Client
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.task import Future
from std_srvs.srv import SetBool, Trigger

from wrist_fes.console.access import new_token
from wrist_fes.console.app import ConsoleApp
from wrist_fes.console.recording import recorder_executable, Recording
from wrist_fes.console.server import ConsoleServer
from wrist_fes.errors import ConfigError
from wrist_fes.link.backend import NO_WRITER
from wrist_fes.nodes import conversions, topics
from wrist_fes.nodes.params import declare, ParamSpec
from wrist_fes.nodes.runtime import run_node
from wrist_fes.storage import files
from wrist_fes.storage.subject import check_value, SCHEMA, SCHEMA_BY_NAME

OWN_PARAMETERS = (
    ParamSpec('host', 'str', doc='address to listen on (keep 127.0.0.1 unless you know why)',
              default='127.0.0.1'),
    ParamSpec('port', 'int', 0, 65535, '', 'TCP port of the page (0: any free port)',
              default=8765),
    ParamSpec('rate_hz', 'float', 5.0, 60.0, 'Hz', 'page updates per second', default=25.0),
    ParamSpec('stop_on_disconnect', 'bool',
              doc='stop stimulation when the page that armed it is gone', default=True),
    ParamSpec('disconnect_timeout_s', 'float', 0.2, 10.0, 's',
              'allowed absence of the arming page', default=1.0),
    ParamSpec('controller_node', 'str', doc='node whose parameters name the subject in use',
              default='wiener_pid'),
    ParamSpec('service_timeout_s', 'float', 0.5, 30.0, 's',
              'wait this long for a service answer', default=3.0),
    ParamSpec('record_dir', 'str', doc="folder of the bags recorded from the page ('': "
              'the data folder, $WRIST_FES_RUNS, else $ROS_HOME/wrist_fes/runs, else '
              '~/.ros/wrist_fes/runs)', default='', pattern=r'.*'),
)
# The subject file's keys, all optional here and without defaults: a key is shown only if
# a subject file (--params-file) gave it.
SUBJECT_PARAMETERS = tuple(replace(key, required=False, default=None, live=False)
                           for key in SCHEMA)
PARAMETERS = OWN_PARAMETERS + SUBJECT_PARAMETERS
SUBJECT_KEYS = ('subject.id', 'model.structure', 'model.sigmoid_a_deg', 'model.sigmoid_b',
                'model.sigmoid_x0', 'model.linear_b', 'model.linear_f',
                'stimulation.pw_max_us', 'stimulation.amplitude_ma',
                'stimulation.frequency_hz', 'safety.angle_max_deg', 'control.mode',
                'control.kp', 'control.ki', 'control.kd', 'control.offset_us')
SUBJECT_PERIOD_S = 2.0
PROFILE_NODE = 'reference_profile'  # the node whose services topics.PROFILE_* name
REFERENCE_HOLD_PERIOD_S = 0.1  # the reference is re-plotted this often (a step line), s


class ConsoleNode(Node):
    """The console's ROS side: the app's backend and its data source."""

    def __init__(self) -> None:
        super().__init__('console')
        params = declare(self, PARAMETERS)
        self.p = {spec.name: params[spec.name] for spec in OWN_PARAMETERS}
        p = self.p
        self._own_subject = {spec.name: params[spec.name] for spec in SUBJECT_PARAMETERS
                             if params[spec.name] is not None}
        self._controller_subject: dict = {}
        self.app = ConsoleApp(self, p['stop_on_disconnect'], p['disconnect_timeout_s'],
                              no_writer=NO_WRITER)
        self._bad_profile_messages = 0
        record_dir = Path(p['record_dir']).expanduser() if p['record_dir'] else files.runs_dir()
        self.recording = Recording(record_dir, executable=recorder_executable())
        self._update_subject()
        self._stop_client: Client = self.create_client(topics.STOP.srv_type, topics.STOP.name)
        self._arm_client: Client = self.create_client(topics.ARM.srv_type, topics.ARM.name)
        self._ident_client: Client = self.create_client(topics.IDENTIFICATION_START.srv_type,
                                                        topics.IDENTIFICATION_START.name)
        self._params_client: Client = self.create_client(
            GetParameters, f'/{p["controller_node"]}/get_parameters')
        self._params_pending: Future | None = None
        self._profile_clients: dict[str, Client] = {
            service.name.rsplit('/', 1)[1]: self.create_client(service.srv_type, service.name)
            for service in (topics.PROFILE_START, topics.PROFILE_PAUSE, topics.PROFILE_STOP)}
        self._profile_params: Client = self.create_client(
            SetParameters, f'/{PROFILE_NODE}/set_parameters')
        self._reference_pub = topics.publisher(self, topics.REFERENCE)
        self._last_reference: float | None = None
        topics.subscription(self, topics.JOINT_STATES, self._on_joint)
        topics.subscription(self, topics.APPLIED_PULSE_WIDTH, self._on_pw)
        topics.subscription(self, topics.REFERENCE, self._on_reference)
        topics.subscription(self, topics.ARMED, self._on_armed)
        topics.subscription(self, topics.DIAGNOSTICS, self._on_diagnostics)
        topics.subscription(self, topics.PROFILE_PROGRESS, self._on_profile_progress)
        topics.subscription(self, topics.PROFILE, self._on_profile)
        self.create_timer(SUBJECT_PERIOD_S, self._ask_controller)
        self.create_timer(REFERENCE_HOLD_PERIOD_S, self._hold_reference)
        self.create_timer(1.0, self._show_recording)
        self.server = ConsoleServer(self.app, new_token(), p['host'], p['port'],
                                    self._log, p['rate_hz'])
        self.server.start()
        self.get_logger().info(
            f'console: open {self.server.url} (this token is new at every start; '
            f'stop on lost page: {"on" if p["stop_on_disconnect"] else "OFF"}, '
            f'{p["disconnect_timeout_s"]:g} s)')

    # ------------------------------------------------------------------ subject

    def _update_subject(self) -> None:
        merged = {**self._own_subject, **self._controller_subject}
        found = [v.get('safety.angle_max_deg') for v in (self._own_subject,
                                                         self._controller_subject)]
        limits = [float(v) for v in found if isinstance(v, (int, float)) and math.isfinite(v)]
        shown = {k: merged[k] for k in SUBJECT_KEYS if k in merged}
        shown['source'] = ('controller ' + self.p['controller_node']
                           if self._controller_subject else
                           'subject file' if self._own_subject else 'none')
        self.app.set_subject(shown, min(limits) if limits else None)

    def _ask_controller(self) -> None:
        if self._params_pending is not None or not self._params_client.service_is_ready():
            if not self._params_client.service_is_ready() and self._controller_subject:
                self._controller_subject = {}
                self._update_subject()
            return
        future = self._params_client.call_async(GetParameters.Request(names=list(SUBJECT_KEYS)))
        self._params_pending = future
        future.add_done_callback(self._on_controller_parameters)

    def _on_controller_parameters(self, future) -> None:
        self._params_pending = None
        result = future.result()
        if result is None:
            return
        values = {}
        for name, value in zip(SUBJECT_KEYS, result.values):
            python = parameter_value_to_python(value)
            if python is None:
                continue
            try:
                values[name] = check_value(SCHEMA_BY_NAME[name], python, 'controller')
            except ConfigError:
                continue
        self._controller_subject = values
        self._update_subject()

    # ------------------------------------------------------------------ graph -> app

    def _on_joint(self, msg) -> None:
        if not msg.position:
            return
        angle = math.degrees(float(msg.position[0]))
        if math.isfinite(angle):
            self.app.add_sample('angle', time.time(), angle)
            self.app.set_angle_stamp(conversions.seconds_from_stamp(msg.header.stamp))

    def _on_pw(self, msg) -> None:
        value = conversions.finite_or_none(msg)
        if value is not None:
            self.app.add_sample('pw', time.time(), value)

    def _on_reference(self, msg) -> None:
        value = conversions.finite_or_none(msg)
        self._last_reference = value
        if value is not None:
            self.app.add_sample('reference', time.time(), value)

    def _hold_reference(self) -> None:
        if self._last_reference is not None:
            self.app.add_sample('reference', time.time(), self._last_reference)

    def _on_armed(self, msg) -> None:
        self.app.set_armed(bool(msg.data), time.monotonic())

    def _on_diagnostics(self, msg) -> None:
        now = time.monotonic()
        for status in conversions.statuses_from_diagnostic_array(msg, now):
            self.app.set_status(status)

    def _on_profile_progress(self, msg) -> None:
        self._profile_message(self.app.set_profile_progress, conversions.labelled_values(msg))

    def _on_profile(self, msg) -> None:
        self._profile_message(self.app.set_profile_info, str(msg.data))

    def _profile_message(self, record, value) -> None:
        try:
            record(value, time.monotonic())
        except ValueError as err:
            self._bad_profile_messages += 1
            if self._bad_profile_messages <= 3:  # a few, not one per message at 10 Hz
                self.get_logger().warning(f'ignored: {err}')

    def _log(self, level: str, text: str) -> None:
        if level == 'INFO':
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)

    # ------------------------------------------------------------------ app -> graph

    def _answer(self, client, request, timeout_s: float):
        """Call a service; return its response, or the reason there is none (a str)."""
        if not client.service_is_ready():
            return f'service {client.srv_name} is not available'
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout_s):
            return f'service {client.srv_name} did not answer within {timeout_s:g} s'
        result = future.result()
        return result if result is not None else f'service {client.srv_name} gave no answer'

    def _call(self, client, request, timeout_s: float) -> tuple[bool, str]:
        result = self._answer(client, request, timeout_s)
        if isinstance(result, str):
            return False, result
        return bool(result.success), str(result.message)

    def stop(self) -> tuple[bool, str]:
        """Call the stim/stop service (the stop latches until stim/arm)."""
        ok, text = self._call(self._stop_client, Trigger.Request(), self.p['service_timeout_s'])
        self.get_logger().warning(f'STOP from the console: {text}')
        return ok, text

    def arm(self, on: bool) -> tuple[bool, str]:
        """Call stim/arm."""
        ok, text = self._call(self._arm_client, SetBool.Request(data=on),
                              self.p['service_timeout_s'])
        self.get_logger().info(f'stim/arm {on} from the console: {text}')
        return ok, text

    def reference(self, angle_deg: float) -> None:
        """Publish the angle to hold, in deg, on wrist/reference: the app checked it."""
        self._reference_pub.publish(conversions.float64_msg(angle_deg))

    def start_identification(self) -> tuple[bool, str]:
        """Call identification/start."""
        if not self._ident_client.service_is_ready():
            return False, ('no identification node waits for identification/start: start one '
                           'with `ros2 run wrist_fes identification --ros-args -p '
                           'autostart:=false` (no controller may run at the same time)')
        return self._call(self._ident_client, Trigger.Request(), self.p['service_timeout_s'])

    def load_profile(self, text: str) -> tuple[bool, str]:
        """Set reference_profile's live ``profile`` parameter; return (accepted, its reason)."""
        value = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=text)
        result = self._answer(self._profile_params, SetParameters.Request(
            parameters=[Parameter(name='profile', value=value)]), self.p['service_timeout_s'])
        if isinstance(result, str):
            return False, result
        if not result.results:
            return False, f'{PROFILE_NODE}/set_parameters answered with no result'
        ok, reason = bool(result.results[0].successful), str(result.results[0].reason)
        self.get_logger().info(f'profile from the console: {"accepted" if ok else reason}')
        return ok, reason

    def profile(self, action: str) -> tuple[bool, str]:
        """Call reference_profile/start, /pause or /stop."""
        ok, text = self._call(self._profile_clients[action], Trigger.Request(),
                              self.p['service_timeout_s'])
        self.get_logger().info(f'{PROFILE_NODE}/{action} from the console: {text}')
        return ok, text

    def record(self, on: bool) -> tuple[bool, str]:
        """Start or stop this console's recorder (a ``recorder`` process)."""
        ok, text = self.recording.start() if on else self.recording.stop()
        self._show_recording()
        self.get_logger().info(f'record {on} from the console: {text}')
        return ok, text

    def _show_recording(self) -> None:
        running = self.recording.running
        self.app.set_own_recording(str(self.recording.path) if running else None)

    def shutdown(self) -> None:
        """Stop stimulation first if this console's page armed it; close server, recorder."""
        if self.app.watch.owner is not None and self.app.armed:
            if self._stop_client.service_is_ready():
                future = self._stop_client.call_async(Trigger.Request())
                rclpy.spin_until_future_complete(self, future, timeout_sec=1.0)
        self.server.close()
        if self.recording.running:
            self.recording.stop()


def main(args=None) -> int:
    """Run the console node; return its exit code (wrist_fes.nodes.runtime)."""
    return run_node(ConsoleNode, 'console', args, safe_exit=ConsoleNode.shutdown)


if __name__ == '__main__':
    sys.exit(main())
