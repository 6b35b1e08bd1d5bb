# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The one parameter mechanism, through real node processes and rclpy's parameter services.

What ``ros2 param describe / set / get`` would show is asked here through the nodes'
own ``describe_parameters``, ``set_parameters`` and ``get_parameters`` services from a
client node in the test process (ros2cli is not installed here).
"""

from pathlib import Path
import sys

import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import DescribeParameters, GetParameters, SetParameters
import rclpy
from rclpy.node import Node

pytestmark = pytest.mark.ros

PROBE = str(Path(__file__).with_name('node_probe.py'))
SUBJECT = str(Path(__file__).resolve().parents[2] / 'config' / 'paper_S1.yaml')


class ParamClient(Node):
    """describe / set / get parameters of one remote node."""

    def __init__(self, target: str) -> None:
        super().__init__(f'param_client_{target}')
        self.describe_client = self.create_client(DescribeParameters,
                                                  f'{target}/describe_parameters')
        self.set_client = self.create_client(SetParameters, f'{target}/set_parameters')
        self.get_client = self.create_client(GetParameters, f'{target}/get_parameters')

    def _call(self, client, request):
        assert client.wait_for_service(timeout_sec=20.0), f'{client.srv_name} not served'
        future = client.call_async(request)
        rclpy.spin_until_future_complete(self, future, timeout_sec=10.0)
        assert future.done(), f'{client.srv_name} did not answer'
        return future.result()

    def describe(self, name: str):
        """Return the ParameterDescriptor of ``name``."""
        return self._call(self.describe_client,
                          DescribeParameters.Request(names=[name])).descriptors[0]

    def get(self, name: str) -> ParameterValue:
        """Return the ParameterValue of ``name`` (type and value)."""
        return self._call(self.get_client, GetParameters.Request(names=[name])).values[0]

    def set_value(self, name: str, value):
        """Set ``name`` to ``value`` with the ROS type of its Python type; return the result."""
        if isinstance(value, bool):
            typed = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
        elif isinstance(value, int):
            typed = ParameterValue(type=ParameterType.PARAMETER_INTEGER, integer_value=value)
        elif isinstance(value, float):
            typed = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=value)
        else:
            typed = ParameterValue(type=ParameterType.PARAMETER_STRING, string_value=value)
        request = SetParameters.Request(parameters=[Parameter(name=name, value=typed)])
        return self._call(self.set_client, request).results[0]


@pytest.fixture
def client(rclpy_nodes):
    def make(target: str) -> ParamClient:
        node = ParamClient(target)
        rclpy_nodes.append(node)
        return node
    return make


def _start(procs, name, args):
    proc = procs.start(name, [name, '--ros-args', *args])
    proc.wait_for(r'\[(INFO|WARN)\]', 30)
    return proc


def test_describe_shows_real_ranges_units_and_read_only(procs, tmp_path, client):
    _start(procs, 'angle_filter', [])
    _start(procs, 'recorder', ['-p', f'output:={tmp_path / "bag"}'])
    angle, recorder = client('angle_filter'), client('recorder')
    alpha = angle.describe('alpha')
    assert alpha.type == ParameterType.PARAMETER_DOUBLE and not alpha.dynamic_typing
    assert len(alpha.floating_point_range) == 1
    assert (alpha.floating_point_range[0].from_value, alpha.floating_point_range[0].to_value,
            alpha.floating_point_range[0].step) == (0.0, 1.0, 0.0)
    assert alpha.read_only is False and 'allowed (0, 1)' in alpha.description
    calibration = angle.describe('calibration_s')
    assert calibration.read_only is True
    assert 'allowed 0 to 60 s' in calibration.description
    assert calibration.additional_constraints == 'allowed 0 to 60 s'
    sign = angle.describe('sign')
    assert sign.type == ParameterType.PARAMETER_INTEGER and 'one of -1, 1' in sign.description
    _start(procs, 'stim_bridge', ['--params-file', SUBJECT, '-p', f'port:={tmp_path / "none"}'])
    bridge = client('stim_bridge')
    amplitude = bridge.describe('stimulation.amplitude_ma')
    assert (amplitude.floating_point_range[0].from_value,
            amplitude.floating_point_range[0].to_value) == (1.0, 50.0)
    assert amplitude.read_only and 'allowed 1 to 50 mA' in amplitude.description
    watchdog = bridge.describe('watchdog_ms')
    assert watchdog.type == ParameterType.PARAMETER_INTEGER
    assert (watchdog.integer_range[0].from_value, watchdog.integer_range[0].to_value,
            watchdog.integer_range[0].step) == (20, 1000, 0)
    split = recorder.describe('split_s')
    assert (split.floating_point_range[0].from_value,
            split.floating_point_range[0].to_value) == (0.0, 3600.0)
    assert recorder.describe('topics').type == ParameterType.PARAMETER_STRING_ARRAY


def test_rclpy_itself_refuses_out_of_range_and_wrong_type_and_read_only(procs, client):
    proc = _start(procs, 'angle_filter', [])
    angle = client('angle_filter')
    too_big = angle.set_value('alpha', 5.0)
    assert not too_big.successful
    assert 'out of range' in too_big.reason and 'Min: 0.0, Max: 1.0' in too_big.reason, \
        'the descriptor range (rclpy), not the node, must have refused it'
    integer = angle.set_value('alpha', 1)
    assert not integer.successful and 'Wrong parameter type' in integer.reason
    read_only = angle.set_value('calibration_s', 1.0)
    assert not read_only.successful and 'read-only' in read_only.reason
    value = angle.get('alpha')
    assert value.type == ParameterType.PARAMETER_DOUBLE and value.double_value == 0.95
    assert 'parameters changed' not in proc.output()


def test_open_range_end_is_refused_by_the_spec_and_a_live_change_applies(procs, client):
    proc = _start(procs, 'angle_filter', [])
    angle = client('angle_filter')
    edge = angle.set_value('alpha', 1.0)  # inside rclpy's closed range, outside (0, 1)
    assert not edge.successful and 'alpha=1.0 is out of range: allowed (0, 1)' in edge.reason
    accepted = angle.set_value('alpha', 0.9)
    assert accepted.successful, accepted.reason
    assert angle.get('alpha').double_value == 0.9
    proc.wait_for(r"parameters changed: \{'alpha': 0\.9\}", 5)


def test_a_double_subject_key_never_becomes_an_integer(procs, client):
    # ros2 param set /wiener_pid control.kp 1: the value is an integer; the key is a double.
    proc = procs.start('probe', [sys.executable, PROBE, 'subject', '--ros-args',
                                 '--params-file', SUBJECT])
    proc.wait_for('probe ready', 30)
    probe = client('probe')
    assert probe.describe('control.kp').type == ParameterType.PARAMETER_DOUBLE
    refused = probe.set_value('control.kp', 1)
    assert not refused.successful and 'Wrong parameter type' in refused.reason
    value = probe.get('control.kp')
    assert value.type == ParameterType.PARAMETER_DOUBLE and value.double_value == 0.0
    assert probe.set_value('control.kp', 1.0).successful
    value = probe.get('control.kp')
    assert value.type == ParameterType.PARAMETER_DOUBLE and value.double_value == 1.0
    frozen = probe.set_value('stimulation.pw_max_us', 200.0)
    assert not frozen.successful and 'read-only' in frozen.reason
    kp = probe.describe('control.kp')
    assert (kp.floating_point_range[0].from_value, kp.floating_point_range[0].to_value) == \
        (0.0, 1000.0)
    assert 'us per linear-block unit' in kp.description and not kp.read_only


def test_an_integer_for_a_double_in_the_params_file_is_refused_at_start(procs, tmp_path):
    path = tmp_path / 'subject.yaml'
    text = Path(SUBJECT).read_text()
    assert 'kp: 0.0' in text
    path.write_text(text.replace('kp: 0.0', 'kp: 1'), encoding='utf-8')
    proc = procs.start('probe', [sys.executable, PROBE, 'subject', '--ros-args',
                                 '--params-file', str(path)])
    assert proc.wait_exit(30) == 2
    proc.wait_for(r'parameter control\.kp: 1 is not a floating-point number \(write whole '
                  r'numbers with a decimal point: 1\.0, not 1\); allowed 0 to 1000', 1)


@pytest.mark.parametrize('name,args,text', [
    ('stim_bridge', ['--params-file', SUBJECT, '-p', 'watchdog_ms:=5'],
     r'watchdog_ms=5 is out of range: allowed 20 to 1000 ms'),
    ('stim_bridge', ['--params-file', SUBJECT, '-p', 'stimulation.amplitude_ma:=60.0'],
     r'stimulation\.amplitude_ma=60\.0 is out of range: allowed 1 to 50 mA'),
    ('recorder', ['-p', 'split_s:=4000.0'],
     r'split_s=4000\.0 is out of range: allowed 0 to 3600 s'),
    ('angle_filter', ['-p', 'accel_axis:=w'], r"accel_axis='w' is not allowed: one of x, y, z"),
])
def test_a_bad_start_value_exits_2_naming_value_and_range(procs, name, args, text):
    proc = procs.start(name, [name, '--ros-args', *args])
    assert proc.wait_exit(30) == 2
    proc.wait_for(r'bad parameter: .*' + text, 1)
    assert 'Traceback' not in proc.output()


def test_ros2_param_set_wiener_pid_control_kp_1_is_refused_and_kp_stays_a_double(
        procs, client):
    # The case found on a real install, on the real node (live gains need check mode).
    proc = _start(procs, 'wiener_pid', ['--params-file', SUBJECT, '-p', 'check_mode:=true'])
    proc.wait_for('wiener_pid for paper_S1', 30)
    controller = client('wiener_pid')
    refused = controller.set_value('control.kp', 1)
    assert not refused.successful and 'Wrong parameter type' in refused.reason
    value = controller.get('control.kp')
    assert value.type == ParameterType.PARAMETER_DOUBLE and value.double_value == 0.0
    assert controller.set_value('control.kp', 1.0).successful
    assert controller.get('control.kp').type == ParameterType.PARAMETER_DOUBLE
