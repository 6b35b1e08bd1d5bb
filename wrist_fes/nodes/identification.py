# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The ``identification`` node: the paper's ramp trials, recorded to a session bag.

For each of ``trials`` trials it records ``baseline_s`` of rest (0 us sent),
arms the bridge (``stim/arm``), sends :func:`wrist_fes.identification.ramp.ramp_profile`
on ``stim/pulse_width`` (us), one value per tick at ``rate_hz`` (0 -> peak -> 0
in ``step_us`` steps, one step per stimulation pulse), sends 0, disarms,
records another ``baseline_s`` of rest, closes the trial's file in the session
bag (:class:`wrist_fes.storage.bag_writer.BagWriter`) and rests ``rest_s``. The bag
holds the commanded pulse width (us, send time), ``stim/applied_pulse_width``
(us), ``wrist/angle`` (deg), ``imu/data_raw`` and ``stim/armed``. A trial
whose angle never rises more than 2 deg above its baseline is flagged
(electrode off) and left out of the fit. At the end it fits the model
(:mod:`wrist_fes.identification.pipeline`) into ``<output_dir>/<session>/<subject_id>.yaml``.

Every abort (SIGINT, SIGTERM, lost ``wrist/angle``, an unrequested
``stim/armed`` false, ``identification/stop``) sends 0 us and disarms first,
then closes the files, then logs why. Exit code: 0 done (or stopped before
any trial), 1 aborted, 2 bad parameter or output folder, 3 fit failed.
"""

from datetime import datetime
from enum import Enum
import json
import math
from pathlib import Path
import re
import signal
import sys
import time
from typing import Callable, List, Optional, Tuple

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
from wrist_fes.identification.pipeline import fit_bags
from wrist_fes.identification.ramp import ramp_profile
from wrist_fes.nodes import conversions, topics
from wrist_fes.storage import bag_format, bag_messages, bag_reader, bag_writer, files

RISE_THRESHOLD_DEG = 2.0  # the angle must rise this much above baseline (electrode on)
ARMED_GRACE_S = 0.5  # a stim/armed false this soon after arming may predate it
PROGRESS_PERIOD_S = 2.0
DIAGNOSTICS_PERIOD_S = 1.0
WAIT_LOG_PERIOD_S = 5.0
EXIT_DONE, EXIT_ABORTED, EXIT_CONFIG, EXIT_FIT = 0, 1, 2, 3
RECORDED = (('stim/pulse_width', bag_format.FLOAT64),
            ('stim/applied_pulse_width', bag_format.FLOAT64),
            ('wrist/angle', bag_format.FLOAT64), ('imu/data_raw', bag_format.IMU),
            ('stim/armed', bag_format.BOOL))

# name, default, description, check(value) -> True if allowed, allowed range in words
PARAMETERS: Tuple[Tuple[str, object, str, Callable[[object], bool], str], ...] = (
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
)


class Phase(Enum):
    """Where the session is."""

    WAITING = 'waiting for the bridge'
    IDLE = 'waiting for identification/start'
    BASELINE = 'baseline'
    ARMING = 'arming'
    RAMP = 'ramp'
    DISARMING = 'disarming'
    TAIL = 'rest after the ramp'
    REST = 'rest'
    ABORTING = 'aborting'
    DONE = 'done'


STIMULATING = (Phase.ARMING, Phase.RAMP, Phase.DISARMING)
NEEDS_FEEDBACK = (Phase.BASELINE, Phase.ARMING, Phase.RAMP)


def angle_rose(baseline_deg: List[float], angles_deg: List[float],
               threshold_deg: float = RISE_THRESHOLD_DEG) -> bool:
    """
    Return True if the wrist flexed: max angle > baseline + ``threshold_deg`` (deg).

    The baseline is the median of ``baseline_deg`` (the rest before the ramp),
    or the first angle of the trial if there is no baseline.
    """
    if not angles_deg:
        return False
    rest_samples = sorted(baseline_deg) if baseline_deg else [angles_deg[0]]
    rest = rest_samples[len(rest_samples) // 2]
    return max(angles_deg) > rest + threshold_deg


def _minutes(seconds: float) -> str:
    """Format a duration (s) as m:ss."""
    seconds = max(0, int(round(seconds)))
    return f'{seconds // 60}:{seconds % 60:02d}'


class Identification(Node):
    """Runs the ramp trials against stim_bridge and records them."""

    def __init__(self) -> None:
        super().__init__('identification')
        p = self._declare_parameters()
        self.p = p
        self.profile = ramp_profile(p['peak_us'], p['step_us'])
        self.tick_s = 1.0 / p['rate_hz']
        self.output_dir = Path(p['output_dir']).expanduser()
        files.check_writable(self.output_dir, int(p['min_free_mb']) * 1_000_000)
        self.session_dir = self._new_session_dir(p['subject_id'])
        self.bag_path = self.session_dir / 'bag'
        self.done: Future = Future()
        self.writer: Optional[bag_writer.BagWriter] = None
        self.phase = Phase.WAITING
        self.trial = 0
        self.index = 0
        self.phase_t = time.monotonic()
        self.start_t = self.phase_t
        self.arm_ok_t = 0.0
        self.last_angle_t: Optional[float] = None
        self.last_progress_t = 0.0
        self.seen_armed = False
        self.may_be_armed = False
        self.pending: Optional[Future] = None
        self.abort_reason: Optional[str] = None
        self.started = False
        self.trial_baseline: List[float] = []
        self.trial_angles: List[float] = []
        self.flagged: List[int] = []
        self.kept: List[int] = []
        self.result_yaml = ''
        self.fit_summary = ''
        self.fit_report_file = ''
        self.pub = self.create_publisher(Float64, 'stim/pulse_width', 10)
        self._diag_pub = topics.publisher(self, topics.DIAGNOSTICS)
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
        self.create_timer(self.tick_s, self._tick)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self.publish_diagnostics)
        self.get_logger().info(
            f'identification: {p["trials"]} trials of 0 -> {p["peak_us"]:g} -> 0 us in '
            f'{p["step_us"]:g} us steps at {p["rate_hz"]:g} Hz ({self.ramp_s:.1f} s each), '
            f'rest {p["rest_s"]:g} s; session folder {self.session_dir}; '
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
        return values

    def _new_session_dir(self, subject_id: str) -> Path:
        """Return a session folder path that does not exist yet: <subject>_<date_time>."""
        base = f'{subject_id}_{datetime.now().strftime("%Y%m%d_%H%M%S")}'
        candidate, n = self.output_dir / base, 1
        while candidate.exists():
            n += 1
            candidate = self.output_dir / f'{base}_{n}'
        return candidate

    @property
    def ramp_s(self) -> float:
        """Return the duration of one ramp (s)."""
        return self.profile.size * self.tick_s

    # ------------------------------------------------------------------ callbacks

    def _now_ns(self) -> int:
        return self.get_clock().now().nanoseconds

    def _record(self, topic: str, data) -> None:
        if self.writer is None or not self.writer.part_open:
            return
        try:
            self.writer.write(topic, self._now_ns(), data)
        except BagError as err:
            self.request_abort(f'cannot write the session bag: {err}')

    def _recorder(self, topic: str):
        return lambda raw: self._record(topic, raw)

    def _on_angle(self, raw: bytes) -> None:
        value = bag_reader.float64_from_cdr(raw)
        if value is None:
            value = float(deserialize_message(raw, Float64).data)
        self._record('wrist/angle', raw)
        if not math.isfinite(value):
            return
        self.last_angle_t = time.monotonic()
        if self.phase == Phase.BASELINE:
            self.trial_baseline.append(value)
        elif self.phase in STIMULATING:
            self.trial_angles.append(value)

    def _on_armed(self, raw: bytes) -> None:
        self._record('stim/armed', raw)
        armed = bool(deserialize_message(raw, Bool).data)
        if self.phase != Phase.RAMP:
            return
        if armed:
            self.seen_armed = True
        elif self.seen_armed or time.monotonic() - self.arm_ok_t > ARMED_GRACE_S:
            self.request_abort('stim/armed went false during the ramp without a disarm '
                               'request (bridge timeout, stim/stop or a device fault)')

    def _on_start(self, request: Trigger.Request, response: Trigger.Response):
        if self.phase == Phase.IDLE:
            self._start_session()
            response.success, response.message = True, f'session started: {self.session_dir}'
        elif self.phase == Phase.WAITING:
            response.success, response.message = False, self._missing_text() or 'starting'
        else:
            response.success = False
            response.message = f'no new session: this one is {self.phase.value}'
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response):
        self.request_abort('identification/stop was called')
        response.success, response.message = True, 'stopping: 0 us and disarm'
        return response

    def request_abort(self, reason: str) -> None:
        """Ask the next tick to abort (safe to call from a signal handler)."""
        if self.abort_reason is None:
            self.abort_reason = reason

    # ------------------------------------------------------------------ the tick

    def _tick(self) -> None:
        now = time.monotonic()
        if self.abort_reason is not None and self.phase not in (Phase.ABORTING, Phase.DONE):
            self._abort(self.abort_reason)
            return
        if self.abort_reason is not None and self.phase == Phase.DONE \
                and not self.done.done():
            self.done.set_result(EXIT_DONE)
            return
        if self.phase in NEEDS_FEEDBACK:
            if self.last_angle_t is None or now - self.last_angle_t > self.p['feedback_timeout_s']:
                age = 'never' if self.last_angle_t is None else f'{now - self.last_angle_t:.2f} s'
                self._abort(f'lost feedback: no wrist/angle for {age} (limit '
                            f'{self.p["feedback_timeout_s"]:g} s)')
                return
        handler = {
            Phase.WAITING: self._tick_waiting, Phase.BASELINE: self._tick_baseline,
            Phase.ARMING: self._tick_arming, Phase.RAMP: self._tick_ramp,
            Phase.DISARMING: self._tick_disarming, Phase.TAIL: self._tick_tail,
            Phase.REST: self._tick_rest,
            Phase.ABORTING: self._tick_aborting,
        }.get(self.phase)
        if handler is not None:
            handler(now)
        self._progress(now)

    def _set_phase(self, phase: Phase) -> None:
        self.phase = phase
        self.phase_t = time.monotonic()
        self.last_progress_t = 0.0

    def _send(self, pw_us: float) -> None:
        """Publish a pulse width (us) and record it with its send time."""
        if self.pub is None:
            return
        self.pub.publish(Float64(data=float(pw_us)))
        self._record('stim/pulse_width', bag_messages.float64(pw_us))

    def _missing_text(self) -> str:
        missing = [name for name, ok in (
            ('service stim/arm', self.arm_client.service_is_ready()),
            ('topic wrist/angle', self.last_angle_t is not None)) if not ok]
        return ('still waiting for ' + ', '.join(missing)) if missing else ''

    def _tick_waiting(self, now: float) -> None:
        missing = self._missing_text()
        if not missing:
            if not self.stop_client.service_is_ready():
                self.get_logger().warning('service stim/stop is not available: '
                                          'an abort can only disarm')
            if self.p['autostart']:
                self._start_session()
            else:
                self._set_phase(Phase.IDLE)
                self.get_logger().info('bridge up: call identification/start to begin')
            return
        waited = now - self.start_t
        if waited > self.p['wait_timeout_s']:
            self.get_logger().error(f'{missing} after {waited:.0f} s (wait_timeout_s): is '
                                    'stim_bridge (and angle_filter) running? No stimulation '
                                    'was sent.')
            self._finish(EXIT_ABORTED)
        elif now - self.last_progress_t >= WAIT_LOG_PERIOD_S:
            self.last_progress_t = now
            self.get_logger().info(f'{missing} ({waited:.0f} s)')

    def _start_session(self) -> None:
        try:
            self.writer = bag_writer.BagWriter(self.bag_path, custom_data={
                'wrist_fes.session': json.dumps(
                    {k: self.p[k] for k in ('subject_id', 'trials', 'peak_us', 'step_us',
                                            'rate_hz', 'baseline_s', 'rest_s')})})
            for topic, msgtype in RECORDED:
                self.writer.add_topic(topic, msgtype)
        except BagError as err:
            self.get_logger().error(f'cannot create the session bag: {err}; no stimulation '
                                    'was sent')
            self._finish(EXIT_CONFIG)
            return
        self.started = True
        self.get_logger().info(f'session bag {self.bag_path}')
        self._start_trial()

    def _start_trial(self) -> None:
        try:
            files.check_writable(self.session_dir, int(self.p['min_free_mb']) * 1_000_000)
        except BagError as err:
            self._abort(f'before trial {self.trial + 1}: {err}')
            return
        self.trial += 1
        self.trial_baseline, self.trial_angles = [], []
        self.writer.open_part()
        self._set_phase(Phase.BASELINE)

    def _tick_baseline(self, now: float) -> None:
        self._send(0.0)
        if now - self.phase_t >= self.p['baseline_s']:
            self._set_phase(Phase.ARMING)
            self.seen_armed = False
            self.may_be_armed = True
            self.pending = self.arm_client.call_async(SetBool.Request(data=True))

    def _tick_arming(self, now: float) -> None:
        self._send(0.0)
        future = self.pending
        if future is not None and future.done():
            self.pending = None
            result = future.result()
            if result is None or not result.success:
                why = result.message if result is not None else 'no answer'
                self._abort(f'stim/arm refused to arm for trial {self.trial}: {why}')
                return
            self.arm_ok_t = now
            self.index = 0
            self._set_phase(Phase.RAMP)
            self._tick_ramp(now)
        elif now - self.phase_t > self.p['arm_timeout_s']:
            self._abort(f'stim/arm did not answer within {self.p["arm_timeout_s"]:g} s')

    def _tick_ramp(self, now: float) -> None:
        if self.index < self.profile.size:
            self._send(float(self.profile[self.index]))
            self.index += 1
            return
        self._send(0.0)
        self._set_phase(Phase.DISARMING)
        self.pending = self.arm_client.call_async(SetBool.Request(data=False))

    def _tick_disarming(self, now: float) -> None:
        self._send(0.0)
        future = self.pending
        if future is not None and future.done():
            self.pending = None
            result = future.result()
            if result is None or not result.success:
                self._abort(f'stim/arm did not disarm after trial {self.trial}: '
                            f'{result.message if result is not None else "no answer"}')
                return
            self.may_be_armed = False
            self._set_phase(Phase.TAIL)
        elif now - self.phase_t > self.p['arm_timeout_s']:
            self._abort(f'disarm after trial {self.trial} not answered within '
                        f'{self.p["arm_timeout_s"]:g} s')

    def _close_complete_trial(self) -> Tuple[bag_format.PartInfo, bool, str]:
        """
        Close the file of a trial whose ramp ran to its end; flag it if the angle never rose.

        :raises BagError: if the file cannot be closed.
        """
        rose = angle_rose(self.trial_baseline, self.trial_angles)
        reason = '' if rose else (f'angle never rose {RISE_THRESHOLD_DEG:g} deg above its '
                                  'baseline (electrode off?)')
        part = self.writer.close_part(f'trial {self.trial}', excluded=not rose, reason=reason)
        return part, rose, reason

    def _close_trial(self) -> None:
        try:
            part, rose, reason = self._close_complete_trial()
        except BagError as err:
            self._abort(f'cannot close trial {self.trial} in the bag: {err}')
            return
        (self.kept if rose else self.flagged).append(self.trial)
        peak = max(self.trial_angles) if self.trial_angles else float('nan')
        text = (f'trial {self.trial}/{self.p["trials"]} closed: {part.file}, '
                f'{part.message_count} messages, peak angle {peak:.1f} deg')
        if rose:
            self.get_logger().info(text)
        else:
            self.get_logger().warning(f'{text}; FLAGGED and left out of the fit: {reason}')
        if self.trial >= self.p['trials']:
            self._end_session()
        else:
            self._set_phase(Phase.REST)

    def _tick_rest(self, now: float) -> None:
        if now - self.phase_t >= self.p['rest_s']:
            self._start_trial()

    def _tick_tail(self, now: float) -> None:
        self._send(0.0)  # disarmed: 0 us, recorded, so the trial ends on a seen rest
        if now - self.phase_t >= self.p['baseline_s']:
            self._close_trial()

    # ------------------------------------------------------------------ progress

    def _phase_left(self, now: float) -> float:
        """Return the time left in the current phase (s)."""
        elapsed = now - self.phase_t
        if self.phase in (Phase.BASELINE, Phase.TAIL):
            return max(0.0, self.p['baseline_s'] - elapsed)
        if self.phase == Phase.RAMP:
            return (self.profile.size - self.index) * self.tick_s
        if self.phase == Phase.REST:
            return max(0.0, self.p['rest_s'] - elapsed)
        return 0.0

    def session_left(self, now: float) -> float:
        """Return the time left in the session (s), arm/disarm latency not counted."""
        left = self._phase_left(now)
        later = self.p['trials'] - self.trial
        tail = self.p['baseline_s']
        per_trial = 2 * tail + self.ramp_s
        if self.phase == Phase.REST:
            return left + later * per_trial + max(0, later - 1) * self.p['rest_s']
        left += {Phase.BASELINE: self.ramp_s + tail, Phase.ARMING: self.ramp_s + tail,
                 Phase.RAMP: tail, Phase.DISARMING: tail}.get(self.phase, 0.0)
        return left + later * (self.p['rest_s'] + per_trial)

    def _progress(self, now: float) -> None:
        if self.phase not in (Phase.BASELINE, Phase.RAMP, Phase.TAIL, Phase.REST):
            return
        if now - self.last_progress_t < PROGRESS_PERIOD_S:
            return
        self.last_progress_t = now
        now = max(now, self.phase_t)
        left = self._phase_left(now)
        session_left = self.session_left(now)
        self.get_logger().info(f'trial {self.trial}/{self.p["trials"]} {self.phase.value}: '
                               f'{left:.1f} s left in phase, session {_minutes(session_left)} '
                               'left')

    def publish_diagnostics(self) -> None:
        """Publish the session's progress and result (``identification: session``)."""
        now = max(time.monotonic(), self.phase_t)
        if self.abort_reason is not None and self.started:
            level, message = 'ERROR', f'aborted: {self.abort_reason}'
        elif self.phase == Phase.DONE:
            level, message = 'OK', 'done' + (f': {self.fit_summary}' if self.fit_summary else '')
        elif self.phase in (Phase.WAITING, Phase.IDLE):
            level, message = 'OK', self.phase.value
        else:
            level, message = 'OK', f'trial {self.trial}/{self.p["trials"]} {self.phase.value}'
        running = self.phase not in (Phase.WAITING, Phase.IDLE, Phase.DONE, Phase.ABORTING)
        values = {
            'phase': self.phase.value, 'trial': self.trial, 'trials': self.p['trials'],
            'phase_left_s': f'{self._phase_left(now):.1f}' if running else '0.0',
            'session_left_s': f'{self.session_left(now):.1f}' if running else '0.0',
            'kept': len(self.kept), 'flagged': len(self.flagged),
            'session_dir': str(self.session_dir), 'result_yaml': self.result_yaml,
            'fit_report': self.fit_report_file, 'result': self.fit_summary,
        }
        self._diag_pub.publish(conversions.diagnostic_array_msg(
            self.get_clock().now().to_msg(),
            [('identification: session', 'stim/pulse_width', level, message, values)]))

    # ------------------------------------------------------------------ ending

    def _abort(self, reason: str) -> None:
        """Send 0 and disarm FIRST, then close the files, then log why."""
        was = self.phase
        self._set_phase(Phase.ABORTING)
        self._send(0.0)
        if self.arm_client.service_is_ready():
            self.pending = self.arm_client.call_async(SetBool.Request(data=False))
        else:
            self.pending = None
            self._call_stop()
        if was == Phase.TAIL and self.writer is not None and self.writer.part_open:
            try:  # the ramp ran to its end and the bridge is disarmed: a complete trial
                _, rose, _ = self._close_complete_trial()
                (self.kept if rose else self.flagged).append(self.trial)
            except BagError as err:
                self.get_logger().error(f'closing trial {self.trial} failed: {err}')
        part = self._close_files(reason)
        if not self.started:
            self.get_logger().info(f'stopped before any trial ({reason}); nothing was '
                                   'stimulated')
        else:
            kept = f'{len(self.kept)} complete trial(s) kept in {self.bag_path}'
            partial = f'; the aborted trial {self.trial} is in {part.file}, flagged' \
                if part is not None else ''
            self.get_logger().error(f'ABORTED during {was.value} of trial {self.trial}/'
                                    f'{self.p["trials"]}: {reason}. Sent 0 us and asked '
                                    f'stim/arm to disarm; {kept}{partial}.')

    def _close_files(self, reason: str) -> Optional[bag_format.PartInfo]:
        """Close an open trial (flagged as aborted) and the bag; return that trial's part."""
        part = None
        if self.writer is None:
            return None
        try:
            if self.writer.part_open:
                part = self.writer.close_part(f'trial {self.trial}', excluded=True,
                                              reason=f'aborted: {reason}')
            self.writer.close()
        except BagError as err:
            self.get_logger().error(f'closing the session bag failed: {err}; the trials '
                                    'closed before are still listed in its metadata.yaml')
        return part

    def _tick_aborting(self, now: float) -> None:
        self._send(0.0)
        future = self.pending
        code = EXIT_ABORTED if self.started else EXIT_DONE
        if future is None:
            self._finish(code)
            return
        if future.done():
            result = future.result()
            if result is None or not result.success:
                self.get_logger().error('disarm refused; calling stim/stop')
                self._call_stop()
            else:
                self.may_be_armed = False
                self.get_logger().info('bridge disarmed')
            self._finish(code)
        elif now - self.phase_t > self.p['arm_timeout_s']:
            self.get_logger().error('disarm not answered; calling stim/stop')
            self._call_stop()
            self._finish(code)

    def _call_stop(self) -> None:
        if self.stop_client.service_is_ready():
            self.stop_client.call_async(Trigger.Request())

    def _release_publisher(self) -> None:
        """Send a last 0 and destroy the stim/pulse_width publisher (one writer only)."""
        if self.pub is not None:
            self.pub.publish(Float64(data=0.0))
            self.destroy_publisher(self.pub)
            self.pub = None

    def _end_session(self) -> None:
        self._release_publisher()
        self.writer.close()
        self.get_logger().info(
            f'session done: {len(self.kept)} of {self.p["trials"]} trials usable'
            + (f', flagged (electrode off): {self.flagged}' if self.flagged else '')
            + f'; bag {self.bag_path}')
        code = self._fit() if self.p['fit'] else EXIT_DONE
        if not self.p['fit']:
            self.get_logger().info(f'fit=false: run `wrist-fes fit {self.bag_path}`')
        self._finish(code)

    def _fit(self) -> int:
        if not self.kept:
            self.get_logger().error('no usable trial to fit (all flagged): check the '
                                    'electrodes and run the session again')
            return EXIT_FIT
        yaml_path = self.session_dir / f'{self.p["subject_id"]}.yaml'
        self.get_logger().info(f'fitting {len(self.kept)} trial(s) of {self.bag_path}')
        try:
            outcome = fit_bags([self.bag_path], yaml_path, self.p['seed'], self.p['subject_id'])
        except WristFesError as err:
            self.get_logger().error(f'fit failed: {err}; the bag {self.bag_path} is kept')
            return EXIT_FIT
        self.get_logger().info(f'subject parameter file written: {yaml_path}; fit report '
                               f'{outcome.fit_report_file} ({outcome.report})')
        self.result_yaml, self.fit_summary = str(yaml_path), str(outcome.report)
        self.fit_report_file = str(outcome.fit_report_file or '')
        return EXIT_DONE

    def _finish(self, code: int) -> None:
        self._release_publisher()
        self.phase = Phase.DONE
        self.publish_diagnostics()
        if self.p['exit_when_done'] or self.abort_reason is not None or code != EXIT_DONE:
            if not self.done.done():
                self.done.set_result(code)

    def emergency_stop(self, reason: str) -> None:
        """
        Last-resort stop on the way out: 0 us, disarm (bounded wait), close files.

        Used in main()'s finally; the tick is put in ABORTING first so that no
        ramp value can be sent while waiting for the bridge.
        """
        if self.phase != Phase.DONE:
            self.phase = Phase.ABORTING
        try:
            if self.pub is not None:
                self.pub.publish(Float64(data=0.0))
            if self.may_be_armed and self.arm_client.service_is_ready():
                future = self.arm_client.call_async(SetBool.Request(data=False))
                rclpy.spin_until_future_complete(self, future,
                                                 timeout_sec=self.p['arm_timeout_s'])
                self.may_be_armed = not (future.done() and future.result() is not None
                                         and future.result().success)
            if self.may_be_armed:
                self._call_stop()
        except Exception as err:  # noqa: B902 - whatever failed, the files must be closed
            self.get_logger().error(f'stop on exit: {err}')
        self._close_files(reason)
        if self.pub is not None:
            self.destroy_publisher(self.pub)
            self.pub = None


def main(args=None) -> int:
    """Run the identification node; return the exit code."""
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    code = EXIT_DONE

    def on_signal(signum, _frame) -> None:
        name = signal.Signals(signum).name
        if node is None or node.abort_reason is not None:
            raise KeyboardInterrupt
        node.request_abort(f'{name} received')

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        node = Identification()
        rclpy.spin_until_future_complete(node, node.done)
        code = node.done.result() if node.done.done() else EXIT_ABORTED
    except (KeyboardInterrupt, ExternalShutdownException):
        code = EXIT_ABORTED if node is not None and node.started else EXIT_DONE
    except (ConfigError, BagError, ParameterException) as err:
        rclpy.logging.get_logger('identification').error(
            f'{err}; no stimulation was sent')
        code = EXIT_CONFIG
    finally:
        if node is not None:
            node.emergency_stop('process exit')
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
