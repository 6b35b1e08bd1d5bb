# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The ``identification`` node: wiring of :class:`wrist_fes.identification.session.RampSession`.

The session (pure, time-injected) decides everything: the paper's ramp trials
(:func:`wrist_fes.identification.ramp.ramp_profile` on ``stim/pulse_width``, one value
per tick at ``rate_hz``), then the excitation block (``excitation_trials`` trials of
pulse-width steps between levels the ramps showed, :mod:`wrist_fes.identification.excitation`),
the per-trial checks (lost ``wrist/angle``, an unrequested ``stim/armed`` false, electrode
off), progress, and the abort policy (0 us and disarm first, then close the files,
then log why). This node feeds it the clock, ``wrist/angle``, ``stim/armed``, the
bridge's service readiness and the answers to ``stim/arm``, and carries out its actions:
publish, call services, write the session bag
(:class:`wrist_fes.storage.bag_writer.BagWriter`: commanded pulse width with its send
time, ``stim/applied_pulse_width``, ``wrist/angle``, ``imu/data_raw``, ``stim/armed``;
one part per trial, labelled ``trial k`` or ``excitation k``), and at the end fit the
model (:func:`wrist_fes.identification.pipeline.fit_bags`) into
``<output_dir>/<session>/<subject_id>.yaml``.

Exit code: 0 done (or stopped before any trial), 1 aborted, 2 bad parameter or output
folder, 3 fit failed (:class:`wrist_fes.identification.session.Outcome`).
"""

from datetime import datetime
import json
import math
from pathlib import Path
import re
import signal
import sys
import time
from typing import Any, Callable

from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from rclpy.serialization import deserialize_message
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from sensor_msgs.msg import Imu
from std_msgs.msg import Bool, Float64
from std_srvs.srv import SetBool, Trigger

from wrist_fes.errors import BagError, ConfigError, WristFesError
from wrist_fes.identification import session as ids
from wrist_fes.identification.pipeline import fit_bags
from wrist_fes.storage import bag_format, bag_messages, bag_reader, bag_writer, files

RECORDED = (('stim/pulse_width', bag_format.FLOAT64),
            ('stim/applied_pulse_width', bag_format.FLOAT64),
            ('wrist/angle', bag_format.FLOAT64), ('imu/data_raw', bag_format.IMU),
            ('stim/armed', bag_format.BOOL))
SESSION_KEYS = ('trials', 'rest_s', 'baseline_s', 'peak_us', 'step_us', 'rate_hz', 'autostart',
                'feedback_timeout_s', 'arm_timeout_s', 'wait_timeout_s', 'exit_when_done',
                'fit', 'excitation_trials', 'excitation_s', 'excitation_low',
                'excitation_high', 'seed')

# name, default, description, check(value) -> True if allowed, allowed range in words
PARAMETERS: tuple[tuple[str, object, str, Callable[[Any], bool], str], ...] = (
    ('trials', 10, 'number of ramp trials', lambda v: 1 <= v <= 100, '1 to 100'),
    ('rest_s', 30.0, 'rest between trials, s', lambda v: 0.0 <= v <= 600.0, '0 to 600 s'),
    ('baseline_s', 1.0, 'recorded rest (0 us, disarmed) before and after each ramp, s',
     lambda v: 0.0 <= v <= 10.0, '0 to 10 s'),
    ('peak_us', 350.0, 'ramp peak pulse width, us', lambda v: 0.0 < v <= 350.0,
     'above 0 up to 350 us'),
    ('step_us', 1.0, 'ramp step per stimulation pulse, us', lambda v: 0.0 < v <= 350.0,
     'above 0 up to peak_us'),
    ('rate_hz', 50.0, 'ramp steps per second (the stimulation rate), Hz',
     lambda v: 1.0 <= v <= 100.0, '1 to 100 Hz'),
    ('autostart', True, 'start on launch (false: wait for identification/start)',
     lambda v: True, 'true or false'),
    ('output_dir', 'runs/identification', 'folder of the session folders',
     lambda v: bool(v.strip()), 'a non-empty path'),
    ('subject_id', 'subject', 'subject code (no names): parameter file <subject_id>.yaml',
     lambda v: re.fullmatch(r'[A-Za-z0-9_.-]{1,64}', v) is not None,
     '1 to 64 of A-Z a-z 0-9 _ . -'),
    ('min_free_mb', 100, 'free space needed in output_dir before stimulating, MB',
     lambda v: 0 <= v <= 10**7, '0 to 10000000 MB'),
    ('feedback_timeout_s', 0.5, 'abort if no wrist/angle for this long during a trial, s',
     lambda v: 0.02 <= v <= 10.0, '0.02 to 10 s'),
    ('arm_timeout_s', 2.0, 'wait this long for stim/arm to answer, s',
     lambda v: 0.1 <= v <= 30.0, '0.1 to 30 s'),
    ('wait_timeout_s', 60.0, 'wait this long for the bridge services and the first angle, s',
     lambda v: 1.0 <= v <= 3600.0, '1 to 3600 s'),
    ('exit_when_done', True, 'exit after the session and the fit (code 0 if done)',
     lambda v: True, 'true or false'),
    ('seed', 0, 'random seed of the fit (train/validation splits)', lambda v: v >= 0, '>= 0'),
    ('fit', True, 'fit the model at the end (identification.pipeline.fit_bags)', lambda v: True,
     'true or false'),
    ('excitation_trials', 2, 'excitation trials after the ramps (steps; 0: none)',
     lambda v: 0 <= v <= 10, '0 to 10'),
    ('excitation_s', 6.0, 'length of one excitation trial, s', lambda v: 1.0 <= v <= 60.0,
     '1 to 60 s'),
    ('excitation_low', 0.2, 'lowest step level, fraction of the ramp span pw_thresh -> pw_sat',
     lambda v: 0.0 <= v < 1.0, '0 to below 1, below excitation_high'),
    ('excitation_high', 0.6, 'highest step level, fraction of pw_thresh -> pw_sat',
     lambda v: 0.0 < v <= 1.0, 'above excitation_low up to 1'),
)


class Identification(Node):
    """Feeds the session its inputs and carries out its actions."""

    def __init__(self) -> None:
        super().__init__('identification')
        p = self._declare_parameters()
        self.p = p
        self.output_dir = Path(p['output_dir']).expanduser()
        files.check_writable(self.output_dir, int(p['min_free_mb']) * 1_000_000)
        self.session_dir = self._new_session_dir(p['subject_id'])
        self.bag_path = self.session_dir / 'bag'
        self.session = ids.RampSession(ids.SessionConfig(
            **{k: p[k] for k in SESSION_KEYS}, where=str(self.session_dir),
            bag=str(self.bag_path)), time.monotonic())
        self.done: Future = Future()
        self.writer: bag_writer.BagWriter | None = None
        self.pub: Any = self.create_publisher(Float64, 'stim/pulse_width', 10)
        self.arm_client = self.create_client(SetBool, 'stim/arm')
        self.stop_client = self.create_client(Trigger, 'stim/stop')
        sensor = qos_profile_sensor_data
        self.create_subscription(Float64, 'wrist/angle', self._on_angle, sensor, raw=True)
        self.create_subscription(Float64, 'stim/applied_pulse_width',
                                 self._recorder('stim/applied_pulse_width'), sensor, raw=True)
        self.create_subscription(Imu, 'imu/data_raw',
                                 self._recorder('imu/data_raw'), sensor, raw=True)
        self.create_subscription(Bool, 'stim/armed', self._on_armed, 10, raw=True)
        self.create_service(Trigger, 'identification/start', self._on_start)
        self.create_service(Trigger, 'identification/stop', self._on_stop)
        self.create_timer(self.session.tick_s, self._tick)
        excite = (f'; then {p["excitation_trials"]} excitation trial(s) of '
                  f'{p["excitation_s"]:g} s' if p['excitation_trials'] else '')
        self.get_logger().info(
            f'identification: {p["trials"]} trials of 0 -> {p["peak_us"]:g} -> 0 us in '
            f'{p["step_us"]:g} us steps at {p["rate_hz"]:g} Hz ({self.session.ramp_s:.1f} s '
            f'each), rest {p["rest_s"]:g} s{excite}; session folder {self.session_dir}; '
            + ('starts when the bridge is up' if p['autostart']
               else 'waiting for identification/start'))

    # ------------------------------------------------------------------ parameters

    def _declare_parameters(self) -> dict:
        """
        Declare and check every parameter.

        :raises ConfigError: naming the parameter and its allowed range.
        """
        values = {}
        for name, default, text, check, allowed in PARAMETERS:
            value = self.declare_parameter(
                name, default, ParameterDescriptor(description=f'{text} ({allowed})',
                                                   read_only=True)).value
            if isinstance(default, float) and isinstance(value, int) \
                    and not isinstance(value, bool):
                value = float(value)
            if type(value) is not type(default) or (
                    isinstance(value, float) and not math.isfinite(value)) or not check(value):
                raise ConfigError(f'parameter {name}={value!r} is out of range: '
                                  f'allowed {allowed}')
            values[name] = value
        if values['step_us'] > values['peak_us']:
            raise ConfigError(f'parameter step_us={values["step_us"]!r} is out of range: '
                              f'allowed above 0 up to peak_us={values["peak_us"]!r} us')
        if values['excitation_low'] >= values['excitation_high']:
            raise ConfigError(f'parameter excitation_low={values["excitation_low"]!r} is out '
                              'of range: allowed below excitation_high='
                              f'{values["excitation_high"]!r}')
        return values

    def _new_session_dir(self, subject_id: str) -> Path:
        """Return a session folder path that does not exist yet: <subject>_<date_time>."""
        base = f'{subject_id}_{datetime.now().strftime("%Y%m%d_%H%M%S")}'
        candidate, n = self.output_dir / base, 1
        while candidate.exists():
            n += 1
            candidate = self.output_dir / f'{base}_{n}'
        return candidate

    # ------------------------------------------------------------------ inputs

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _record(self, topic: str, data: Any) -> None:
        if self.writer is None or not self.writer.part_open:
            return
        try:
            self.writer.write(topic, self._now_ns(), data)
        except BagError as err:
            self.session.request_abort(f'cannot write the session bag: {err}')

    def _recorder(self, topic: str) -> Callable[[bytes], None]:
        return lambda raw: self._record(topic, raw)

    def _on_angle(self, raw: bytes) -> None:
        value = bag_reader.float64_from_cdr(raw)
        if value is None:
            value = float(deserialize_message(raw, Float64).data)
        self._record('wrist/angle', raw)
        self.session.on_angle(time.monotonic(), value)

    def _on_armed(self, raw: bytes) -> None:
        self._record('stim/armed', raw)
        self.session.on_armed(time.monotonic(), bool(deserialize_message(raw, Bool).data))

    def _on_start(self, request: Trigger.Request, response: Trigger.Response):
        response.success, response.message = self.session.request_start()
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response):
        self.session.request_abort('identification/stop was called')
        response.success, response.message = True, 'stopping: 0 us and disarm'
        return response

    def _bridge(self) -> ids.Bridge:
        return ids.Bridge(self.arm_client.service_is_ready(),
                          self.stop_client.service_is_ready())

    def _tick(self) -> None:
        self._apply(self.session.tick(time.monotonic(), self._bridge()))

    # ------------------------------------------------------------------ actions

    def _apply(self, actions: list) -> None:
        """Carry out the session's actions in order (results go back to the session)."""
        for action in actions:
            handler = self._HANDLERS.get(type(action))
            assert handler is not None, f'no handler for {action!r}'
            handler(self, action)

    def _do_send(self, action: ids.Send) -> None:
        """Publish a pulse width (us) and record it with its send time."""
        if self.pub is None:
            return
        self.pub.publish(Float64(data=float(action.pw_us)))
        self._record('stim/pulse_width', bag_messages.float64(action.pw_us))

    def _do_arm(self, action: ids.Arm) -> None:
        future = self.arm_client.call_async(SetBool.Request(data=action.on))

        def answered(done: Future) -> None:
            result = done.result()
            ok = None if result is None else bool(result.success)
            message = '' if result is None else result.message
            self._apply(self.session.on_arm_answer(time.monotonic(), action.request, ok,
                                                   message))
        future.add_done_callback(answered)

    def _do_stop(self, action: ids.Stop) -> None:
        if self.stop_client.service_is_ready():
            self.stop_client.call_async(Trigger.Request())

    def _do_disarm_now(self, action: ids.DisarmNow) -> None:
        """On the way out: disarm with a bounded wait; stim/stop if that fails."""
        disarmed = False
        if self.arm_client.service_is_ready():
            future = self.arm_client.call_async(SetBool.Request(data=False))
            rclpy.spin_until_future_complete(self, future, timeout_sec=self.p['arm_timeout_s'])
            disarmed = future.done() and future.result() is not None \
                and future.result().success
        if not disarmed:
            self._do_stop(ids.Stop())

    def _do_open_bag(self, action: ids.OpenBag) -> None:
        try:
            self.writer = bag_writer.BagWriter(self.bag_path, custom_data={
                'wrist_fes.session': json.dumps(
                    {k: self.p[k] for k in ('subject_id', 'trials', 'peak_us', 'step_us',
                                            'rate_hz', 'baseline_s', 'rest_s',
                                            'excitation_trials', 'excitation_s',
                                            'excitation_low', 'excitation_high')})})
            for topic, msgtype in RECORDED:
                self.writer.add_topic(topic, msgtype)
        except BagError as err:
            self._apply(self.session.bag_opened(time.monotonic(), str(err)))
            return
        self._apply(self.session.bag_opened(time.monotonic()))

    def _do_open_part(self, action: ids.OpenPart) -> None:
        assert self.writer is not None
        try:
            files.check_writable(self.session_dir, int(self.p['min_free_mb']) * 1_000_000)
            self.writer.open_part()
        except BagError as err:
            self._apply(self.session.part_opened(time.monotonic(), str(err)))
            return
        self._apply(self.session.part_opened(time.monotonic()))

    def _do_close_part(self, action: ids.ClosePart) -> None:
        if self.writer is None or not self.writer.part_open:
            return
        try:
            part = self.writer.close_part(action.label, excluded=action.excluded,
                                          reason=action.reason)
        except BagError as err:
            self._apply(self.session.part_closed(time.monotonic(), error=str(err)))
            return
        self._apply(self.session.part_closed(time.monotonic(), part.file, part.message_count))

    def _do_close_bag(self, action: ids.CloseBag) -> None:
        if self.writer is None:
            return
        try:
            self.writer.close()
        except BagError as err:
            self.get_logger().error(f'closing the session bag failed: {err}; the trials '
                                    'closed before are still listed in its metadata.yaml')

    def _do_release(self, action: ids.Release) -> None:
        """Send a last 0 and destroy the stim/pulse_width publisher (one writer only)."""
        if self.pub is not None:
            self.pub.publish(Float64(data=0.0))
            self.destroy_publisher(self.pub)
            self.pub = None

    def _do_fit(self, action: ids.Fit) -> None:
        yaml_path = self.session_dir / f'{self.p["subject_id"]}.yaml'
        self.get_logger().info(f'fitting the trials of {self.bag_path}')
        try:
            outcome = fit_bags([self.bag_path], yaml_path, self.p['seed'], self.p['subject_id'])
        except WristFesError as err:
            self.get_logger().error(f'fit failed: {err}; the bag {self.bag_path} is kept')
            self._apply(self.session.fit_done(time.monotonic(), False))
            return
        self.get_logger().info(f'subject parameter file written: {yaml_path}; fit report '
                               f'{outcome.fit_report_file} ({outcome.report})')
        self._apply(self.session.fit_done(time.monotonic(), True))

    def _do_finish(self, action: ids.Finish) -> None:
        if action.leave and not self.done.done():
            self.done.set_result(int(action.code))

    def _do_log(self, action: ids.Log) -> None:
        logger = self.get_logger()  # one call site per severity: rclpy caches it per site
        if action.level == 'error':
            logger.error(action.text)
        elif action.level == 'warning':
            logger.warning(action.text)
        else:
            logger.info(action.text)

    _HANDLERS: dict[type, Callable[['Identification', Any], None]] = {
        ids.Send: _do_send, ids.Arm: _do_arm, ids.Stop: _do_stop, ids.DisarmNow: _do_disarm_now,
        ids.OpenBag: _do_open_bag, ids.OpenPart: _do_open_part, ids.ClosePart: _do_close_part,
        ids.CloseBag: _do_close_bag, ids.Release: _do_release, ids.Fit: _do_fit,
        ids.Finish: _do_finish, ids.Log: _do_log,
    }

    def emergency_stop(self, reason: str) -> None:
        """Last-resort stop on the way out: 0 us, disarm (bounded wait), close files."""
        try:
            self._apply(self.session.shutdown(reason))
        except Exception as err:  # noqa: B902 - whatever failed, the files must be closed
            self.get_logger().error(f'stop on exit: {err}')
            self._do_close_bag(ids.CloseBag())
            self._do_release(ids.Release())


def main(args: list[str] | None = None) -> int:
    """Run the identification node; return the exit code."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node: Identification | None = None
    code = int(ids.Outcome.DONE)

    def on_signal(signum: int, _frame: Any) -> None:
        name = signal.Signals(signum).name
        if node is None or node.session.abort_reason is not None:
            raise KeyboardInterrupt
        node.session.request_abort(f'{name} received')

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        node = Identification()
        rclpy.spin_until_future_complete(node, node.done)
        code = node.done.result() if node.done.done() else int(ids.Outcome.ABORTED)
    except (KeyboardInterrupt, ExternalShutdownException):
        code = int(ids.Outcome.ABORTED if node is not None and node.session.started
                   else ids.Outcome.DONE)
    except (ConfigError, BagError, ParameterException) as err:
        rclpy.logging.get_logger('identification').error(
            f'{err}; no stimulation was sent')
        code = int(ids.Outcome.CONFIG)
    finally:
        if node is not None:
            node.emergency_stop('process exit')
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
