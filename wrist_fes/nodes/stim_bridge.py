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

from rcl_interfaces.msg import ParameterDescriptor
import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from std_msgs.msg import Bool, Float64
from std_srvs.srv import SetBool, Trigger

from wrist_fes.errors import ConfigError
from wrist_fes.estimation.imu import accel_variance_si, gyro_variance_si
from wrist_fes.link.serial_link import SerialLink
from wrist_fes.link.stimulator import StampedSample, StimConfig, Stimulator
from wrist_fes.nodes import conversions
from wrist_fes.nodes.spinning import spin_until_shutdown
from wrist_fes.protocol.v1 import Fault, State
from wrist_fes.storage.subject import check_value, SCHEMA_BY_NAME

DEFAULT_PORT = '/tmp/wrist_fes/ttyVFES0'
PARAMETERS = (
    ('port', DEFAULT_PORT, 'serial port path, pty link or pyserial URL'),
    ('baud', 921600, 'baud rate (USB CDC ignores it)'),
    ('frame_id', 'imu_link', 'frame_id of imu/data_raw'),
    ('amplitude_ma', 25.0, 'constant current amplitude, mA (1 to 65)'),
    ('frequency_hz', 50.0, 'pulse rate, Hz (1 to 100)'),
    ('pw_limit_us', 350.0, 'device pulse-width limit, us (above 0 up to 350)'),
    ('stimulation.pw_max_us', 350.0, "subject's pw_max from the subject YAML, us"),
    ('watchdog_ms', 100, 'device watchdog, ms (20 to 1000)'),
    ('command_timeout_s', 0.1, 'no command for this long while armed: 0 us and disarm, s'),
)


class StimBridge(Node):
    """Bridge between ROS 2 topics and the stimulator."""

    def __init__(self) -> None:
        super().__init__('stim_bridge')
        for name, default, text in PARAMETERS:
            self.declare_parameter(name, default, ParameterDescriptor(description=text,
                                                                      read_only=True))
        p = {name: self.get_parameter(name).value for name, _, _ in PARAMETERS}
        key = SCHEMA_BY_NAME['stimulation.pw_max_us']
        p[key.name] = check_value(key, p[key.name], 'stim_bridge parameters')
        config = StimConfig(amplitude_ma=float(p['amplitude_ma']),
                            frequency_hz=float(p['frequency_hz']),
                            pw_limit_us=min(float(p['pw_limit_us']),
                                            float(p['stimulation.pw_max_us'])),
                            watchdog_ms=int(p['watchdog_ms']),
                            command_timeout_s=float(p['command_timeout_s']))
        self._frame_id = str(p['frame_id'])
        self._accel_var = accel_variance_si()
        self._gyro_var = gyro_variance_si()
        self._imu_pub = self.create_publisher(conversions.Imu, 'imu/data_raw', 10)
        self._applied_pub = self.create_publisher(Float64, 'stim/applied_pulse_width', 10)
        self._armed_pub = self.create_publisher(Bool, 'stim/armed', 10)
        self._diag_pub = self.create_publisher(conversions.DiagnosticArray, 'diagnostics', 10)
        self._writers_ok = True
        self._last_reason = ''
        self._rate_count = 0
        self._rate_t = time.monotonic()
        self._rate_hz = 0.0
        self._last_armed = None
        port, baud = str(p['port']), int(p['baud'])
        self.stim = Stimulator(
            lambda on_packet, on_state: SerialLink(port, baud, on_packet, on_state),
            config, self._on_sample, self._on_event)
        self.create_subscription(Float64, 'stim/pulse_width', self._on_command, 10)
        # The services wait for the device's ACK (about 1 ms; at most ack_timeout_s):
        # the reader thread delivers it, so a single-threaded executor is enough.
        self.create_service(SetBool, 'stim/arm', self._on_arm)
        self.create_service(Trigger, 'stim/stop', self._on_stop)
        self.create_timer(0.02, self._check_timeout)
        self.create_timer(0.1, self._check_writers)
        self.create_timer(0.5, self._publish_armed)
        self.create_timer(1.0, self._publish_diagnostics)
        self.stim.start()
        self.get_logger().info(
            f'stim_bridge on {port}: limit {config.pw_limit_us:g} us, '
            f'{config.amplitude_ma:g} mA, {config.frequency_hz:g} Hz, '
            f'watchdog {config.watchdog_ms} ms, command timeout {config.command_timeout_s} s; '
            'disarmed until stim/arm')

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

    def _on_command(self, msg: Float64) -> None:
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
        writers = self.count_publishers('stim/pulse_width')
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
        stats = self.stim.link.stats()
        status = self.stim.status
        fault = Fault(status.fault).name if status and status.fault in (0, 1, 2, 3) else (
            str(status.fault) if status else 'unknown')
        level = 'OK'
        if not stats.connected or fault != 'NONE' or not self._writers_ok:
            level = 'ERROR'
        elif stats.decoder.bad or stats.decoder.lost:
            level = 'WARN'
        values = {
            'link': 'up' if stats.connected else 'down', 'port': self.stim.link.port,
            'state': State(self.stim.device_state).name, 'fault': fault,
            'frames_ok': stats.decoder.ok, 'frames_bad': stats.decoder.bad,
            'frames_lost': stats.decoder.lost, 'tx_frames': stats.tx_frames,
            'tx_errors': stats.tx_errors, 'connects': stats.connects,
            'disconnects': stats.disconnects, 'sample_rate_hz': f'{self._rate_hz:.2f}',
            'pw_limit_us': self.stim.config.pw_limit_us,
            'single_writer': self._writers_ok, 'last_error': stats.last_error,
            'last_reason': self._last_reason,
        }
        message = 'link up' if stats.connected else f'link down: {stats.last_error}'
        self._diag_pub.publish(conversions.diagnostic_array_msg(
            self.get_clock().now().to_msg(),
            [('stim_bridge: link', 'stimulator', level, message, values)]))


def main(args=None) -> int:
    """Run the stim_bridge node."""
    rclpy.init(args=args)
    node = None
    code = 0
    try:
        node = StimBridge()
        spin_until_shutdown(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ConfigError, ParameterException) as err:
        print(f'stim_bridge: error: bad parameter: {err}', file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            node.shutdown()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == '__main__':
    sys.exit(main())
