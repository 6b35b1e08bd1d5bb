# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The ``stim_bridge`` node: ROS 2 <-> the stimulator's serial link.

Publishes ``imu/data_raw`` (sensor_msgs/Imu, SI), ``stim/applied_pulse_width``
(us, as the device reports it), ``stim/armed`` and ``diagnostics``; subscribes
``stim/pulse_width`` (us); serves ``stim/arm`` (SetBool) and ``stim/stop``
(Trigger). It starts disarmed, never arms by itself (not after a reconnect
either), forwards each command once as it arrives, and refuses commands while
more than one node publishes ``stim/pulse_width``.
"""

import sys
import time

from rclpy.node import Node
from std_msgs.msg import Bool
from std_srvs.srv import SetBool, Trigger

from wrist_fes.estimation.imu import accel_variance_si, gyro_variance_si
from wrist_fes.link.backend import BackendSettings, DEVICES, open_backend
from wrist_fes.link.stimulator import StampedSample
from wrist_fes.nodes import conversions, topics
from wrist_fes.nodes.params import declare, ParamSpec, refuse_given
from wrist_fes.nodes.runtime import run_node, SAFETY_PATH_PRIORITY
from wrist_fes.storage.subject import SCHEMA_BY_NAME, STIMULATION

DEFAULT_PORT = '/tmp/wrist_fes/ttyVFES0'
PARAMETERS = (
    ParamSpec('device', 'str', doc='stimulator backend (docs/architecture.md)',
              default='protocol_v1', choices=DEVICES),
    ParamSpec('port', 'str', doc='serial port path, pty link or pyserial URL',
              default=DEFAULT_PORT),
    ParamSpec('baud', 'int', 1, 12_000_000, 'baud', 'baud rate of protocol v1 (USB CDC '
              'ignores it; rehastim2 is fixed at 460800 8E1, p24 is USB CDC)', default=921600),
    ParamSpec('imu_port', 'str', doc='rehastim2 and p24: port of the IMU that streams protocol '
              'v1 SAMPLE frames; empty = no IMU here (angle_filter takes sensor_msgs/Imu from '
              'a ROS IMU driver)', default='', pattern=r'.*'),
    ParamSpec('imu_baud', 'int', 1, 12_000_000, 'baud', 'rehastim2 and p24: baud rate of '
              'imu_port', default=921600),
    ParamSpec('channel', 'int', 1, 8, '', 'rehastim2 and p24: stimulation channel on the '
              'wrist flexors', default=1),
    ParamSpec('frame_id', 'str', doc='frame_id of imu/data_raw', default='imu_link'),
    # The current, the pulse rate and the pulse-width ceiling: from the subject file only.
    *(SCHEMA_BY_NAME[name] for name in STIMULATION),
    ParamSpec('watchdog_ms', 'int', 20, 1000, 'ms', 'device watchdog', default=100),
    ParamSpec('command_timeout_s', 'float', 0.02, 1.0, 's',
              'no command for this long while armed: 0 us and disarm', default=0.1),
)
# Former bridge parameters: each would be a second source for a subject-file setting.
RETIRED = {'amplitude_ma': 'stimulation.amplitude_ma',
           'frequency_hz': 'stimulation.frequency_hz',
           'pw_limit_us': 'stimulation.pw_max_us'}


class StimBridge(Node):
    """Bridge between ROS 2 topics and the stimulator."""

    def __init__(self) -> None:
        super().__init__('stim_bridge')
        refuse_given(self, RETIRED)
        p = declare(self, PARAMETERS)
        settings = BackendSettings(
            device=p.text('device'), port=p.text('port'), baud=p.integer('baud'),
            imu_port=p.text('imu_port'), imu_baud=p.integer('imu_baud'),
            channel=p.integer('channel'), amplitude_ma=p.number('stimulation.amplitude_ma'),
            frequency_hz=p.number('stimulation.frequency_hz'),
            pw_limit_us=p.number('stimulation.pw_max_us'), watchdog_ms=p.integer('watchdog_ms'),
            command_timeout_s=p.number('command_timeout_s'))
        self._frame_id = p.text('frame_id')
        self._accel_var = accel_variance_si()
        self._gyro_var = gyro_variance_si()
        self._imu_pub = topics.publisher(self, topics.IMU)
        self._applied_pub = topics.publisher(self, topics.APPLIED_PULSE_WIDTH)
        self._armed_pub = topics.publisher(self, topics.ARMED)
        self._diag_pub = topics.publisher(self, topics.DIAGNOSTICS)
        self._writers_ok = True
        self._last_reason = ''
        self._rate_count = 0
        self._rate_t = time.monotonic()
        self._rate_hz = 0.0
        self._last_armed: bool | None = None
        self.stim = open_backend(settings, self._on_sample, self._on_event)
        topics.subscription(self, topics.PULSE_WIDTH, self._on_command)
        # The services wait for the device's ACK (about 1 ms; at most ack_timeout_s):
        # the reader thread delivers it, so a single-threaded executor is enough.
        self.create_service(SetBool, topics.ARM.name, self._on_arm)
        self.create_service(Trigger, topics.STOP.name, self._on_stop)
        self.create_timer(0.02, self._check_timeout)
        self.create_timer(0.1, self._check_writers)
        self.create_timer(0.5, self._publish_armed)
        self.create_timer(1.0, self._publish_diagnostics)
        self.stim.start()
        self.get_logger().info(f'stim_bridge: {self.stim.describe()}; disarmed until stim/arm '
                               'and until the device acknowledged these settings')

    def shutdown(self) -> None:
        """Command 0 us and disarm first, then close the link."""
        self.stim.close()

    def _on_event(self, level: str, text: str) -> None:
        logger = self.get_logger()
        if level == 'INFO':
            logger.info(text)
            return
        self._last_reason = text
        if level == 'WARN':
            logger.warning(text)
        else:
            logger.error(text)

    def _on_sample(self, sample: StampedSample) -> None:
        self._imu_pub.publish(conversions.imu_msg_from_reading(
            sample.reading, self._frame_id, self._accel_var, self._gyro_var))
        self._applied_pub.publish(conversions.float64_msg(sample.pw_us))
        self._rate_count += 1
        if sample.armed != self._last_armed:
            self._publish_armed()

    def _on_command(self, msg: conversions.Float64) -> None:
        # The graph is asked on every command too (a local cache lookup, not network
        # traffic): a second writer's first messages then meet the refusal at once
        # instead of up to one 0.1 s writer check later.
        if self._writers_ok:
            self._check_writers()
        if not self._writers_ok:
            return
        self.stim.set_pulse_width(msg.data)

    def _on_arm(self, request: SetBool.Request, response: SetBool.Response):
        if request.data and not self._writers_ok:
            response.success = False
            response.message = ('refused: more than one publisher on stim/pulse_width '
                                '(a replayed bag?); stop the other one first')
        else:
            response.success, response.message = self.stim.arm(bool(request.data))
        self.get_logger().info(f'stim/arm {request.data}: {response.message}')
        self._publish_armed()
        return response

    def _on_stop(self, request: Trigger.Request, response: Trigger.Response):
        response.success, response.message = self.stim.stop()
        self.get_logger().error(f'stim/stop requested: {response.message}; '
                                'latched until stim/arm')
        self._publish_armed()
        return response

    def _check_timeout(self) -> None:
        self.stim.check_command_timeout()

    def _check_writers(self) -> None:
        writers = self.count_publishers(topics.PULSE_WIDTH.name)
        ok = writers <= 1
        if not ok and self._writers_ok:
            self.stim.safe_off(f'{writers} publishers on stim/pulse_width: only one writer '
                               'is allowed; commands refused until one remains')
        elif ok and not self._writers_ok:
            self.get_logger().info('one writer on stim/pulse_width again: commands accepted '
                                   '(still disarmed until stim/arm)')
        self._writers_ok = ok

    def _publish_armed(self) -> None:
        armed = self.stim.armed
        self._last_armed = armed
        self._armed_pub.publish(Bool(data=armed))

    def _publish_diagnostics(self) -> None:
        now = time.monotonic()
        self._rate_hz = self._rate_count / max(now - self._rate_t, 1e-9)
        self._rate_count, self._rate_t = 0, now
        report = self.stim.diagnostics()
        level = 'ERROR' if not self._writers_ok else report.level
        values = {**report.values, 'sample_rate_hz': f'{self._rate_hz:.2f}',
                  'single_writer': self._writers_ok, 'last_reason': self._last_reason}
        self._diag_pub.publish(conversions.diagnostic_array_msg(
            self.get_clock().now().to_msg(),
            [('stim_bridge: link', 'stimulator', level, report.message, values)]))


def main(args=None) -> int:
    """Run the stim_bridge node; return its exit code (wrist_fes.nodes.runtime)."""
    return run_node(StimBridge, 'stim_bridge', args, safe_exit=StimBridge.shutdown,
                    realtime_priority=SAFETY_PATH_PRIORITY)


if __name__ == '__main__':
    sys.exit(main())
