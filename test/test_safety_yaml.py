# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Hard limits over the YAML path (issue 7): whatever a subject file says, never above 350 us.

A subject file's ``stimulation.pw_max_us`` is either refused at load with a
ConfigError naming the key, or accepted at or below 350 us; it is the bridge's one
pulse-width limit (sent to the device with CONFIGURE) and bounds every command. The
process tests start the real stim_bridge with such files against the virtual device.
"""

import math
from pathlib import Path
import sys
import time
from typing import Any

from harness.events import DeviceClock, EventTail
from harness.waiting import wait_until
from hypothesis import given, HealthCheck, settings, strategies as st
import numpy as np
import pytest
from std_msgs.msg import Float64

from wrist_fes.errors import ConfigError
from wrist_fes.link.stimulator import StimConfig
from wrist_fes.nodes.operator import OperatorThread
from wrist_fes.protocol.command_guard import sanitize_pulse_width
from wrist_fes.protocol.v1 import PW_HARD_LIMIT_US
from wrist_fes.sim import realtime
from wrist_fes.storage.subject import load_subject, paper_subject, SCHEMA_BY_NAME
from wrist_fes.storage.subject import subject_yaml_text

import yaml

KEY = 'stimulation.pw_max_us'
RANGE_TEXT = f'{SCHEMA_BY_NAME[KEY].range_text()} us'  # '1 to 350 us'
S1 = paper_subject('S1')
BIN = Path(sys.executable).parent

yaml_values = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True), st.integers(-10**12, 10**12),
    st.booleans(), st.none(), st.text(max_size=8),
    st.lists(st.floats(min_value=0.0, max_value=400.0), max_size=3),
    st.dictionaries(st.sampled_from(['us', 'value']), st.integers(0, 400), max_size=2))
# Scalars as a person might type them; YAML 1.1 reads some as strings (1e3), some as ints.
yaml_literals = st.one_of(
    st.sampled_from(['350', '350.0', '350.0000001', '351', '600', '-1', '0', '0.5', '1',
                     '1e3', '3.5e2', '0x15E', '0o536', '.inf', '-.inf', '.nan', '~', 'null',
                     'yes', 'off', "'200'", '"277.0"', '[277]', '{a: 1}', '277 us', '2_77']),
    st.from_regex(r'\A-?[0-9]{1,4}(\.[0-9]{0,3})?([eE][+-]?[0-9])?\Z'))


def _subject_text(pw_max_line: str) -> str:
    """Return the S1 subject file with its pw_max_us line replaced by ``pw_max_line``."""
    lines = subject_yaml_text(S1).splitlines()
    at = next(k for k, line in enumerate(lines) if line.strip().startswith('pw_max_us:'))
    lines[at] = f'      pw_max_us: {pw_max_line}'
    return '\n'.join(lines) + '\n'


def _dump(value: Any) -> str:
    """Return ``value`` as one YAML flow scalar or collection."""
    return yaml.safe_dump(value, default_flow_style=True, width=10**6).strip().removesuffix(
        '\n...').strip()


def _check_loaded(path: Path) -> None:
    """Load a subject file: refused naming the key and range, or accepted within 1..350 us."""
    try:
        subject = load_subject(path)
    except ConfigError as err:
        assert KEY in str(err), f'the refusal does not name {KEY}: {err}'
        assert RANGE_TEXT in str(err), f'the refusal does not name the range {RANGE_TEXT}: {err}'
        return
    pw_max = subject[KEY]
    assert isinstance(pw_max, float) and math.isfinite(pw_max)
    assert 1.0 <= pw_max <= PW_HARD_LIMIT_US


@settings(max_examples=250, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(value=yaml_values)
def test_any_pw_max_value_is_refused_naming_key_and_range_or_accepted_within_350(
        tmp_path, value):
    path = tmp_path / 'subject.yaml'
    path.write_text(_subject_text(_dump(value)), encoding='utf-8')
    _check_loaded(path)


@settings(max_examples=150, deadline=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(literal=yaml_literals)
def test_any_typed_pw_max_literal_is_refused_naming_the_key_or_accepted_within_350(
        tmp_path, literal):
    path = tmp_path / 'subject.yaml'
    path.write_text(_subject_text(literal), encoding='utf-8')
    _check_loaded(path)
    parsed = yaml.safe_load(f'v: {literal}')['v']
    number = isinstance(parsed, (int, float)) and not isinstance(parsed, bool)
    if number and math.isfinite(parsed) and 1.0 <= parsed <= 350.0:
        assert load_subject(path)[KEY] == float(parsed), 'a valid value must be kept as written'


def test_a_missing_pw_max_is_refused_naming_the_key_and_range(tmp_path):
    lines = [line for line in subject_yaml_text(S1).splitlines()
             if not line.strip().startswith('pw_max_us:')]
    path = tmp_path / 'subject.yaml'
    path.write_text('\n'.join(lines) + '\n', encoding='utf-8')
    with pytest.raises(ConfigError, match=r'stimulation\.pw_max_us is missing') as err:
        load_subject(path)
    assert RANGE_TEXT in str(err.value)


@settings(max_examples=1000, deadline=None)
@given(pw_max=st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                        st.floats(min_value=1.0, max_value=350.0)),
       command=st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                         st.integers(-10**6, 10**6)))
def test_bridge_limit_from_the_subject_pw_max_bounds_every_command(pw_max, command):
    # The bridge's StimConfig gets the validated stimulation.pw_max_us (stim_bridge.py).
    try:
        limit = SCHEMA_BY_NAME[KEY].check(pw_max, 'stim_bridge parameters')
    except ConfigError as err:
        assert 'out of range' in str(err) or 'finite' in str(err)
        return
    config = StimConfig(pw_limit_us=limit)
    assert config.pw_limit_us <= min(pw_max, PW_HARD_LIMIT_US)
    sent = sanitize_pulse_width(command, config.pw_limit_us).pw_us
    assert 0 <= sent <= min(pw_max, PW_HARD_LIMIT_US)
    assert config.configure_message().pw_limit_us <= pw_max


# ---------------------------------------------------------------------- the real bridge

ADVERSARIAL = [350.0, 600.0, 1e308, math.inf, -math.inf, math.nan, -0.0, -1e-300, 5e-324,
               199.4, 199.6, 200.0, 200.49, 200.5, 349.999, 350.0001, 1e6, -350.0]


def _bridge_against_device(procs, tmp_path, subject_text: str, bridge_args=()):
    link, events = tmp_path / 'tty', tmp_path / 'events.jsonl'
    path = tmp_path / 'subject.yaml'
    path.write_text(subject_text, encoding='utf-8')
    device = procs.start('vdev', ['wrist-fes', 'virtual-device', '--link', str(link),
                                  '--events', str(events)])
    device.wait_for('virtual device ready')
    bridge = procs.start('bridge', ['stim_bridge', '--ros-args', '--params-file', str(path),
                                    '-p', f'port:={link}', *bridge_args])
    return bridge, events


@pytest.mark.ros
@pytest.mark.parametrize('override,pw_max,expected', [(None, 200.0, 200), (150.0, 200.0, 150)])
def test_bridge_with_a_subject_file_never_delivers_above_its_limit(
        procs, tmp_path, override, pw_max, expected):
    # -p after --params-file wins (ROS): an operator may lower the file's ceiling.
    args = [] if override is None else ['-p', f'{KEY}:={override}']
    bridge, events = _bridge_against_device(
        procs, tmp_path, _subject_text(_dump(pw_max)), args)
    bridge.wait_for(f'limit {expected:g} us', 30)
    bridge.wait_for('configure: ok', 30)
    op = OperatorThread('safety_yaml_operator')
    try:
        pub = op.node.create_publisher(Float64, 'stim/pulse_width', 10)
        assert op.node.wait_for_bridge(30)
        before = time.monotonic()
        ok, text = op.node.arm_when_connected(before=lambda: pub.publish(Float64(data=0.0)))
        after = time.monotonic()
        assert ok, text
        for value in ADVERSARIAL * 3:  # 100 Hz: faster than the 50 Hz pulses
            pub.publish(Float64(data=value))
            time.sleep(0.01)
        op.node.arm(False)
    finally:
        op.close()
    # The ARM round trip bounds the device clock: wait until the log has reached this moment.
    tail, clock = EventTail(events), DeviceClock()
    wait_until(lambda: any(e['value'] == 1 for e in tail.commands('ARM')), 10,
               'the ARM in the device log')
    clock.add(next(e['t_us'] for e in tail.commands('ARM') if e['value'] == 1), before, after)
    tail.wait_past(clock.latest(time.monotonic()))
    log = realtime.read_event_log(events)
    _, pw = realtime.delivered_pulses(log)
    received = [e['value'] for e in log['command'] if e['msg'] == 'SET_PULSE_WIDTH']
    assert max(received) == expected, 'the clamp did not reach the wire'
    assert pw.max() == expected and np.all(pw <= PW_HARD_LIMIT_US)
    configure = [e['value'] for e in log['command'] if e['msg'] == 'CONFIGURE']
    assert configure and configure[-1]['pw_limit_us'] == expected, 'device limit not set'


@pytest.mark.ros
@pytest.mark.parametrize('literal', ['600.0', '-5.0', "'fast'"])
def test_bridge_refuses_a_subject_file_with_a_bad_pw_max(procs, tmp_path, literal):
    bridge, _ = _bridge_against_device(procs, tmp_path, _subject_text(literal))
    wait_until(lambda: bridge.popen.poll() is not None or 'configure: ok' in bridge.output(),
               30, 'stim_bridge to start or refuse')
    assert bridge.popen.poll() not in (None, 0), \
        f'stim_bridge started with pw_max_us: {literal}:\n{bridge.output()[-600:]}'
    assert KEY in bridge.output()
