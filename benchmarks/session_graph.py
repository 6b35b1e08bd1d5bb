# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Real-time session runs for the session benchmark: the nodes as processes, the virtual device.

One run starts ``wrist-fes virtual-device`` (session fatigue, an event log),
``stim_bridge``, ``angle_filter`` (accelerometer offsets given: the values the
offline person's arc calibration found for the same seed), ``wiener_pid`` with a
subject file and ``reference_profile`` with one profile; arms, plays the profile,
and stops everything. This process listens to ``wrist/reference`` and
``stim/pulse_width`` (host monotonic clock). The metrics use the true angle from
the device's event log (device clock): the two clocks are aligned on the first
non-zero pulse-width command, which both the device and this listener receive
within a millisecond or two of each other (the alignment error is reported).
"""

from collections.abc import Sequence
from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import threading
import time

import numpy as np

from wrist_fes.cli.graph import Graph, GraphError, isolated_ros_env
from wrist_fes.control.profiles import Profile
from wrist_fes.sim import realtime
from wrist_fes.storage.subject import write_subject

STOP_ORDER = ['reference_profile', 'wiener_pid', 'angle_filter', 'stim_bridge', 'virtual_device']


@dataclass
class Listener:
    """Host-side records: reference and command messages with their monotonic times."""

    reference: list[tuple[float, float]] = field(default_factory=list)
    command: list[tuple[float, float]] = field(default_factory=list)
    progress: list[tuple[float, float]] = field(default_factory=list)


@dataclass(frozen=True)
class RealTimeRun:
    """What one real-time run gives: arrays on the device clock (s) and the logs."""

    t_s: np.ndarray
    reference_deg: np.ndarray
    angle_deg: np.ndarray
    fitness: np.ndarray
    pw_us: np.ndarray
    alignment_error_s: float
    disarmed_s: float | None
    logs: dict[str, str]
    start_s: float


def _listen(stop: threading.Event, ready: threading.Event, record: Listener,
            env: dict[str, str]) -> None:
    import rclpy
    from rclpy.executors import SingleThreadedExecutor
    from std_msgs.msg import Float64, Float64MultiArray
    context = rclpy.Context()
    rclpy.init(context=context)
    node = rclpy.create_node('bench_session_listener', context=context)
    node.create_subscription(Float64, 'wrist/reference',
                             lambda m: record.reference.append((time.monotonic(), m.data)), 100)
    node.create_subscription(Float64, 'stim/pulse_width',
                             lambda m: record.command.append((time.monotonic(), m.data)), 100)
    node.create_subscription(Float64MultiArray, 'reference_profile/progress',
                             lambda m: record.progress.append((time.monotonic(), m.data[0])),
                             10)
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(node)
    ready.set()
    while not stop.is_set():
        executor.spin_once(timeout_sec=0.05)
    node.destroy_node()
    rclpy.shutdown(context=context)


def run_profile_realtime(out: Path, subject: str, seed: int, values: dict, profile: Profile,
                         accel_offset_g: Sequence[float], controller_args: Sequence[str] = (),
                         max_s: float | None = None) -> RealTimeRun:
    """
    Run one profile on the graph in real time; return the aligned record.

    :param out: a folder for logs, the subject file, the profile and the event log.
    :param values: the subject values the controller runs with.
    :param accel_offset_g: the angle filter's accelerometer offsets (g).
    :param controller_args: extra ``-p name:=value`` for wiener_pid (e.g. session settings).
        wiener_pid runs in ``check_mode`` (the benchmark's gains are not verified on the
        person by ``wrist-fes check``; the benchmark judges them itself).
    :param max_s: stop the profile after this long (s; None: to its end).
    """
    out.mkdir(parents=True, exist_ok=True)
    env = isolated_ros_env()
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOCALHOST_ONLY'):
        os.environ[key] = env[key]
    subject_yaml = write_subject(out / 'subject.yaml', values)
    profile_json = out / 'profile.json'
    profile_json.write_text(json.dumps(profile.to_dict()))
    events = out / 'device_events.jsonl'
    link = str(out / 'ttyVFES')
    graph = Graph(env, out / 'logs')
    record = Listener()
    stop, ready = threading.Event(), threading.Event()
    listener = threading.Thread(target=_listen, args=(stop, ready, record, env), daemon=True)
    operator = None
    disarmed_at = None
    try:
        graph.start('virtual_device', ['wrist-fes', 'virtual-device', '--subject', subject,
                                       '--seed', str(seed), '--fatigue', 'session',
                                       '--link', link, '--events', str(events)])
        graph.wait_for('virtual_device', r'virtual device ready', 30)
        graph.start('stim_bridge', ['stim_bridge', '--ros-args', '--params-file',
                                    str(subject_yaml), '-p', f'port:={link}'])
        graph.wait_for('stim_bridge', r'configure: ok', 30)
        offsets = '[' + ', '.join(f'{v:.6f}' for v in accel_offset_g) + ']'
        graph.start('angle_filter', ['angle_filter', '--ros-args', '-p',
                                     f'accel_offset_g:={offsets}'])
        graph.start('wiener_pid', ['wiener_pid', '--ros-args', '--params-file',
                                   str(subject_yaml), '-p', 'check_mode:=true',
                                   *controller_args])
        graph.start('reference_profile', ['reference_profile', '--ros-args', '--params-file',
                                          str(subject_yaml), '-p',
                                          f'profile_file:={profile_json}'])
        graph.wait_for('wiener_pid', r'0 us until armed and a reference', 30)
        graph.wait_for('reference_profile', r'profile loaded', 30)
        from wrist_fes.nodes.operator import OperatorThread
        operator = OperatorThread('bench_session_operator')
        node = operator.node
        if not node.wait_for_bridge(30) or not node.wait_for_angle(40):
            raise GraphError('the graph did not come up (bridge services or wrist/angle)')
        listener.start()
        ready.wait(10.0)
        _sleep(graph, 4.0)  # the angle filter's rest calibration, discovery settling
        ok, text = node.arm_when_connected()
        if not ok:
            raise GraphError(f'arm refused: {text}')
        ok, text = node.profile('start')
        if not ok:
            raise GraphError(f'reference_profile/start refused: {text}')
        started = time.monotonic()
        limit = (max_s if max_s is not None else profile.duration_s) + 3.0
        while time.monotonic() - started < limit:
            graph.check_alive(STOP_ORDER)
            if node.profile_state == 3.0:
                break
            if node.armed is False and disarmed_at is None:
                disarmed_at = time.monotonic()
            time.sleep(0.05)
        _sleep(graph, 1.0)
    finally:
        if operator is not None:
            try:
                operator.node.arm(False)
            except Exception:  # noqa: B902 - the graph may be gone; stopping follows
                pass
        logs = {name: member.tail(40) for name, member in graph.members.items()}
        graph.stop_all(STOP_ORDER)
        stop.set()
        if listener.is_alive():
            listener.join(timeout=5.0)
        if operator is not None:
            operator.close()
    return _analyse(events, record, disarmed_at, logs)


def _sleep(graph: Graph, seconds: float) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        graph.check_alive(STOP_ORDER)
        time.sleep(0.05)


def _analyse(events_path: Path, record: Listener, disarmed_at: float | None,
             logs: dict[str, str]) -> RealTimeRun:
    events = realtime.read_event_log(events_path)
    samples = events.get('sample', [])
    commands = [e for e in events.get('command', []) if e.get('msg') == 'SET_PULSE_WIDTH']
    device_first = next((e['t_us'] * 1e-6 for e in commands if e['value'] and e['value'] > 0),
                        None)
    host_first = next((t for t, v in record.command if v > 0.0), None)
    if device_first is None or host_first is None:
        raise GraphError('no non-zero pulse width was commanded: nothing to align')
    offset = host_first - device_first  # host monotonic = device clock + offset
    device_last = next((e['t_us'] * 1e-6 for e in reversed(commands) if e['value']
                        and e['value'] > 0), device_first)
    host_last = next((t for t, v in reversed(record.command) if v > 0.0), host_first)
    drift = (host_last - device_last) - offset
    t = np.array([e['t_us'] * 1e-6 for e in samples])
    true = np.array([e['true_angle_deg'] for e in samples])
    fitness = np.array([e.get('fitness', math.nan) for e in samples])
    pw = np.array([e.get('pw_us', 0.0) for e in samples], dtype=float)
    before = t < device_first - 0.5
    rest = float(np.median(true[before][-200:])) if np.any(before) else 0.0
    ref_t = np.array([h - offset for h, _ in record.reference])
    ref_v = np.array([v for _, v in record.reference])
    from wrist_fes.control.trajectory import hold_reference
    reference = hold_reference(ref_t, ref_v, t)
    start = next((h - offset for h, state in record.progress if state == 1.0), device_first)
    inside = np.isfinite(reference) & (t >= start - 0.5)
    return RealTimeRun(t_s=t[inside] - start, reference_deg=reference[inside],
                       angle_deg=true[inside] - rest, fitness=fitness[inside],
                       pw_us=pw[inside], alignment_error_s=abs(drift),
                       disarmed_s=(disarmed_at - offset - start) if disarmed_at else None,
                       logs=logs, start_s=start)
