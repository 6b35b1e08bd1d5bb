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

Parameters: :data:`PARAMETERS` through :func:`wrist_fes.nodes.params.declare` (the
session's defaults come from :class:`~wrist_fes.identification.session.SessionConfig`,
so each is written once); topics and services from :mod:`wrist_fes.nodes.topics`; the
process life cycle from :func:`wrist_fes.nodes.runtime.run_node` (the first SIGINT or
SIGTERM aborts the session: 0 us and disarm first; a second one exits). While it
commands the stimulator it is on the safety path (``realtime_priority``, SCHED_FIFO 10
like the bridge and the filter: a tick more than 100 ms late trips the bridge's
timeout); before the fit it returns to normal scheduling. Exit code
(:class:`wrist_fes.nodes.runtime.ExitCode`): 0 done (or stopped before any trial),
1 aborted, 2 bad parameter or output folder, 3 fit failed.
"""

from collections.abc import Callable
from datetime import datetime
import json
from pathlib import Path
import sys
import time
from typing import Any

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from rclpy.task import Future
from std_msgs.msg import Bool, Float64
from std_srvs.srv import SetBool, Trigger

from wrist_fes.errors import BagError, WristFesError
from wrist_fes.identification import session as ids
from wrist_fes.identification.pipeline import fit_bags, SESSION_STIMULATION
from wrist_fes.nodes import conversions, topics
from wrist_fes.nodes.params import declare, ParamSpec
from wrist_fes.nodes.runtime import ExitCode, run_node, SAFETY_PATH_PRIORITY
from wrist_fes.scheduling import request_normal
from wrist_fes.storage import bag_messages, bag_reader, bag_writer, files
from wrist_fes.storage.subject import SCHEMA_BY_NAME

RECORDED = tuple((t.name, t.type_name) for t in (
    topics.PULSE_WIDTH, topics.APPLIED_PULSE_WIDTH, topics.ANGLE, topics.IMU, topics.ARMED))
_D = ids.SessionConfig()  # the session's defaults: each written once, there
DIAGNOSTICS_PERIOD_S = 1.0  # the session status on diagnostics, s
PARAMETERS = (
    ParamSpec('trials', 'int', 1, 100, '', 'number of ramp trials', default=_D.trials),
    ParamSpec('rest_s', 'float', 0.0, 600.0, 's', 'rest between trials', default=_D.rest_s),
    ParamSpec('baseline_s', 'float', 0.0, 10.0, 's',
              'recorded rest (0 us, disarmed) before and after each trial',
              default=_D.baseline_s),
    ParamSpec('peak_us', 'float', 0.0, 350.0, 'us', 'ramp peak pulse width', low_open=True,
              default=_D.peak_us),
    ParamSpec('step_us', 'float', 0.0, 350.0, 'us',
              'ramp step per stimulation pulse (at most peak_us)', low_open=True,
              default=_D.step_us),
    ParamSpec('rate_hz', 'float', 1.0, 100.0, 'Hz',
              'ramp steps per second (the stimulation rate)', default=_D.rate_hz),
    ParamSpec('autostart', 'bool', doc='start on launch (false: wait for '
              'identification/start)', default=_D.autostart),
    ParamSpec('output_dir', 'str', doc='folder of the session folders (default: '
              'identification/ in the data folder: $WRIST_FES_RUNS, else '
              '$ROS_HOME/wrist_fes/runs, else ~/.ros/wrist_fes/runs)',
              default=str(files.runs_dir() / 'identification'), pattern=r'.*\S.*'),
    ParamSpec('subject_id', 'str', doc='subject code (no names): parameter file '
              '<subject_id>.yaml', default='subject', pattern=r'[A-Za-z0-9_.-]{1,64}'),
    ParamSpec('min_free_mb', 'int', 0, 10**7, 'MB',
              'free space needed in output_dir before stimulating', default=100),
    ParamSpec('feedback_timeout_s', 'float', 0.02, 10.0, 's',
              'abort if no wrist/angle for this long during a trial',
              default=_D.feedback_timeout_s),
    ParamSpec('arm_timeout_s', 'float', 0.1, 30.0, 's', 'wait this long for stim/arm to answer',
              default=_D.arm_timeout_s),
    ParamSpec('wait_timeout_s', 'float', 1.0, 3600.0, 's',
              'wait this long for the bridge services and the first angle',
              default=_D.wait_timeout_s),
    ParamSpec('exit_when_done', 'bool', doc='exit after the session and the fit (code 0 if '
              'done)', default=_D.exit_when_done),
    ParamSpec('seed', 'int', 0, 2**31 - 1, '', 'random seed of the fit (train/validation '
              'splits) and of the excitation steps', default=_D.seed),
    ParamSpec('fit', 'bool', doc='fit the model at the end (identification.pipeline.fit_bags)',
              default=_D.fit),
    ParamSpec('excitation_trials', 'int', 0, 10, '',
              'excitation trials after the ramps (pulse-width steps; 0: none)',
              default=_D.excitation_trials),
    ParamSpec('excitation_s', 'float', 1.0, 60.0, 's', 'length of one excitation trial',
              default=_D.excitation_s),
    ParamSpec('excitation_low', 'float', 0.0, 1.0, '-', 'lowest step level, fraction of the '
              'ramp span pw_thresh -> pw_sat (below excitation_high)', high_open=True,
              default=_D.excitation_low),
    ParamSpec('excitation_high', 'float', 0.0, 1.0, '-', 'highest step level, fraction of the '
              'span pw_thresh -> pw_sat (above excitation_low)', low_open=True,
              default=_D.excitation_high),
)
SESSION_KEYS = ('trials', 'rest_s', 'baseline_s', 'peak_us', 'step_us', 'rate_hz', 'autostart',
                'feedback_timeout_s', 'arm_timeout_s', 'wait_timeout_s', 'exit_when_done',
                'fit', 'excitation_trials', 'excitation_s', 'excitation_low',
                'excitation_high', 'seed')
EXIT_CODES = {ids.Outcome.DONE: ExitCode.DONE, ids.Outcome.ABORTED: ExitCode.ABORTED,
              ids.Outcome.CONFIG: ExitCode.BAD_PARAMETER, ids.Outcome.FIT: ExitCode.FIT_FAILED}


class Identification(Node):
    """Feeds the session its inputs and carries out its actions."""

    def __init__(self) -> None:
        super().__init__('identification')
        p = declare(self, PARAMETERS).as_dict()
        self.p = p
        # The current and rate of the trials: the identified model holds for them only,
        # so they go into the session bag and the subject file (the bridge's file).
        self.stimulation = declare(self, [SCHEMA_BY_NAME[k] for k in SESSION_STIMULATION],
                                   'identification parameters').as_dict()
        self.output_dir = Path(p['output_dir']).expanduser()
        self.session_dir = self._new_session_dir(p['subject_id'])
        self.bag_path = self.session_dir / 'bag'
        config = ids.SessionConfig(**{k: p[k] for k in SESSION_KEYS},
                                   where=str(self.session_dir), bag=str(self.bag_path))
        files.check_writable(self.output_dir, int(p['min_free_mb']) * 1_000_000)
        self.session = ids.RampSession(config, time.monotonic())
        self.exit_code: ExitCode | None = None
        self.writer: bag_writer.BagWriter | None = None
        self.pub: Any = topics.publisher(self, topics.PULSE_WIDTH)
        self.arm_client: Any = self.create_client(topics.ARM.srv_type, topics.ARM.name)
        self.stop_client: Any = self.create_client(topics.STOP.srv_type, topics.STOP.name)
        topics.subscription(self, topics.ANGLE, self._on_angle, raw=True)
        topics.subscription(self, topics.APPLIED_PULSE_WIDTH,
                            self._recorder(topics.APPLIED_PULSE_WIDTH.name), raw=True)
        topics.subscription(self, topics.IMU, self._recorder(topics.IMU.name), raw=True)
        topics.subscription(self, topics.ARMED, self._on_armed, raw=True)
        self.create_service(topics.IDENTIFICATION_START.srv_type,
                            topics.IDENTIFICATION_START.name, self._on_start)
        self.create_service(topics.IDENTIFICATION_STOP.srv_type,
                            topics.IDENTIFICATION_STOP.name, self._on_stop)
        self.create_timer(self.session.tick_s, self._tick)
        self._diag_pub = topics.publisher(self, topics.DIAGNOSTICS)
        self.result_yaml = self.fit_report_file = self.fit_summary = ''
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics)
        excite = (f'; then {p["excitation_trials"]} excitation trial(s) of '
                  f'{p["excitation_s"]:g} s' if p['excitation_trials'] else '')
        self.get_logger().info(
            f'identification: {p["trials"]} trials of 0 -> {p["peak_us"]:g} -> 0 us in '
            f'{p["step_us"]:g} us steps at {p["rate_hz"]:g} Hz ({self.session.ramp_s:.1f} s '
            f'each), rest {p["rest_s"]:g} s{excite}; session folder {self.session_dir}; '
            + ('starts when the bridge is up' if p['autostart']
               else 'waiting for identification/start'))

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
        """On the way out (the spin has ended): disarm, bounded wait; stim/stop if it fails."""
        disarmed = False
        if self.arm_client.service_is_ready():
            future = self.arm_client.call_async(SetBool.Request(data=False))
            executor = SingleThreadedExecutor(context=self.context)
            executor.add_node(self)
            try:
                executor.spin_until_future_complete(future, timeout_sec=self.p['arm_timeout_s'])
            finally:
                executor.remove_node(self)
            result = future.result() if future.done() else None
            disarmed = result is not None and bool(result.success)
        if not disarmed:
            self._do_stop(ids.Stop())

    def _do_open_bag(self, action: ids.OpenBag) -> None:
        try:
            self.writer = bag_writer.BagWriter(self.bag_path, custom_data={
                'wrist_fes.session': json.dumps(
                    {**{k: self.p[k] for k in ('subject_id', 'trials', 'peak_us', 'step_us',
                                               'rate_hz', 'baseline_s', 'rest_s',
                                               'excitation_trials', 'excitation_s',
                                               'excitation_low', 'excitation_high')},
                     'stimulation': self.stimulation})})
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
        assert part is not None  # a part was open (checked above)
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
        # stim/pulse_width is released: seconds of CPU-bound fitting must not hold a core
        # under SCHED_FIFO
        self.get_logger().info(f'{request_normal()}; fitting the trials of {self.bag_path}')
        try:
            outcome = fit_bags([self.bag_path], yaml_path, self.p['seed'], self.p['subject_id'],
                               stimulation=self.stimulation)
        except WristFesError as err:
            self.get_logger().error(f'fit failed: {err}; the bag {self.bag_path} is kept')
            self._apply(self.session.fit_done(time.monotonic(), False))
            return
        self.get_logger().info(f'subject parameter file written: {yaml_path}; fit report '
                               f'{outcome.fit_report_file} ({outcome.report})')
        self.result_yaml, self.fit_summary = str(yaml_path), str(outcome.report)
        self.fit_report_file = str(outcome.fit_report_file or '')
        self._apply(self.session.fit_done(time.monotonic(), True))
        self.publish_diagnostics()

    def publish_diagnostics(self) -> None:
        """Publish the session's progress and result (``identification: session``)."""
        progress = self.session.progress(time.monotonic())
        reason = self.session.abort_reason
        if reason is not None and self.session.started:
            level, message = 'ERROR', f'aborted: {reason}'
        elif progress.phase == ids.Phase.DONE.value:
            level, message = 'OK', 'done' + (f': {self.fit_summary}' if self.fit_summary else '')
        elif progress.trial_label:
            level, message = 'OK', f'{progress.trial_label} {progress.phase}'
        else:
            level, message = 'OK', progress.phase
        values = {
            'phase': progress.phase, 'trial': progress.trial, 'trials': progress.trials,
            'trial_label': progress.trial_label,
            'phase_left_s': f'{progress.phase_left_s:.1f}',
            'session_left_s': f'{progress.session_left_s:.1f}',
            'kept': progress.kept, 'flagged': progress.flagged,
            'session_dir': str(self.session_dir), 'result_yaml': self.result_yaml,
            'fit_report': self.fit_report_file, 'result': self.fit_summary,
        }
        self._diag_pub.publish(conversions.diagnostic_array_msg(
            self.get_clock().now().to_msg(),
            [('identification: session', topics.PULSE_WIDTH.name, level, message, values)]))

    def _do_finish(self, action: ids.Finish) -> None:
        self.publish_diagnostics()  # the end state reaches the console before the exit
        if action.leave and self.exit_code is None:
            self.exit_code = EXIT_CODES[action.code]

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

    def on_signal(self, name: str) -> bool:
        """Abort the session on the first SIGINT/SIGTERM (0 us, disarm); a second one exits."""
        if self.session.abort_reason is not None:
            return False
        self.session.request_abort(f'{name} received')
        return True

    def safe_exit(self) -> None:
        """Last-resort stop on the way out: 0 us, disarm (bounded wait), close files."""
        if self.exit_code is None:  # the spin ended before the session did
            self.exit_code = ExitCode.ABORTED if self.session.started else ExitCode.DONE
        try:
            self._apply(self.session.shutdown('process exit'))
        except Exception as err:  # noqa: B902 - whatever failed, the files must be closed
            self.get_logger().error(f'stop on exit: {err}')
            self._do_close_bag(ids.CloseBag())
            self._do_release(ids.Release())


def main(args: list[str] | None = None) -> int:
    """Run the identification node; return its exit code (wrist_fes.nodes.runtime)."""
    return run_node(Identification, 'identification', args, safe_exit=Identification.safe_exit,
                    on_signal=Identification.on_signal, finished=lambda node: node.exit_code,
                    realtime_priority=SAFETY_PATH_PRIORITY)


if __name__ == '__main__':
    sys.exit(main())
