# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The ``console`` node: the operator's web page on 127.0.0.1, wired to the graph.

Serves :mod:`wrist_fes.console` (page, WebSocket) on ``host:port`` with a new
token per start and logs the URL to open. Subscribes ``joint_states`` (the
angle and its IMU stamp), ``stim/applied_pulse_width``, ``wrist/reference``,
``stim/armed`` and ``diagnostics``; calls ``stim/stop``, ``stim/arm`` and
``identification/start``; publishes ``wrist/reference`` (deg, checked against
the subject's ``safety.angle_max_deg``); starts and stops its own ``recorder``
process into ``record_dir``. It never publishes
``stim/pulse_width``. The subject in use is read from the controller's
parameters (``controller_node``, 2 s period) and from this node's own subject
parameters if a subject file is given; the lower angle limit of the two wins.
If the page that armed the stimulator loses its connection for more than
``disconnect_timeout_s`` while armed, the node calls ``stim/stop``
(``stop_on_disconnect``, default true). On shutdown it first calls
``stim/stop`` if its page had armed the stimulator.
"""

import math
from pathlib import Path
import sys
import threading
import time
from typing import Any

from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.srv import GetParameters
import rclpy
from rclpy.client import Client
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import parameter_value_to_python
from rclpy.qos import qos_profile_sensor_data
from rclpy.task import Future
from std_msgs.msg import Bool, Float64
from std_srvs.srv import SetBool, Trigger

from wrist_fes.console.access import new_token
from wrist_fes.console.app import ConsoleApp
from wrist_fes.console.recording import recorder_executable, Recording
from wrist_fes.console.server import ConsoleServer
from wrist_fes.errors import ConfigError
from wrist_fes.nodes import conversions
from wrist_fes.nodes.spinning import spin_until_shutdown
from wrist_fes.storage.subject import check_value, SCHEMA, SCHEMA_BY_NAME

# name, default, description (allowed range), check
PARAMETERS = (
    ('host', '127.0.0.1', 'address to listen on (keep 127.0.0.1 unless you know why)',
     lambda v: bool(v)),
    ('port', 8765, 'TCP port of the page (0: any free port; 0 to 65535)',
     lambda v: 0 <= v <= 65535),
    ('rate_hz', 25.0, 'page updates per second, Hz (5 to 60)', lambda v: 5.0 <= v <= 60.0),
    ('stop_on_disconnect', True, 'stop stimulation when the arming page is gone',
     lambda v: True),
    ('disconnect_timeout_s', 1.0, 'allowed absence of the arming page, s (0.2 to 10)',
     lambda v: 0.2 <= v <= 10.0),
    ('controller_node', 'wiener_pid', 'node whose parameters name the subject in use',
     lambda v: bool(v)),
    ('service_timeout_s', 3.0, 'wait this long for a service answer, s (0.5 to 30)',
     lambda v: 0.5 <= v <= 30.0),
    ('record_dir', 'runs', 'folder of the bags recorded from the page (a non-empty path)',
     lambda v: bool(v.strip())),
)
SUBJECT_KEYS = ('subject.id', 'model.structure', 'model.sigmoid_a_deg', 'model.sigmoid_b',
                'model.sigmoid_x0', 'model.linear_b', 'model.linear_f',
                'stimulation.pw_max_us', 'stimulation.amplitude_ma',
                'stimulation.frequency_hz', 'safety.angle_max_deg', 'control.mode',
                'control.kp', 'control.ki', 'control.kd', 'control.offset_us')
SUBJECT_PERIOD_S = 2.0
REFERENCE_HOLD_PERIOD_S = 0.1  # the reference is re-plotted this often (a step line), s


class ConsoleNode(Node):
    """The console's ROS side: the app's backend and its data source."""

    def __init__(self) -> None:
        super().__init__('console')
        p = self._declare_parameters()
        self.p = p
        self._own_subject = self._declare_subject()
        self._controller_subject: dict = {}
        self.app = ConsoleApp(self, p['stop_on_disconnect'], p['disconnect_timeout_s'])
        self.recording = Recording(Path(p['record_dir']).expanduser(),
                                   executable=recorder_executable())
        self._update_subject()
        self._stop_client: Client = self.create_client(Trigger, 'stim/stop')
        self._arm_client: Client = self.create_client(SetBool, 'stim/arm')
        self._ident_client: Client = self.create_client(Trigger, 'identification/start')
        self._params_client: Client = self.create_client(
            GetParameters, f'/{p["controller_node"]}/get_parameters')
        self._params_pending: Future | None = None
        self._reference_pub = self.create_publisher(Float64, 'wrist/reference', 10)
        self._last_reference: float | None = None
        sensor = qos_profile_sensor_data
        self.create_subscription(conversions.JointState, 'joint_states', self._on_joint, sensor)
        self.create_subscription(Float64, 'stim/applied_pulse_width', self._on_pw, sensor)
        self.create_subscription(Float64, 'wrist/reference', self._on_reference, 10)
        self.create_subscription(Bool, 'stim/armed', self._on_armed, 10)
        self.create_subscription(conversions.DiagnosticArray, 'diagnostics',
                                 self._on_diagnostics, 10)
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

    # ------------------------------------------------------------------ parameters

    def _declare_parameters(self) -> dict:
        """
        Declare and check the console's parameters.

        :raises ConfigError: naming the parameter and its allowed range.
        """
        values: dict = {}
        for name, default, text, check in PARAMETERS:
            value: Any = self.declare_parameter(name, default, ParameterDescriptor(
                description=text, read_only=True)).value
            if isinstance(default, float) and isinstance(value, int) \
                    and not isinstance(value, bool):
                value = float(value)
            if type(value) is not type(default) or not check(value):
                raise ConfigError(f'parameter {name}={value!r} is out of range: {text}')
            values[name] = value
        return values

    def _declare_subject(self) -> dict:
        """Declare the subject keys (optional: a --params-file subject fills them)."""
        values = {}
        for key in SCHEMA:
            value = self.declare_parameter(key.name, None, ParameterDescriptor(
                description=f'{key.doc} ({key.unit}); shown on the page',
                dynamic_typing=True, read_only=True)).value
            if value is not None:
                values[key.name] = check_value(key, value, 'console parameters')
        return values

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

    def _on_pw(self, msg: Float64) -> None:
        value = conversions.finite_or_none(msg)
        if value is not None:
            self.app.add_sample('pw', time.time(), value)

    def _on_reference(self, msg: Float64) -> None:
        value = conversions.finite_or_none(msg)
        self._last_reference = value
        if value is not None:
            self.app.add_sample('reference', time.time(), value)

    def _hold_reference(self) -> None:
        if self._last_reference is not None:
            self.app.add_sample('reference', time.time(), self._last_reference)

    def _on_armed(self, msg: Bool) -> None:
        self.app.set_armed(bool(msg.data), time.monotonic())

    def _on_diagnostics(self, msg) -> None:
        now = time.monotonic()
        for status in conversions.statuses_from_diagnostic_array(msg, now):
            self.app.set_status(status)

    def _log(self, level: str, text: str) -> None:
        if level == 'INFO':
            self.get_logger().info(text)
        else:
            self.get_logger().warning(text)

    # ------------------------------------------------------------------ app -> graph

    def _call(self, client, request, timeout_s: float) -> tuple[bool, str]:
        if not client.service_is_ready():
            return False, f'service {client.srv_name} is not available'
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _: done.set())
        if not done.wait(timeout_s):
            return False, f'service {client.srv_name} did not answer within {timeout_s:g} s'
        result = future.result()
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
    """Run the console node; return 2 on a bad parameter."""
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = ConsoleNode()
        spin_until_shutdown(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, ParameterException, OSError) as err:
        print(f'console: error: {err}', file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
