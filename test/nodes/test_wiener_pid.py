# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The wiener_pid node as a process: commands, guards, resume rule, parameters, bad files.

The test process plays the rest of the graph: it publishes ``wrist/angle`` (100 Hz),
``wrist/reference`` and ``stim/armed``, and listens to ``stim/pulse_width`` and
``diagnostics``. Every wait is a spin_once loop with a deadline (no fixed sleeps).
"""

from collections.abc import Callable
import math
from pathlib import Path
import re
import time

from diagnostic_msgs.msg import DiagnosticArray
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
import rclpy
from rclpy.node import Node
from std_msgs.msg import Bool, Float64, Float64MultiArray

from wrist_fes.control.verification import fingerprint, verified
from wrist_fes.storage.subject import paper_subject, write_subject

REPO = Path(__file__).resolve().parents[2]
S1 = paper_subject('S1')
PW_MAX = S1['stimulation.pw_max_us']


class Bench(Node):
    """Publishes angle, reference and armed; records commands and diagnostics."""

    def __init__(self) -> None:
        super().__init__('wiener_pid_test_bench')
        self.angle_pub = self.create_publisher(Float64, 'wrist/angle', 10)
        self.ref_pub = self.create_publisher(Float64, 'wrist/reference', 10)
        self.armed_pub = self.create_publisher(Bool, 'stim/armed', 10)
        self.commands: list[tuple[float, float]] = []  # (receive time, us)
        self.diagnostics: list[str] = []
        self.state_labels: str | None = None
        self.create_subscription(Float64, 'stim/pulse_width', self._on_command, 100)
        self.create_subscription(DiagnosticArray, 'diagnostics', self._on_diag, 10)
        self.create_subscription(Float64MultiArray, 'wiener_pid/state', self._on_state, 10)
        self.params = self.create_client(SetParameters, 'wiener_pid/set_parameters')
        self.angle = 10.0
        self.streaming = True
        self.create_timer(0.01, self._stream)

    def _stream(self) -> None:
        if self.streaming:
            self.angle_pub.publish(Float64(data=self.angle))

    def _on_command(self, msg: Float64) -> None:
        self.commands.append((time.monotonic(), msg.data))

    def _on_diag(self, msg: DiagnosticArray) -> None:
        self.diagnostics += [s.message for s in msg.status if s.name.startswith('wiener_pid')]

    def _on_state(self, msg: Float64MultiArray) -> None:
        self.state_labels = msg.layout.dim[0].label

    def spin_until(self, done: Callable[[], bool], timeout: float, what: str) -> None:
        """Spin until ``done()``; fail naming ``what`` after ``timeout`` s."""
        deadline = time.monotonic() + timeout
        while not done():
            assert time.monotonic() < deadline, f'timed out waiting for {what}'
            rclpy.spin_once(self, timeout_sec=0.01)

    def commands_since(self, t: float) -> list[float]:
        """Return the commands (us) received after monotonic time ``t``."""
        return [us for when, us in self.commands if when > t]

    def wait_commands(self, predicate: Callable[[float], bool], count: int, timeout: float,
                      what: str) -> list[float]:
        """Wait for ``count`` consecutive new commands satisfying ``predicate``."""
        start = time.monotonic()

        def done() -> bool:
            recent = self.commands_since(start)[-count:]
            return len(recent) == count and all(predicate(us) for us in recent)
        self.spin_until(done, timeout, what)
        return self.commands_since(start)

    def wait_diagnostic(self, text: str, timeout: float = 5.0) -> str:
        """Wait for a diagnostics message containing ``text``; return it."""
        start = len(self.diagnostics)
        self.spin_until(lambda: any(text in m for m in self.diagnostics[start:]), timeout,
                        f'diagnostics containing {text!r}')
        return next(m for m in self.diagnostics[start:] if text in m)

    def set_parameter(self, name: str, value):
        """Call wiener_pid/set_parameters with one double or bool; return the result."""
        assert self.params.wait_for_service(timeout_sec=10.0)
        if isinstance(value, bool):
            typed = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
        else:
            typed = ParameterValue(type=ParameterType.PARAMETER_DOUBLE,
                                   double_value=float(value))
        request = SetParameters.Request(parameters=[Parameter(name=name, value=typed)])
        future = self.params.call_async(request)
        self.spin_until(future.done, 10.0, f'set_parameters {name}')
        return future.result().results[0]


@pytest.fixture
def bench(rclpy_nodes):
    rclpy_nodes.append(Bench())
    return rclpy_nodes[-1]


def _start(procs, tmp_path, values=S1, check_mode=False):
    path = write_subject(tmp_path / 'S1.yaml', values if check_mode else verified(values))
    extra = ['-p', 'check_mode:=true'] if check_mode else []
    proc = procs.start('wiener_pid', ['wiener_pid', '--ros-args', '--params-file', str(path),
                                      *extra])
    proc.wait_for(r'wiener_pid for paper_S1')
    return proc


def _connected(bench: Bench) -> None:
    bench.spin_until(lambda: bench.angle_pub.get_subscription_count() >= 1
                     and bench.ref_pub.get_subscription_count() >= 1
                     and bench.armed_pub.get_subscription_count() >= 1
                     and bench.count_publishers('stim/pulse_width') >= 1
                     # matched both ways: the graph can list wiener_pid's publisher
                     # before this node's subscription is matched to it (CI)
                     and len(bench.commands) > 0, 20.0,
                     'wiener_pid to connect')


def _running(bench: Bench) -> list[float]:
    bench.armed_pub.publish(Bool(data=True))
    bench.ref_pub.publish(Float64(data=30.0))
    return bench.wait_commands(lambda us: us > 0.0, 10, 5.0, 'non-zero pulse widths')


@pytest.mark.ros
def test_commands_follow_angle_and_reference_within_limits(procs, tmp_path, bench):
    _start(procs, tmp_path)
    _connected(bench)
    zeros = bench.wait_commands(lambda us: us == 0.0, 10, 5.0, 'zeros before arming')
    assert zeros, 'no command before the reference'
    started = time.monotonic()
    _running(bench)
    window = time.monotonic()
    bench.spin_until(lambda: time.monotonic() > window + 1.0, 3.0, 'one second of commands')
    during = bench.commands_since(started)
    assert all(math.isfinite(us) and 0.0 <= us <= PW_MAX for us in during)
    rate = len(bench.commands_since(window)) / (time.monotonic() - window)
    assert 40.0 <= rate <= 60.0, f'{rate:.1f} commands/s, expected 50'
    assert bench.state_labels.split(',') == [
        'reference_deg', 'measurement_deg', 'x_ref', 'x_meas', 'error', 'p', 'i', 'd',
        'feedforward_us', 'output_us', 'angle_age_s']


@pytest.mark.ros
def test_stale_angle_gives_zero_and_resumes_only_on_a_new_reference(procs, tmp_path, bench):
    _start(procs, tmp_path)
    _connected(bench)
    _running(bench)
    bench.streaming = False
    zeros = bench.wait_commands(lambda us: us == 0.0, 10, 3.0, 'zeros on stale feedback')
    assert len(zeros) >= 10  # the timer keeps publishing 0 at 50 Hz without angles
    assert 'stale' in bench.wait_diagnostic('stale')
    bench.streaming = True
    bench.wait_diagnostic('waiting for a new reference')
    held = bench.wait_commands(lambda us: us == 0.0, 20, 3.0, 'zeros after the cause cleared')
    assert all(us == 0.0 for us in held)
    bench.ref_pub.publish(Float64(data=30.0))
    bench.wait_commands(lambda us: us > 0.0, 5, 3.0, 'control after a new reference')


@pytest.mark.ros
def test_over_angle_and_disarm_give_zero(procs, tmp_path, bench):
    _start(procs, tmp_path)
    _connected(bench)
    _running(bench)
    bench.angle = S1['safety.angle_max_deg'] + 2.0
    bench.wait_commands(lambda us: us == 0.0, 5, 3.0, 'zeros above angle_max')
    assert 'safety.angle_max_deg' in bench.wait_diagnostic('safety limit')
    bench.angle = 10.0
    bench.ref_pub.publish(Float64(data=30.0))
    bench.wait_commands(lambda us: us > 0.0, 5, 3.0, 'control after a new reference')
    bench.armed_pub.publish(Bool(data=False))
    bench.wait_commands(lambda us: us == 0.0, 5, 3.0, 'zeros when disarmed')


@pytest.mark.ros
def test_parameter_set_validates_live_gains(procs, tmp_path, bench):
    proc = _start(procs, tmp_path, check_mode=True)  # live gain changes: check mode only
    assert 'check mode: these gains are not verified' in proc.wait_for('check mode').string
    _connected(bench)
    refused = bench.set_parameter('control.kp', -1.0)
    assert not refused.successful and 'control.kp' in refused.reason
    assert 'Min: 0.0, Max: 1000.0' in refused.reason  # rclpy's range check (nodes/params.py)
    read_only = bench.set_parameter('stimulation.pw_max_us', 350.0)
    assert not read_only.successful and 'read-only' in read_only.reason
    accepted = bench.set_parameter('control.kp', 0.2)
    assert accepted.successful, accepted.reason
    with_ff = bench.set_parameter('control.offset_us', 100.0)  # the file has feedforward on
    assert not with_ff.successful and 'needs feedforward=false' in with_ff.reason
    assert bench.set_parameter('control.feedforward', False).successful
    assert bench.set_parameter('control.offset_us', 100.0).successful
    too_big = bench.set_parameter('control.offset_us', 300.0)
    assert not too_big.successful and 'below pw_max_us=277' in too_big.reason


@pytest.mark.ros
@pytest.mark.parametrize('change,key', [
    ({'stimulation.pw_max_us': 600.0}, 'stimulation.pw_max_us'),
    ({'control.kp': -0.5}, 'control.kp'),
    ({'safety.angle_max_deg': 120.0}, 'safety.angle_max_deg'),
    ('drop control.ki', 'control.ki'),
    ({'control.kd': 'fast'}, 'control.kd'),
])
def test_bad_subject_values_are_refused_at_start(procs, tmp_path, change, key):
    path = write_subject(tmp_path / 'S1.yaml', S1)
    lines = path.read_text().splitlines()
    leaf = key.split('.')[1]
    at = next(k for k, line in enumerate(lines) if line.strip().startswith(f'{leaf}:'))
    if isinstance(change, dict):
        value = change[key]
        text = f"'{value}'" if isinstance(value, str) else repr(value)
        lines[at] = f'      {leaf}: {text}'
    else:
        del lines[at]
    path.write_text('\n'.join(lines) + '\n')
    proc = procs.start('wiener_pid', ['wiener_pid', '--ros-args', '--params-file', str(path)])
    code = proc.wait_exit(timeout=30)
    assert code != 0
    assert key in proc.output()
    assert 'no stimulation sent' in proc.output()


@pytest.mark.ros
def test_live_gain_changes_are_refused_outside_check_mode(procs, tmp_path, bench):
    _start(procs, tmp_path)
    _connected(bench)
    refused = bench.set_parameter('control.kp', 0.2)
    assert not refused.successful and 'verified on the person' in refused.reason


@pytest.mark.ros
@pytest.mark.parametrize('case', ['shipped', 'never verified', 'edited after the check'])
def test_unverified_gains_are_refused_with_what_to_run(procs, tmp_path, case):
    if case == 'shipped':
        path = REPO / 'config' / 'paper_S1.yaml'
    elif case == 'never verified':
        path = write_subject(tmp_path / 'S1.yaml', S1)
    else:
        stamped = verified(S1)
        path = write_subject(tmp_path / 'S1.yaml', {**stamped, 'control.kp': 0.9})
        assert stamped['control.verified'] == fingerprint(S1)
    proc = procs.start('wiener_pid', ['wiener_pid', '--ros-args', '--params-file', str(path)])
    assert proc.wait_exit(timeout=30) == 2
    out = proc.output()
    assert 'closed-loop control refused' in out and 'wrist-fes check' in out
    assert ('changed since' in out) == (case == 'edited after the check')
    assert 'no stimulation sent' in out


WAITING = (r'\[INFO\] .*0 us: no reference yet: armed and the angle is fine; waiting for a '
           r'reference on wrist/reference \(deg\), e\.g\. ros2 topic pub --once -w 1 '
           r'--keep-alive 1\.0 /wrist/reference')


def test_armed_without_a_reference_says_once_that_it_waits_for_one(procs, tmp_path, bench):
    proc = _start(procs, tmp_path)
    _connected(bench)
    bench.spin_until(lambda: '0 us: stimulator not armed' in proc.output(), 10, 'not armed')
    for _ in range(3):  # stim/armed comes at 2 Hz from the bridge: repeats change nothing
        bench.armed_pub.publish(Bool(data=True))
        bench.wait_commands(lambda us: us == 0.0, 20, 5.0, 'zero commands while waiting')
    bench.spin_until(lambda: re.search(WAITING, proc.output()), 5, 'the waiting line')
    assert len(re.findall(WAITING, proc.output())) == 1, proc.output()[-2000:]


def test_a_reference_sent_before_the_controller_started_is_not_replayed(procs, tmp_path,
                                                                        bench):
    # wrist/reference is volatile (docs/architecture.md): a late or restarted controller
    # never receives a reference that was published before it existed.
    late = bench.create_publisher(Float64, 'wrist/reference', 10)
    late.publish(Float64(data=30.0))
    proc = _start(procs, tmp_path)
    _connected(bench)
    bench.armed_pub.publish(Bool(data=True))
    bench.wait_commands(lambda us: us == 0.0, 50, 10.0, '1 s of zero commands')
    bench.spin_until(lambda: re.search(WAITING, proc.output()), 5, 'the waiting line')
    assert 'control running' not in proc.output()
