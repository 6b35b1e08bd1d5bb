# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Real-time runs for the robustness benchmark: one member's graph as processes.

One run starts ``wrist-fes virtual-device`` (the member, its seed, the subject's own
fatigue, an event log), ``stim_bridge`` and ``angle_filter`` (rest calibration, as
offline), then optionally the tuning check on that person (``wrist-fes check``'s
:func:`~wrist_fes.cli.check.run_on_graph`: ``wiener_pid`` per round in check mode,
judged on the measured ``wrist/angle``, the verified gains written into the subject
file), then ``wiener_pid`` with the subject file (product defaults; check mode only
when the gains were not verified: the baseline) and the tracking trials as the main
job makes them (arm, reference, hold, 0 deg for 0.5 s, disarm, rest).

The figures use the **true angle** from the device's event log relative to the true
rest angle before the first trial (the filter's zero). The device clock is mapped to
wall time by the virtual device's own line ``virtual device clock: t_us X at wall
time W s`` (both from one process, within a millisecond).

A trial in which the bridge disarmed by itself while the controller's log shows no
line of the oscillation guard or the angle limit is a platform stall (feedback
stale, a device watchdog trip or the bridge's command timeout): it is reported as
``trip`` and left out of the figures; a trial with such a line counts as
oscillating (a guard acted on the wrist's motion).
"""

from collections.abc import Sequence
from dataclasses import dataclass, field
import os
from pathlib import Path
import re
import time

import numpy as np

from wrist_fes.cli.check import CONTROLLER_STOPS, count_lines, GUARD_LINES, run_on_graph
from wrist_fes.cli.check import VIRTUAL_STEP_RETRIES
from wrist_fes.cli.graph import Graph, GraphError, isolated_ros_env
from wrist_fes.control.check import CheckSettings, judge_step, TuningCheck
from wrist_fes.sim import realtime
from wrist_fes.storage.subject import write_subject

STOP_ORDER = ['wiener_pid', 'angle_filter', 'stim_bridge', 'virtual_device']
# the controller acted on the wrist's motion: a gain reduction, its guards' stops
ACTED_LINES = tuple(dict.fromkeys(GUARD_LINES + CONTROLLER_STOPS))
CLOCK_LINE = re.compile(r'virtual device clock: t_us (\d+) at wall time ([0-9.]+) s')


@dataclass(frozen=True)
class GraphTrial:
    """One tracking trial on the true angle (deg, %, s); ``trip``: left out, see module."""

    reference_deg: float
    overshoot_pct: float
    settling_s: float
    rmse_deg: float
    oscillating: bool
    trip: bool = False


@dataclass
class GraphRun:
    """What one member's real-time run gives."""

    trials: list[GraphTrial] = field(default_factory=list)
    check: TuningCheck | None = None
    logs: dict[str, str] = field(default_factory=dict)
    trips: int = 0


def _sleep(graph: Graph, seconds: float, names: Sequence[str]) -> None:
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        graph.check_alive(list(names))
        time.sleep(0.05)


def _device_clock(graph: Graph) -> tuple[int, float]:
    match = graph.wait_for('virtual_device', CLOCK_LINE.pattern, 30)
    return int(match.group(1)), float(match.group(2))


def judge_trial(t_s: np.ndarray, true_deg: np.ndarray, reference: float, trial_s: float,
                guard: bool, trip: bool) -> GraphTrial:
    """Judge one trial on the true angle: overshoot, settling (5 %), RMSE of the last 5 s."""
    if t_s.size < 10:
        raise GraphError(f'only {t_s.size} device samples in a {trial_s:g} s trial')
    step = judge_step(t_s, true_deg, reference, 0.0, CheckSettings(step_s=trial_s))
    late = true_deg[t_s >= t_s[-1] - 5.0]
    rmse = float(np.sqrt(np.mean((reference - late) ** 2)))
    return GraphTrial(reference, step.overshoot_pct, step.settling_s, rmse,
                      step.sign_changes >= 3 or guard, trip and not guard)


def run_member_graph(out: Path, member: str, seed: int, values: dict,
                     references: Sequence[float], trials: int, trial_s: float, rest_s: float,
                     check: bool) -> GraphRun:
    """
    Run (check and) tracking for one member on the real-time graph.

    :param values: the subject values (the tuned design).
    :param check: run the tuning check first; with no verified gains, no tracking.
        False runs ``wiener_pid`` in check mode (the gains are not verified).
    """
    out.mkdir(parents=True, exist_ok=True)
    env = isolated_ros_env()
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOCALHOST_ONLY'):
        os.environ[key] = env[key]
    subject_yaml = write_subject(out / 'subject.yaml', values)
    events = out / 'device_events.jsonl'
    link = str(out / 'ttyVFES')
    graph = Graph(env, out / 'logs')
    run = GraphRun()
    operator = None
    windows: list[tuple[float, float, float, bool, bool]] = []
    try:
        graph.start('virtual_device', ['wrist-fes', 'virtual-device', '--subject', member,
                                       '--seed', str(seed), '--link', link,
                                       '--events', str(events)])
        graph.wait_for('virtual_device', r'virtual device ready', 30)
        clock = _device_clock(graph)
        graph.start('stim_bridge', ['stim_bridge', '--ros-args', '--params-file',
                                    str(subject_yaml), '-p', f'port:={link}'])
        graph.wait_for('stim_bridge', r'configure: ok', 30)
        graph.start('angle_filter', ['angle_filter'])
        from wrist_fes.nodes.operator import OperatorThread
        operator = OperatorThread('bench_robust_operator')
        node = operator.node
        if not node.wait_for_bridge(30) or not node.wait_for_angle(40):
            raise GraphError('the graph did not come up (bridge services or wrist/angle)')
        _sleep(graph, 3.0, ['angle_filter'])  # the filter's rest calibration
        rest_wall = time.time()
        if check:
            run.check = run_on_graph(graph, node, subject_yaml, CheckSettings(), out / 'check',
                                     show=lambda text: None, step_retries=VIRTUAL_STEP_RETRIES)
            if run.check.verified is None:
                return run
        extra = [] if check else ['-p', 'check_mode:=true']
        graph.start('wiener_pid', ['wiener_pid', '--ros-args', '--params-file',
                                   str(subject_yaml), *extra])
        graph.wait_for('wiener_pid', r'0 us until armed and a reference', 30)
        deadline = time.monotonic() + 30
        while not node.node_on_topics('wiener_pid', 'stim/pulse_width', 'wrist/reference'):
            graph.check_alive(['wiener_pid'])
            if time.monotonic() > deadline:
                raise GraphError('wiener_pid: not connected within 30 s')
            time.sleep(0.1)
        _sleep(graph, 3.0, STOP_ORDER)
        pid = graph.members['wiener_pid']
        for reference in [r for r in references for _ in range(trials)]:
            ok, text = node.arm_when_connected()
            if not ok:
                raise GraphError(f'stim_bridge refused to arm for a tracking trial: {text}')
            guard_before = count_lines(pid.output(), ACTED_LINES)
            start = time.time()
            node.reference(reference)
            tripped = False
            end = time.monotonic() + trial_s
            while time.monotonic() < end:
                graph.check_alive(STOP_ORDER)
                tripped = tripped or node.armed is False
                time.sleep(0.02)
            node.reference(0.0)
            _sleep(graph, 0.5, STOP_ORDER)
            node.arm(False)
            guard = count_lines(pid.output(), ACTED_LINES) > guard_before
            windows.append((start, start + trial_s, reference, guard, tripped))
            _sleep(graph, rest_s, STOP_ORDER)
    finally:
        if operator is not None:
            try:
                operator.node.arm(False)
            except Exception:  # noqa: B902 - the graph may be gone; stopping follows
                pass
        run.logs = {name: m.tail(40) for name, m in graph.members.items()}
        graph.stop_all(STOP_ORDER)
        if operator is not None:
            operator.close()
    run.trials = _judge(events, clock, rest_wall, windows, trial_s)
    run.trips = sum(t.trip for t in run.trials)
    return run


def _judge(events_path: Path, clock: tuple[int, float], rest_wall: float,
           windows: list[tuple[float, float, float, bool, bool]],
           trial_s: float) -> list[GraphTrial]:
    """Cut each trial's window from the event log's true angle and judge it."""
    events = realtime.read_event_log(events_path)
    samples = events.get('sample', [])
    t_us0, wall0 = clock
    wall = np.array([wall0 + (e['t_us'] - t_us0) * 1e-6 for e in samples])
    true = np.array([e['true_angle_deg'] for e in samples], dtype=float)
    before = (wall >= rest_wall - 2.0) & (wall <= rest_wall)
    if not np.any(before):
        raise GraphError('no device samples at rest before the trials')
    rest = float(np.median(true[before]))
    out = []
    for start, end, reference, guard, tripped in windows:
        inside = (wall >= start) & (wall <= end)
        out.append(judge_trial(wall[inside] - start, true[inside] - rest, reference, trial_s,
                               guard, tripped))
    return out
