# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The process harness's own parts that need no process: event log, device clock, devices."""

import json
from pathlib import Path

from harness.devices import Device, device_named, DEVICES, PROTOCOL_V1
from harness.events import DeviceClock, EventTail, guard_zero_us
from harness.waiting import NotReady, wait_until
import pytest


def _write(path: Path, events: list[dict], tail: str = '') -> None:
    with open(path, 'a', encoding='utf-8') as handle:
        handle.write(''.join(json.dumps(e) + '\n' for e in events) + tail)


def _pulse(t_us: int, pw_us: float, armed: bool = True) -> dict:
    return {'kind': 'pulse', 't_us': t_us, 'pw_us': pw_us, 'armed': armed}


def test_event_tail_reads_complete_lines_only_and_keeps_every_kind(tmp_path):
    path = tmp_path / 'events.jsonl'
    tail = EventTail(path)
    assert tail.last_t_us() == -1  # no file yet
    _write(path, [_pulse(0, 0.0, False),
                  {'kind': 'sample', 't_us': 10_000, 'seq': 1, 'true_angle_deg': 3.5, 'pw_us': 0},
                  {'kind': 'command', 't_us': 15_000, 'msg': 'ARM', 'value': 1, 'seq': 2},
                  {'kind': 'state', 't_us': 15_000, 'state': 'ARMED', 'fault': 'NONE',
                   'reason': 'arm'}],
           tail='{"kind": "command", "t_us": 18000, "msg": "SET_PULSE_')
    assert tail.last_t_us() == 0 and tail.armed()
    assert tail.commands('SET_PULSE_WIDTH') == []  # the half-written line waits
    _write(path, [], tail='WIDTH", "value": 120, "seq": 3}\nnot json\n')
    _write(path, [_pulse(20_000, 120.0), {'kind': 'custom', 't_us': 21_000}])
    t, pw = tail.pulses()
    assert t.tolist() == [0, 20_000] and pw.tolist() == [0.0, 120.0]
    assert tail.samples()[1].tolist() == [3.5]
    assert tail.commands('SET_PULSE_WIDTH') == [
        {'kind': 'command', 't_us': 18_000, 'msg': 'SET_PULSE_WIDTH', 'value': 120.0}]
    assert tail.pw_command_times_us().tolist() == [18_000]
    assert [e['value'] for e in tail.commands('ARM')] == [1]
    assert tail.other['custom'][0]['t_us'] == 21_000


def test_wait_past_returns_once_a_pulse_reaches_the_time_and_names_it_otherwise(tmp_path):
    path = tmp_path / 'events.jsonl'
    _write(path, [_pulse(40_000, 0.0)])
    tail = EventTail(path)
    tail.wait_past(40_000, timeout=1.0)
    with pytest.raises(NotReady, match='device time 60000 us'):
        tail.wait_past(60_000, timeout=0.1)


def test_device_clock_bounds_the_offset_from_round_trips():
    clock = DeviceClock()
    with pytest.raises(NotReady, match='never calibrated'):
        clock.earliest(1.0)
    clock.add(5_000_000, host_before_s=2.0, host_after_s=2.004)  # offset in [2.996 s, 3 s]
    clock.add(6_000_100, host_before_s=3.0, host_after_s=3.001)  # offset in [2.9991 s, 3.0001 s]
    assert clock.low == pytest.approx(2_999_100) and clock.high == pytest.approx(3_000_000)
    assert clock.uncertainty_us == pytest.approx(900)
    assert clock.earliest(10.0) == 12_999_100 and clock.latest(10.0) == 13_000_000


def test_guard_zero_is_the_first_zero_after_stimulation_unless_a_fault_came_first(tmp_path):
    path = tmp_path / 'events.jsonl'
    _write(path, [_pulse(0, 0.0), _pulse(20_000, 100.0), _pulse(40_000, 150.0),
                  _pulse(60_000, 0.0), _pulse(80_000, 0.0)])
    tail = EventTail(path)
    assert guard_zero_us(tail, since_us=0) == 60_000
    assert guard_zero_us(tail, since_us=60_000) is None  # nothing above 0 since
    _write(path, [{'kind': 'state', 't_us': 50_000, 'state': 'DISARMED', 'fault': 'WATCHDOG',
                   'reason': 'watchdog'}])
    assert guard_zero_us(tail, since_us=0) is None  # the watchdog acted, not the guard


def test_a_device_fills_its_link_into_the_device_and_bridge_arguments():
    device = Device('other', device_args=('--device', 'other', '--imu-link', '{link}_imu'),
                    bridge_args=('-p', 'device:=other', '-p', 'imu_port:={link}_imu'))
    link, events = Path('/tmp/x/tty'), Path('/tmp/x/events.jsonl')
    assert device.device_argv(link, events, ('--seed', '3')) == [
        'wrist-fes', 'virtual-device', '--link', '/tmp/x/tty', '--events', str(events),
        '--device', 'other', '--imu-link', '/tmp/x/tty_imu', '--seed', '3']
    assert device.bridge_ros_args(link) == ['-p', 'port:=/tmp/x/tty', '-p', 'device:=other',
                                            '-p', 'imu_port:=/tmp/x/tty_imu']
    assert PROTOCOL_V1.device_argv(link) == ['wrist-fes', 'virtual-device', '--link',
                                             '/tmp/x/tty']
    assert DEVICES['protocol_v1'] is PROTOCOL_V1
    assert device_named('protocol_v1') is PROTOCOL_V1 and device_named(device) is device
    with pytest.raises(KeyError, match="'nonesuch' is not one of"):
        device_named('nonesuch')


def test_a_device_can_rewrite_its_log_in_protocol_v1_words(tmp_path):
    words = {'START': ('ARM', 1), 'HALT': ('ARM', 0)}

    def as_v1(event: dict) -> dict:
        if event.get('msg') in words:
            msg, value = words[event['msg']]
            return {**event, 'msg': msg, 'value': value}
        return event
    path = tmp_path / 'events.jsonl'
    _write(path, [{'kind': 'command', 't_us': 5, 'msg': 'START'},
                  {'kind': 'command', 't_us': 9, 'msg': 'HALT'}, _pulse(20, 0.0)])
    tail = EventTail(path, normalise=as_v1)
    assert [(e['t_us'], e['value']) for e in tail.commands('ARM')] == [(5, 1), (9, 0)]
    assert tail.last_t_us() == 20


def test_wait_until_fails_as_an_assertion_naming_what_it_waited_for():
    calls = []
    wait_until(lambda: calls.append(1) or len(calls) >= 3, 1.0, 'three looks')
    assert len(calls) == 3
    with pytest.raises(AssertionError, match='timed out after 0.05 s waiting for never'):
        wait_until(lambda: False, 0.05, 'never')
    assert issubclass(NotReady, AssertionError)


def test_the_p24_log_reads_in_protocol_v1_words():
    from harness.devices import p24_as_v1
    assert p24_as_v1({'kind': 'command', 'msg': 'ML_INIT'})['msg'] == 'ARM'
    assert [p24_as_v1({'kind': 'command', 'msg': m})['value'] for m in ('ML_INIT', 'ML_STOP')] \
        == [1, 0]
    update = {'kind': 'command', 'msg': 'ML_UPDATE', 'value': 180, 'current_ma': 25.0}
    assert p24_as_v1(update) == {**update, 'msg': 'SET_PULSE_WIDTH'}
    assert p24_as_v1({**update, 'current_ma': 0.0})['value'] == 0  # 0 mA is 0 us
    assert DEVICES['p24'].bridge_ros_args(Path('/t/tty')) == [
        '-p', 'port:=/t/tty', '-p', 'device:=p24', '-p', 'imu_port:=/t/tty_imu']
