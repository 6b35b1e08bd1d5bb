# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The angle_filter node as a process: topics, stamps, NaN handling, calibrate service.

The test process plays the bridge: it publishes sensor_msgs/Imu with synthetic stamps
(100 Hz in stamp time, sent a little faster than real time) and listens to
``wrist/angle`` and ``joint_states``. Every wait is a spin_once loop with a deadline.
"""

import math
import re
import time

from diagnostic_msgs.msg import DiagnosticArray
import pytest
import rclpy
from rclpy.node import Node
from sensor_msgs.msg import Imu, JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from wrist_fes.errors import ConfigError
from wrist_fes.estimation.imu import ImuReading, STANDARD_GRAVITY
from wrist_fes.nodes.angle_filter import config_from_parameters, PARAMETERS
from wrist_fes.nodes.conversions import imu_msg_from_reading

G = STANDARD_GRAVITY
DT = 0.01
T0_SEC = 1_700_000_000  # an epoch-sized stamp: float seconds would lose nanoseconds here
T0_NSEC = 123_456_789
BIAS_RAD_S = 0.02  # a gyro bias the start-up calibration must remove


def stamp_ns(k: int) -> int:
    """Return sample k's stamp in integer nanoseconds."""
    return T0_SEC * 1_000_000_000 + T0_NSEC + k * 10_000_000


def imu_msg(k: int, angle_deg: float, rate_dps: float = 0.0, nan: bool = False,
            offset_g=(0.0, 0.0, 0.0)) -> Imu:
    """Return an Imu message at flexion ``angle_deg``; ``offset_g``: zero-g offsets (g)."""
    th = math.radians(angle_deg)
    ax = math.nan if nan else G * (math.sin(th) + offset_g[0])
    reading = ImuReading(0.0, (ax, G * offset_g[1], G * (math.cos(th) + offset_g[2])),
                         (0.0, math.radians(rate_dps) + BIAS_RAD_S, 0.0))
    msg = imu_msg_from_reading(reading, 'imu_link', 1e-4, 1e-6)
    ns = stamp_ns(k)
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)
    return msg


class Bench(Node):
    """Publishes imu/data_raw, records wrist/angle and joint_states, calls calibrate."""

    def __init__(self) -> None:
        super().__init__('angle_filter_test_bench')
        self.pub = self.create_publisher(Imu, 'imu/data_raw', 10)
        self.angles: list[float] = []
        self.joints: list[tuple[int, float, float]] = []  # (stamp ns, rad, rad/s)
        self.create_subscription(Float64, 'wrist/angle', self._on_angle, 100)
        self.create_subscription(JointState, 'joint_states', self._on_joint, 100)
        self.diagnostics: list[dict] = []
        self.create_subscription(DiagnosticArray, 'diagnostics', self._on_diagnostics, 10)
        self.client = self.create_client(Trigger, 'angle_filter/calibrate')
        self.k = 0
        self.offset_g = (0.0, 0.0, 0.0)  # zero-g offsets of the simulated sensor, g

    def _on_angle(self, msg: Float64) -> None:
        self.angles.append(msg.data)

    def _on_joint(self, msg: JointState) -> None:
        assert list(msg.name) == ['wrist_flexion']
        ns = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
        self.joints.append((ns, msg.position[0], msg.velocity[0]))

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name == 'angle_filter: wrist angle':
                self.diagnostics.append({kv.key: kv.value for kv in status.values})

    def spin_until(self, done, timeout: float) -> bool:
        """Spin until ``done()`` is true or ``timeout`` (s) passes; return done()."""
        deadline = time.monotonic() + timeout
        while not done() and time.monotonic() < deadline:
            rclpy.spin_once(self, timeout_sec=0.01)
        return bool(done())

    def wait_connected(self) -> None:
        """Wait until the node's subscription and publishers have matched ours."""
        assert self.spin_until(lambda: self.pub.get_subscription_count() >= 1
                               and self.count_publishers('joint_states') >= 1
                               and self.count_publishers('wrist/angle') >= 1, 20.0), \
            'angle_filter did not connect'
        assert self.client.wait_for_service(timeout_sec=10.0)

    def feed(self, n: int, angle_deg, rate_dps: float = 0.0, nan: bool = False,
             until=None) -> list[int]:
        """
        Publish ``n`` samples (fewer if ``until()`` turns true).

        ``angle_deg`` and ``rate_dps`` are numbers or functions of the sample index.

        :returns: the stamps (ns) sent.
        """
        sent = []
        next_t = time.monotonic()
        for _ in range(n):
            if until is not None and until():
                break
            angle = angle_deg(self.k) if callable(angle_deg) else angle_deg
            rate = rate_dps(self.k) if callable(rate_dps) else rate_dps
            self.pub.publish(self.make_msg(self.k, angle, rate, nan))
            sent.append(stamp_ns(self.k))
            self.k += 1
            next_t += DT  # 100 Hz, as the bridge; replies are taken in while waiting
            while time.monotonic() < next_t:
                rclpy.spin_once(self, timeout_sec=max(0.0, next_t - time.monotonic()))
        return sent

    def make_msg(self, k: int, angle: float, rate: float, nan: bool) -> Imu:
        """Return sample k in wrist_fes's axis convention."""
        return imu_msg(k, angle, rate, nan, self.offset_g)

    def wait_echo(self, stamp: int, timeout: float = 10.0) -> bool:
        """Wait until joint_states carries ``stamp`` (the node has processed it)."""
        return self.spin_until(lambda: any(j[0] == stamp for j in self.joints[-5:]), timeout)

    def feed_rest_until_calibrated(self, angle_deg: float) -> list[int]:
        """Feed rest samples until the first angle arrives (start-up calibration done)."""
        sent = self.feed(1000, angle_deg, until=lambda: bool(self.joints))
        assert self.joints, 'no angle after 10 s of rest samples'
        return sent

    def calibrate(self) -> Trigger.Response:
        """Call angle_filter/calibrate and return the response."""
        future = self.client.call_async(Trigger.Request())
        assert self.spin_until(future.done, 10.0), 'calibrate did not answer'
        return future.result()


@pytest.fixture
def bench(rclpy_nodes):
    rclpy_nodes.append(Bench())
    return rclpy_nodes[-1]


def start_filter(procs):
    proc = procs.start('angle_filter', ['angle_filter', '--ros-args', '-p', 'calibration_s:=0.5'])
    proc.wait_for(r'angle_filter ready')
    return proc


@pytest.mark.ros
def test_node_publishes_tared_bias_free_angle_with_the_imu_stamp(procs, bench):
    proc = start_filter(procs)
    bench.wait_connected()
    rest = bench.feed_rest_until_calibrated(5.0)  # at rest at 5 deg: becomes the 0 deg tare
    proc.wait_for(r'calibrated over 0\.50 s', timeout=5)
    k0 = bench.k
    ramp_sent = bench.feed(100, lambda k: 5.0 + 0.3 * (k - k0 + 1), 30.0)  # +30 deg in 1 s
    held = bench.feed(100, 35.0)
    assert bench.wait_echo(held[-1])
    sent = set(rest) | set(ramp_sent) | set(held)
    stamps = [j[0] for j in bench.joints]
    assert min(stamps) >= rest[50], 'an angle was published before the calibration finished'
    assert set(stamps) <= sent, 'a joint_states stamp differs from every IMU stamp sent'
    assert bench.angles[-1] == pytest.approx(30.0, abs=0.01)
    assert bench.joints[-1][1] == pytest.approx(math.radians(30.0), abs=2e-4)
    ramp = [j for j in bench.joints if rest[-1] < j[0] < held[0]]
    assert ramp and all(v == pytest.approx(math.radians(30.0), abs=1e-6) for _, _, v in ramp)
    assert len(bench.angles) == len(bench.joints)


@pytest.mark.ros
def test_nan_input_stops_the_angle_until_data_is_good_again(procs, bench):
    start_filter(procs)
    bench.wait_connected()
    bench.feed_rest_until_calibrated(10.0)
    good = bench.feed(30, 10.0)
    nans = bench.feed(60, 10.0, nan=True)
    again = bench.feed(30, 12.0)
    assert bench.wait_echo(again[-1])
    stamps = {j[0] for j in bench.joints}
    assert stamps & set(good) and stamps & set(again)
    assert not stamps & set(nans), 'an angle was published for a NaN sample'
    assert len(bench.angles) == len(bench.joints)
    assert all(math.isfinite(a) for a in bench.angles)
    # ... and the skipped samples are counted in diagnostics (1 Hz).
    assert bench.spin_until(lambda: bench.diagnostics and int(
        bench.diagnostics[-1]['count_rejected_nonfinite']) > 0, 3.0)
    last = bench.diagnostics[-1]
    assert 0 < int(last['count_rejected_nonfinite']) <= len(nans)
    assert last['calibration'] == 'done'


@pytest.mark.ros
def test_calibrate_service_refuses_while_moving_and_accepts_at_rest(procs, bench):
    start_filter(procs)
    bench.wait_connected()
    bench.feed_rest_until_calibrated(0.0)
    # A 2 Hz wobble of +-5 deg: rate +-63 deg/s, well above rest_rate_threshold_dps.
    w = 4.0 * math.pi
    wobble = bench.feed(60, lambda k: 5.0 * math.sin(w * k * DT),
                        lambda k: 5.0 * w * math.cos(w * k * DT))
    assert bench.wait_echo(wobble[-1])
    refused = bench.calibrate()
    assert not refused.success
    assert 'moving' in refused.message and 'rest_rate_threshold_dps' in refused.message
    still = bench.feed(60, 20.0)
    assert bench.wait_echo(still[-1])
    accepted = bench.calibrate()
    assert accepted.success, accepted.message
    assert 'tare +20.00 deg' in accepted.message
    after = bench.feed(100, 25.0)
    assert bench.wait_echo(after[-1])
    assert bench.angles[-1] == pytest.approx(5.0, abs=0.1)


def test_calibrate_refuses_while_stimulation_is_delivered(procs, bench):
    start_filter(procs)
    bench.wait_connected()
    bench.feed_rest_until_calibrated(0.0)
    applied = bench.create_publisher(Float64, 'stim/applied_pulse_width', 10)
    assert bench.spin_until(lambda: applied.get_subscription_count() >= 1, 10.0)
    applied.publish(Float64(data=150.0))  # the wrist held still at 20 deg by stimulation
    held = bench.feed(60, 20.0)
    assert bench.wait_echo(held[-1])
    refused = bench.calibrate()
    assert not refused.success
    assert 'stimulation was delivered' in refused.message and 'unchanged' in refused.message
    after = bench.feed(100, 20.0)  # the filter has settled on the step from 0 deg
    assert bench.wait_echo(after[-1])
    assert bench.angles[-1] == pytest.approx(20.0, abs=0.2)  # the tare did not change


@pytest.mark.ros
@pytest.mark.parametrize('arg,text', [
    ('alpha:=1.5', r'alpha=1\.5 is out of range: allowed \(0, 1\)'),
    ('calibration_s:=2', r'parameter calibration_s: .*allowed 0 to 60'),
    ('gyro_axis:=x', r'gyro_axis=.x. equals accel_axis'),
])
def test_bad_parameter_exits_nonzero_naming_it(procs, arg, text):
    proc = procs.start('angle_filter', ['angle_filter', '--ros-args', '-p', arg])
    assert proc.wait_exit(timeout=30) != 0
    proc.wait_for(text, timeout=1)


def _defaults():
    return {spec.name: spec.default for spec in PARAMETERS}


def test_default_parameters_give_the_paper_filter():
    config, calibration_s = config_from_parameters(_defaults())
    assert config.alpha == 0.95 and config.nominal_dt_s == pytest.approx(0.01)
    assert (config.accel_axis, config.gyro_axis, config.sign) == ('x', 'y', 1)
    assert calibration_s == 2.0


@pytest.mark.parametrize('name,value,text', [
    ('nominal_rate_hz', 0.5, r'nominal_rate_hz=0\.5 is out of range: allowed 1 to 1000 Hz'),
    ('calibration_s', 61.0, r'calibration_s=61\.0 is out of range: allowed 0 to 60 s'),
    ('accel_norm_tolerance_g', 0.0, r'accel_norm_tolerance_g=0\.0 is out of range'),
])
def test_parameter_mapping_rejects_bad_values_naming_them(name, value, text):
    with pytest.raises(ConfigError, match=text):
        config_from_parameters({**_defaults(), name: value})


SENSOR_OFFSET_G = (0.025, 0.0, -0.040)


def hold(bench: Bench, angle_deg: float) -> float:
    """Hold ``angle_deg`` for 2 s (10 filter time constants); return the last angle."""
    held = bench.feed(200, angle_deg)
    assert bench.wait_echo(held[-1])
    return bench.angles[-1]


def feed_slow_arc(bench: Bench, peak_deg: float = 60.0, rate_dps: float = 30.0) -> float:
    """
    Flex slowly 0 -> peak -> 0 deg (what the identification ramps do), then rest 1 s.

    The gyro reads the same motion as the accelerometer (a physical movement).

    :returns: the angle published at the end of 1 s at the peak (deg).
    """
    n = int(round(peak_deg / rate_dps * 100))
    k0 = bench.k
    bench.feed(n, lambda k: rate_dps * (k - k0) * DT, rate_dps)
    top = bench.feed(100, peak_deg)
    assert bench.wait_echo(top[-1])
    at_peak = bench.angles[-1]
    k1 = bench.k
    bench.feed(n, lambda k: peak_deg - rate_dps * (k - k1) * DT, -rate_dps)
    still = bench.feed(100, 0.0)
    assert bench.wait_echo(still[-1])
    return at_peak


@pytest.mark.ros
def test_calibrate_applies_arc_offsets_and_rest_stays_zero(procs, bench):
    proc = start_filter(procs)
    bench.wait_connected()
    bench.offset_g = SENSOR_OFFSET_G
    bench.feed_rest_until_calibrated(0.0)
    assert abs(feed_slow_arc(bench) - 60.0) > 1.0  # the offsets bend the angle at 60 deg
    answer = bench.calibrate()
    assert answer.success, answer.message
    found = re.search(r'accel offsets from the arc applied: x ([-+.\d]+) mg, y ([-+.\d]+) mg, '
                      r'z ([-+.\d]+) mg \(span ([.\d]+) deg', answer.message)
    assert found, answer.message
    x, y, z, span = (float(v) for v in found.groups())
    assert x == pytest.approx(25.0, abs=1.0) and z == pytest.approx(-40.0, abs=1.0)
    assert y == 0.0 and span == pytest.approx(60.0, abs=2.0)
    proc.wait_for(r'angle_filter/calibrate: calibrated: .*accel offsets from the arc applied')
    rest = bench.feed(30, 0.0)
    assert bench.wait_echo(rest[-1])
    assert bench.angles[-1] == pytest.approx(0.0, abs=0.05)  # no jump at rest
    assert hold(bench, 40.0) == pytest.approx(40.0, abs=0.1)
    assert bench.spin_until(lambda: bench.diagnostics and bench.diagnostics[-1].get(
        'accel_offsets_source') == 'arc', 3.0)
    last = bench.diagnostics[-1]
    assert last['arc_offsets'] == 'arc offsets on' and 'applied' in last['arc_last_calibrate']


@pytest.mark.ros
def test_bench_offsets_parameter_wins_over_the_arc(procs, bench):
    proc = procs.start('angle_filter', [
        'angle_filter', '--ros-args', '-p', 'calibration_s:=0.5',
        '-p', 'accel_offset_g:=[0.025, 0.0, -0.04]'])
    proc.wait_for(r'angle_filter ready.*arc offsets not applied: accel_offset_g is set')
    bench.wait_connected()
    bench.offset_g = SENSOR_OFFSET_G
    bench.feed_rest_until_calibrated(0.0)
    feed_slow_arc(bench)
    answer = bench.calibrate()
    assert answer.success, answer.message
    assert 'arc offsets not applied: accel_offset_g is set' in answer.message
    assert 'applied: x' not in answer.message
    assert hold(bench, 40.0) == pytest.approx(40.0, abs=0.1)
    assert bench.spin_until(lambda: bench.diagnostics and bench.diagnostics[-1].get(
        'accel_offsets_source') == 'parameter', 3.0)
    assert bench.diagnostics[-1]['accel_offset_mg'] == '+25.0, +0.0, -40.0'


@pytest.mark.ros
def test_calibrate_without_enough_arc_keeps_offsets_and_says_why(procs, bench):
    start_filter(procs)
    bench.wait_connected()
    bench.offset_g = SENSOR_OFFSET_G
    bench.feed_rest_until_calibrated(0.0)
    feed_slow_arc(bench, peak_deg=20.0)  # 20 deg: below the 30 deg the fit needs
    answer = bench.calibrate()
    assert answer.success, answer.message
    assert 'arc offsets not applied: not enough arc' in answer.message
    assert abs(hold(bench, 40.0) - 40.0) > 0.5  # offsets unchanged (none)


class ForeignBench(Bench):
    """Plays a third-party IMU driver: x is our z, y our -x, z our -y, on foreign/imu."""

    def __init__(self) -> None:
        super().__init__()
        self.pub = self.create_publisher(Imu, 'foreign/imu', 10)

    def make_msg(self, k: int, angle: float, rate: float, nan: bool) -> Imu:
        msg = imu_msg(k, angle, rate, nan, self.offset_g)
        a, w = msg.linear_acceleration, msg.angular_velocity
        a.x, a.y, a.z = a.z, -a.x, -a.y
        w.x, w.y, w.z = w.z, -w.x, -w.y
        return msg


# 'y' quoted: unquoted, ROS parameter YAML reads y as true
FOREIGN_AXES = ['-p', "accel_axis:='y'", '-p', 'gyro_axis:=z', '-p', 'sign:=-1']


@pytest.fixture
def foreign_bench(rclpy_nodes):
    rclpy_nodes.append(ForeignBench())
    return rclpy_nodes[-1]


@pytest.mark.ros
def test_foreign_driver_convention_gives_the_same_angle(procs, foreign_bench):
    bench = foreign_bench
    proc = procs.start('angle_filter', ['angle_filter', '--ros-args', '-p', 'calibration_s:=0.5',
                                        '-p', 'imu_topic:=foreign/imu', *FOREIGN_AXES])
    proc.wait_for(r'angle_filter ready.*waiting for foreign/imu')
    bench.wait_connected()
    bench.feed_rest_until_calibrated(5.0)
    k0 = bench.k
    bench.feed(100, lambda k: 5.0 + 0.3 * (k - k0 + 1), 30.0)
    held = bench.feed(100, 35.0)
    assert bench.wait_echo(held[-1])
    assert bench.angles[-1] == pytest.approx(30.0, abs=0.01)  # as in our own convention
    assert bench.joints[-1][1] == pytest.approx(math.radians(30.0), abs=2e-4)


@pytest.mark.ros
def test_wrong_axis_mapping_is_an_error_not_an_angle(procs, foreign_bench):
    bench = foreign_bench
    proc = procs.start('angle_filter', ['angle_filter', '--ros-args', '-p', 'calibration_s:=0.5',
                                        '-p', 'imu_topic:=foreign/imu'])  # our axes: wrong here
    proc.wait_for(r'angle_filter ready')
    assert bench.spin_until(lambda: bench.pub.get_subscription_count() >= 1, 20.0)
    bench.feed(300, 5.0, until=lambda: proc.popen.poll() is not None)
    assert proc.wait_exit(10) == 2  # ExitCode.BAD_PARAMETER
    assert re.search(r'IMU axis mapping: does not fit gravity at rest: accel_axis=x gives a '
                     r'resting tilt of [+-]\d+\.\d deg', proc.output())
    assert bench.angles == [] and bench.joints == []
