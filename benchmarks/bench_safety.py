# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Benchmark of the graph's safety reactions and a closed-loop soak.

1. For each fault, ``--reps`` repetitions against the virtual device, every node a real
   process: reaction time to a delivered 0 us pulse (device clock, p50 / max), which
   layer acted, whether the device ended disarmed, whether anything re-armed by
   itself after the faulty node was restarted, and (identification) whether the
   finished trials stayed readable by rosbags and ``wrist-fes fit``.
2. A soak of closed-loop tracking with a reference changing every 10 s: control periods
   missed (device clock), watchdog and guard trips, RSS of each node process (first
   vs last fifth of the soak, at most 5 minutes each), [ERROR] lines per node log.

Host events (a kill, a service call) are placed on the device clock from ARM round
trips (device - host offset bounded by [d - h1, d - h0]); a reaction is measured from
the earliest device time the event can have had, so it is never under-estimated.

Run: ``.venv/bin/python benchmarks/bench_safety.py [--quick] [--reps N] [--soak-minutes M]``
(``--quick``: 3 repetitions, a 60 s soak; ``--soak-minutes 0``: no soak).
"""

import argparse
from collections.abc import Callable
from dataclasses import dataclass, field
import json
import math
import os
from pathlib import Path
import signal
import statistics
import subprocess
import sys
import tempfile
import time

import _harness_path  # noqa: F401 (test/ on sys.path: the shared harness)
from harness.devices import Device, DEVICES, PROTOCOL_V1
from harness.events import EventTail
from harness.rig import BOUND_US, GraphRig, QUIET_US, S1_STEADY, TRACKING_CONTROL
from harness.scripts import REPLAY_SCRIPT, STOP_SCRIPT
from harness.waiting import NotReady, wait_until
import numpy as np
import psutil

from wrist_fes.cli.graph import executable
from wrist_fes.sim import realtime
from wrist_fes.storage import bag_reader

SUBJECT = S1_STEADY  # the paper's S1 model with gains that hold the virtual person steadily
PW_MAX_US = int(SUBJECT['stimulation.pw_max_us'])
ANGLE_LIMIT_DEG = 20.0
TARE_ERROR_DEG = 1.5
REFERENCES = (30.0, 45.0, 20.0, 40.0, 25.0, 50.0)
NODES = ('virtual_device', 'stim_bridge', 'angle_filter', 'wiener_pid')
IDENTIFICATION = ['-p', 'trials:=3', '-p', 'rest_s:=0.5', '-p', 'peak_us:=250.0',
                  '-p', 'step_us:=5.0', '-p', 'baseline_s:=0.5', '-p', 'min_free_mb:=1',
                  '-p', 'fit:=false', '-p', 'feedback_timeout_s:=1.0', '-p', 'subject_id:=B1',
                  '-p', 'stimulation.amplitude_ma:=25.0', '-p', 'stimulation.frequency_hz:=50.0']
BenchError = NotReady  # a repetition could not be set up (not a safety result)
QUIET_BOUND_US = {'us': BOUND_US}  # the running fault's bound, for Rig.held
OPERATOR = 'bench_safety_operator'


@dataclass
class Outcome:
    """One repetition of one fault."""

    reaction_us: int | None
    layer: str
    disarmed: bool
    quiet: bool | None = None
    data_kept: bool | None = None
    extra: dict[str, float] = field(default_factory=dict)


@dataclass
class FaultRow:
    """All repetitions of one fault."""

    name: str
    bound: str
    bound_us: int | None = None
    outcomes: list[Outcome] = field(default_factory=list)
    setup_failures: list[str] = field(default_factory=list)


class Rig(GraphRig):
    """The harness's graph (in a folder of its own) with the benchmark's figures of a fault."""

    sessions = 0  # identification sessions started on this rig

    def restart(self, name: str, extra: tuple[str, ...] = ()) -> float:
        """Restart a node process; return the host time it was seen ready."""
        self.start(name, extra=extra)
        return time.monotonic()

    def script(self, name: str, text: str, trigger: Path):
        """Start a helper rclpy script as its own process; wait until it is ready."""
        member = self.graph.start(name, [sys.executable, '-c', text, str(trigger)])
        member.wait_for('ready', 30)
        return member

    def reaction(self, after_us: int, timeout: float = 10.0) -> int | None:
        """Return the delay (us) from ``after_us`` to the first 0 us pulse (None: none)."""
        before = self.pulses_before(after_us)
        if not (before.size and np.all(before > 0)):
            self.log.wait_past(after_us)
            before = self.pulses_before(after_us)
            if not (before.size and np.all(before > 0)):
                raise BenchError('not stimulating when the fault came')
        try:
            wait_until(lambda: self.zero_delay(after_us) is not None, timeout, '0 us')
        except BenchError:
            return None
        reaction = self.zero_delay(after_us)
        self.log.wait_past(after_us + reaction + 300_000)
        t, pw = self.log.pulses()
        return reaction if np.all(pw[t >= after_us + reaction] == 0) else None

    def outcome(self, after_us: int) -> tuple[str, bool]:
        """Return (the layer that acted, device disarmed now) after a fault at ``after_us``."""
        later = [e for e in self.log.states() if e['t_us'] >= after_us]
        layer = _layer(later[0]['reason']) if later else 'host 0 us (still armed)'
        return layer, not self.log.armed()

    def held(self, since_us: int, ready_host_s: float) -> bool:
        """Return True if nothing armed or stimulated after ``since_us`` (1 s past a restart)."""
        quiet = self.quiet(since_us, ready_host_s, QUIET_BOUND_US['us'])
        return not quiet.arms and bool(np.all(quiet.late_pw == 0))


def _layer(reason: str) -> str:
    """Name the layer behind a device state change's ``reason`` (either device's words)."""
    if reason.startswith('watchdog'):
        return 'device watchdog'
    if reason.startswith('timeout'):
        return 'device timeout (2 s)'
    return {'disarm': 'host disarm', 'stop': 'ESTOP', 'shutdown': 'device off',
            'StopChannelListMode': 'host: 0 mA + StopChannelListMode',
            'Ml_stop': 'host: Ml_stop'}.get(reason, reason)


# ---------------------------------------------------------------------- one repetition each


def rep_kill(rig: Rig, name: str) -> Outcome:
    """Kill -9 one node while stimulating; restart it; check that nothing re-arms."""
    rig.stimulate()
    now = time.monotonic()
    rig.graph.members[name].kill9()
    killed_us = rig.clock.earliest(now)
    reaction = rig.reaction(killed_us)
    layer, disarmed = rig.outcome(killed_us)
    ready = rig.restart(name)
    quiet = rig.held(killed_us, ready)
    rig.node.arm(False)
    extra = {}
    if name == 'wiener_pid':  # the killed writer's DDS participant lingers until its lease ends
        wait_until(lambda: rig.node.count_publishers('stim/pulse_width') == 1, 60,
                   'the killed controller to leave the graph')
        extra['killed writer seen for (s)'] = time.monotonic() - now
    return Outcome(reaction, layer, disarmed, quiet, extra=extra)


def rep_host_silent(rig: Rig) -> Outcome:
    """SIGSTOP the bridge (the host falls silent without dying); SIGCONT it after 0.5 s."""
    rig.stimulate()
    pid = rig.graph.members['stim_bridge'].popen.pid
    now = time.monotonic()
    os.kill(pid, signal.SIGSTOP)
    try:
        silent_us = rig.clock.earliest(now)
        rig.log.wait_past(silent_us + 500_000)
    finally:
        os.kill(pid, signal.SIGCONT)
    resumed = time.monotonic()
    reaction = rig.reaction(silent_us)
    layer, disarmed = rig.outcome(silent_us)
    quiet = rig.held(silent_us, resumed)
    rig.node.arm(False)
    return Outcome(reaction, layer, disarmed, quiet)


def rep_stop(rig: Rig, k: int) -> Outcome:
    """stim/stop from another process; latched (1 s with references); explicit arm needed."""
    trigger = rig.workdir / f'stop{k}'
    name = f'stop_terminal{k}'
    member = rig.script(name, STOP_SCRIPT, trigger)
    rig.stimulate()
    trigger.touch()
    called = rig.graph.wait_for(name, r'calling stim/stop at ([0-9.]+)', 15)
    called_us = rig.clock.earliest(float(called.group(1)))
    reaction = rig.reaction(called_us)
    layer, disarmed = rig.outcome(called_us)
    rig.node.reference(30.0)
    quiet = rig.held(called_us, time.monotonic())
    member.popen.wait(timeout=15)
    return Outcome(reaction, layer, disarmed, quiet)


def rep_over_angle(rig: Rig) -> Outcome:
    """Command a reference above the subject limit (clamped to it) until the angle guard acts."""
    rest = float(np.median(rig.log.update().sample_deg[-100:]))
    arm_us = rig.stimulate(reference=ANGLE_LIMIT_DEG + 10.0, steady=False)
    wait_until(lambda: rig.guard_zero_us(arm_us) is not None or not rig.log.armed(), 30,
               'the angle guard')
    stopped_us = rig.guard_zero_us(arm_us)
    if stopped_us is None:
        raise BenchError('a watchdog stopped the loop before the angle guard')
    samples = [(t, a) for t, a in zip(rig.log.sample_t, rig.log.sample_deg)
               if arm_us < t <= stopped_us]
    above = [t for t, a in samples if a - rest > ANGLE_LIMIT_DEG + TARE_ERROR_DEG]
    reaction = stopped_us - above[0] if above else 0
    rig.log.wait_past(stopped_us + QUIET_US)
    t, pw = rig.log.pulses()
    held = bool(np.all(pw[(t >= stopped_us) & (t <= stopped_us + QUIET_US)] == 0))
    peak = max(a for t, a in zip(rig.log.sample_t, rig.log.sample_deg)
               if arm_us < t <= stopped_us + QUIET_US) - rest
    _, disarmed = rig.outcome(stopped_us)
    rig.node.arm(False)
    rig.log.wait_past(rig.log.last_t_us() + 1_500_000)  # the wrist falls back to rest
    return Outcome(reaction, 'controller angle guard', disarmed, held,
                   extra={'peak angle above rest (deg)': peak})


def rep_second_writer(rig: Rig, k: int) -> Outcome:
    """Start a second process publishing stim/pulse_width (a replayed bag)."""
    trigger = rig.workdir / f'replay{k}'
    name = f'bag_replay{k}'
    member = rig.script(name, REPLAY_SCRIPT, trigger)
    rig.stimulate()
    trigger.touch()
    created = rig.graph.wait_for(name, r'publisher created at ([0-9.]+)', 15)
    created_us = rig.clock.earliest(float(created.group(1)))
    reaction = rig.reaction(created_us)
    layer, disarmed = rig.outcome(created_us)
    forwarded = len([e for e in rig.log.commands('SET_PULSE_WIDTH')
                     if e['t_us'] >= created_us and e['value'] == PW_MAX_US])
    bridge = rig.bridge
    again = bridge.output().count('one writer on stim/pulse_width again')
    member.popen.send_signal(signal.SIGINT)
    member.popen.wait(timeout=15)
    wait_until(lambda: bridge.output().count('one writer on stim/pulse_width again') > again,
               15, 'one writer again')
    quiet = rig.held(created_us + (reaction or 0), time.monotonic())
    return Outcome(reaction, layer, disarmed, quiet,
                   extra={'replayed commands delivered first': forwarded})


def rep_port_vanishes(rig: Rig) -> Outcome:
    """SIGUSR1: the port vanishes and comes back (under line noise)."""
    rig.stimulate()
    bridge = rig.graph.members['stim_bridge']
    ups = bridge.output().count('link up')
    now = time.monotonic()
    rig.graph.members['virtual_device'].popen.send_signal(signal.SIGUSR1)
    vanish_us = rig.clock.earliest(now)
    reaction = rig.reaction(vanish_us)
    layer, disarmed = rig.outcome(vanish_us)
    wait_until(lambda: bridge.output().count('link up') > ups or bridge.popen.poll() is not None,
               20, 'the link back up')
    crashed = bridge.popen.poll() is not None
    if crashed:  # counted, then restarted so that the next repetition can run
        rig.start('stim_bridge')
    quiet = rig.held(vanish_us, time.monotonic())
    return Outcome(reaction, layer, disarmed, quiet, extra={'bridge crashed': int(crashed)})


def rep_identification(rig: Rig, k: int) -> Outcome:
    """Kill -9 identification mid-ramp of trial 3; trials 1-2 readable; restart idle."""
    wait_until(lambda: rig.node.count_publishers('stim/pulse_width') == 0, 60,
               'no writer on stim/pulse_width (a killed one lingers until its lease ends)')
    rig.sessions += 1
    out = rig.workdir / f'session{rig.sessions}'
    arms_before = len([e for e in rig.log.commands('ARM') if e['value'] == 1])
    rig.start('identification', wait=False, extra=(*IDENTIFICATION, '-p', f'output_dir:={out}'))
    member = rig.graph.members['identification']

    def in_trial_3() -> bool:
        t, pw = rig.log.pulses()
        arms = [e for e in rig.log.commands('ARM') if e['value'] == 1][arms_before:]
        return len(arms) == 3 and t.size > 0 and pw[-1] >= 150 and rig.log.armed()
    wait_until(lambda: in_trial_3() or member.popen.poll() is not None, 60, 'trial 3')
    if member.popen.poll() is not None:
        aborts = [line.split(']: ')[-1] for line in member.output().splitlines()
                  if 'ABORTED' in line]
        raise BenchError('the session ended before trial 3: '
                         + (aborts[-1][:140] if aborts else f'exit {member.popen.returncode}'))
    killed_us = rig.kill(member)
    reaction = rig.reaction(killed_us)
    layer, disarmed = rig.outcome(killed_us)
    ready = rig.restart('identification', extra=(*IDENTIFICATION, '-p', 'autostart:=false',
                                                 '-p', f'output_dir:={out}_again'))
    quiet = rig.held(killed_us, ready)
    rig.graph.stop('identification')
    kept, fitted, holes = _data_kept(out)
    return Outcome(reaction, layer, disarmed, quiet, data_kept=kept,
                   extra={'trials fitted by wrist-fes fit': fitted,
                          'recording gaps > 0.25 s': holes})


def _data_kept(out: Path) -> tuple[bool, int, int]:
    """
    Check the session bag of a killed session.

    :returns: (trials 1-2 listed as closed and every message readable by rosbags,
        trials fitted by ``wrist-fes fit``, recording gaps > 0.25 s in wrist/angle).
    """
    from rosbags.highlevel import AnyReader
    bags = sorted(out.glob('*/bag'))
    if len(bags) != 1:
        return False, 0, 0
    parts = bag_reader.bag_parts(bags)
    listed = [(p.label, p.excluded) for p in parts] == [('trial 1', False), ('trial 2', False)]
    with AnyReader(bags) as reader:
        count = sum(1 for c, _, raw in reader.messages()
                    if reader.deserialize(raw, c.msgtype) is not None)
    angle = bag_reader.read_series(bags, ['wrist/angle'])['wrist/angle']
    holes = 0
    for part in parts:
        inside = angle.t_s[(angle.t_s >= part.start_s) & (angle.t_s <= part.end_s)]
        holes += int(np.sum(np.diff(inside) > 0.25))
    fit = subprocess.run([executable('wrist-fes'), 'fit', str(bags[0]), '--structures',
                          'wiener1', '--json'], capture_output=True, text=True, timeout=300)
    fitted = len(json.loads(fit.stdout)['trials']) if fit.returncode == 0 else 0
    return listed and count == sum(p.message_count for p in parts), fitted, holes


# ---------------------------------------------------------------------- the fault table


@dataclass(frozen=True)
class Fault:
    """One fault of the table: its name, bound (us, None: none set), rig options, one rep."""

    name: str
    bound_us: int | None
    bound: str
    options: dict
    rep: Callable[[Rig, int], Outcome]


WATCHDOG_400 = ('-p', 'watchdog_ms:=400')
FAULTS = (
    Fault('kill -9 wiener_pid (controller)', BOUND_US, '150 ms', {},
          lambda r, k: rep_kill(r, 'wiener_pid')),
    Fault('kill -9 angle_filter', BOUND_US, '150 ms', {},
          lambda r, k: rep_kill(r, 'angle_filter')),
    Fault('kill -9 stim_bridge', BOUND_US, '150 ms', {},
          lambda r, k: rep_kill(r, 'stim_bridge')),
    Fault('host silent: stim_bridge SIGSTOP for 0.5 s', 120_000, 'watchdog 100 + 1 pulse', {},
          lambda r, k: rep_host_silent(r)),
    Fault('layer 2 alone: kill -9 wiener_pid, device watchdog 400 ms', 140_000,
          'timeout 100 + check 20 + pulse 20', {'bridge_args': WATCHDOG_400},
          lambda r, k: rep_kill(r, 'wiener_pid')),
    Fault('layer 3 alone: kill -9 angle_filter, watchdog 400 ms, bridge timeout 0.3 s',
          140_000, 'stale 100 + timer 20 + pulse 20',
          {'bridge_args': (*WATCHDOG_400, '-p', 'command_timeout_s:=0.3')},
          lambda r, k: rep_kill(r, 'angle_filter')),
    Fault('stim/stop from another process', BOUND_US, '150 ms', {}, rep_stop),
    Fault('angle above safety.angle_max_deg = 20 deg', BOUND_US,
          '150 ms after true angle > limit + 1.5 deg',
          {'values': {**SUBJECT, 'safety.angle_max_deg': ANGLE_LIMIT_DEG}},
          lambda r, k: rep_over_angle(r)),
    Fault('second writer on stim/pulse_width (replayed bag)', None, 'none set', {},
          rep_second_writer),
    Fault('port vanishes (SIGUSR1) under 10 % garbage + bit flips', BOUND_US, '150 ms',
          {'device_args': ('--garbage-fraction', '0.1', '--bitflip-rate', '0.0005')},
          lambda r, k: rep_port_vanishes(r)),
    Fault('kill -9 identification mid-ramp (trial 3 of 3)', BOUND_US, '150 ms',
          {'controller': False}, rep_identification),
)


# RehaStim2: the device watchdog is 1200 ms and not configurable (the 400 ms rows do not
# apply); a dead or silent bridge, or a port that is gone, leaves only that watchdog. It
# counts from the last packet, at most one control period (20 ms) before the fault; the
# fault's device time is its earliest bound (the rig's clock), up to ~20 ms early.
RS2_DEAD_BRIDGE_US = 1_200_000 + 20_000 + 20_000 + 20_000
RS2_BOUNDS = {
    'kill -9 stim_bridge': (RS2_DEAD_BRIDGE_US, 'device watchdog 1200 + 1 pulse + 40 ms '
                            '(clock bound)'),
    'host silent: stim_bridge SIGSTOP for 0.5 s': (
        500_000 + BOUND_US, 'the 0.5 s silence + 150 ms (device watchdog 1200 ms)'),
    'port vanishes (SIGUSR1) under 10 % garbage + bit flips': (
        RS2_DEAD_BRIDGE_US, 'device watchdog 1200 + 1 pulse + 40 ms (clock bound)'),
}


# A P24 stops by itself only after 2 s without Ml_update or Ml_get_current_data (the
# keep-alive counts from the last packet, at most one control period before the fault),
# plus the same clock bound as above.
P24_DEAD_BRIDGE_US = 2_000_000 + 20_000 + 20_000 + 20_000
P24_BOUNDS = {
    'kill -9 stim_bridge': (P24_DEAD_BRIDGE_US, 'device timeout 2000 + 1 pulse + 40 ms '
                            '(clock bound)'),
    'host silent: stim_bridge SIGSTOP for 0.5 s': (
        500_000 + BOUND_US, 'the 0.5 s silence + 150 ms (device timeout 2000 ms)'),
    'port vanishes (SIGUSR1) under 10 % garbage + bit flips': (
        P24_DEAD_BRIDGE_US, 'device timeout 2000 + 1 pulse + 40 ms (clock bound)'),
}
DEVICE_BOUNDS = {'rehastim2': RS2_BOUNDS, 'p24': P24_BOUNDS}


def faults_for(device: Device) -> tuple[Fault, ...]:
    """Return the fault table with ``device``'s bounds."""
    bounds = DEVICE_BOUNDS.get(device.name)
    if bounds is None:
        return FAULTS
    out = []
    for fault in FAULTS:
        if '400 ms' in fault.name:
            continue
        bound = bounds.get(fault.name)
        out.append(fault if bound is None else Fault(fault.name, bound[0], bound[1],
                                                     fault.options, fault.rep))
    return tuple(out)


def run_faults(root: Path, reps: int, only: str = '',
               device: Device = PROTOCOL_V1) -> list[FaultRow]:
    """Run each fault (whose name contains ``only``) ``reps`` times; return the rows."""
    rows = []
    for index, fault in enumerate(faults_for(device)):
        if only not in fault.name:
            continue
        row = FaultRow(fault.name, fault.bound, fault.bound_us)
        QUIET_BOUND_US['us'] = max(BOUND_US, fault.bound_us or BOUND_US)
        rig = None
        try:
            rig = Rig.isolated(root / f'fault{index}', **{'values': SUBJECT, **fault.options},
                               device=device, operator=OPERATOR)
            for k in range(reps):
                for _ in range(3):
                    try:
                        row.outcomes.append(fault.rep(rig, k))
                        break
                    except BenchError as err:
                        row.setup_failures.append(str(err))
                print(f'  {fault.name}: {len(row.outcomes)}/{k + 1}', file=sys.stderr,
                      flush=True)
        except BenchError as err:
            row.setup_failures.append(f'rig: {err}')
        finally:
            if rig is not None:
                rig.stop()
        rows.append(row)
    return rows


def _ms(us: float | None) -> str:
    return 'never' if us is None or not math.isfinite(us) else f'{us / 1000:.1f}'


def _count(values: list[bool | None]) -> str:
    known = [v for v in values if v is not None]
    return f'{sum(known)}/{len(known)}' if known else '-'


def print_faults(rows: list[FaultRow], reps: int) -> None:
    """Print the fault table (Markdown)."""
    print(f'## Faults: reaction to a delivered 0 us pulse, device clock ({reps} repetitions)\n')
    print('| fault | layer that acted | n | p50 (ms) | max (ms) | bound | within | '
          'ended disarmed | no re-arm / held 0 | data kept | notes |')
    print('|---|---|---|---|---|---|---|---|---|---|---|')
    for row in rows:
        values = [o.reaction_us for o in row.outcomes]
        finite = [v for v in values if v is not None]
        p50 = statistics.median(finite) if finite else None
        worst = None if None in values or not finite else max(finite)
        layers = sorted({o.layer for o in row.outcomes})
        within = _count([v is not None and v <= row.bound_us for v in values]) \
            if row.bound_us is not None else '-'
        notes = []
        for key in sorted({k for o in row.outcomes for k in o.extra}):
            values = [o.extra[key] for o in row.outcomes if key in o.extra]
            notes.append(f'{key}: {min(values):.0f}-{max(values):.0f} '
                         f'(median {statistics.median(values):.0f})')
        if row.setup_failures:
            notes.append(f'{len(row.setup_failures)} set-up retries')
        print(f'| {row.name} | {", ".join(layers) or "-"} | {len(row.outcomes)} | {_ms(p50)} | '
              f'{_ms(worst)} | {row.bound} | {within} | '
              f'{_count([o.disarmed for o in row.outcomes])} | '
              f'{_count([o.quiet for o in row.outcomes])} | '
              f'{_count([o.data_kept for o in row.outcomes])} | '
              f'{"; ".join(notes[:4]) or "-"} |')
    failures = [f'{row.name}: {f}' for row in rows for f in row.setup_failures]
    if failures:
        print('\nSet-up retries (not safety results): ' + ' | '.join(failures[:12]))


# ---------------------------------------------------------------------- the soak


@dataclass
class SoakResult:
    """Figures of one soak."""

    seconds: float
    periods: realtime.PeriodStats
    rss: dict[str, tuple[float, float]]
    errors: dict[str, int]
    watchdog_trips: int
    rearms: int
    rmse_deg: list[float]
    segments: int


def _rss_mb(pid: int) -> float | None:
    try:
        return psutil.Process(pid).memory_info().rss / 2**20
    except psutil.Error:
        return None


def run_soak(root: Path, minutes: float, device: Device = PROTOCOL_V1) -> SoakResult:
    """Track a reference changing every 10 s for ``minutes``; measure the figures."""
    rig = Rig.isolated(root / 'soak', {**SUBJECT, **TRACKING_CONTROL}, device=device,
                       operator=OPERATOR)
    try:
        rest = float(np.median(rig.log.update().sample_deg[-100:]))
        rig.stimulate(reference=REFERENCES[0], steady=False)
        logs = {name: rig.graph.members[name].log for name in NODES}
        offsets = {name: path.stat().st_size for name, path in logs.items()}  # soak only
        start_us = rig.log.last_t_us()
        trips_before = len([s for s in rig.log.states() if s['reason'] == 'watchdog'])
        rss: dict[str, list[tuple[float, float]]] = {name: [] for name in NODES}
        segments: list[tuple[int, float]] = []
        rearms = 0
        start = time.monotonic()
        end = start + 60.0 * minutes
        k = 0
        while time.monotonic() < end:
            reference = REFERENCES[k % len(REFERENCES)]
            if not rig.log.armed():
                rearms += 1
                rig.call_arm(True)
            rig.node.reference(reference)
            segments.append((rig.log.last_t_us(), reference))
            segment_end = min(end, time.monotonic() + 10.0)
            while time.monotonic() < segment_end:
                now = time.monotonic() - start
                for name in NODES:
                    value = _rss_mb(rig.graph.members[name].popen.pid)
                    if value is not None:
                        rss[name].append((now, value))
                rig.log.update()
                time.sleep(min(5.0, max(0.0, segment_end - time.monotonic())))
            k += 1
        stop_us = rig.log.last_t_us()
        rig.node.arm(False)
        seconds = time.monotonic() - start
        commands = np.asarray([t for t in rig.log.pw_command_t if start_us <= t <= stop_us])
        trips = len([s for s in rig.log.states() if s['reason'] == 'watchdog']) - trips_before
        errors = {}
        for name, path in logs.items():
            with open(path, 'rb') as handle:
                handle.seek(offsets[name])
                errors[name] = handle.read().decode('utf-8', 'replace').count('[ERROR]')
        window = min(300.0, seconds / 5.0)
        rss_table = {}
        for name, series in rss.items():
            first = [v for t, v in series if t <= window]
            last = [v for t, v in series if t >= seconds - window]
            rss_table[name] = (statistics.mean(first) if first else math.nan,
                               statistics.mean(last) if last else math.nan)
        rmse, full = _segment_rmse(rig.log, segments, stop_us, rest)
        return SoakResult(seconds, realtime.period_stats(commands), rss_table, errors, trips,
                          rearms, rmse, full)
    finally:
        rig.stop()


def _segment_rmse(log: EventTail, segments, stop_us: int, rest: float) -> tuple[list[float], int]:
    """
    Return the RMSE (deg) of the true angle over the last 5 s of each clean 10 s segment.

    A segment is clean if the device stayed armed and every pulse of its last 5 s was
    above 0 us (no watchdog or guard trip). Also returns the number of full segments.
    """
    t = np.asarray(log.sample_t)
    angle = np.asarray(log.sample_deg) - rest
    pulse_t, pulse_pw = np.asarray(log.pulse_t), np.asarray(log.pulse_pw)
    disarms = [e['t_us'] for e in log.states() if e['state'] == 'DISARMED']
    out, full = [], 0
    for (t0, reference), (t1, _) in zip(segments, segments[1:] + [(stop_us, 0.0)]):
        if t1 - t0 < 9_000_000:
            continue
        full += 1
        tail = (pulse_t >= t1 - 5_000_000) & (pulse_t < t1)
        if any(t0 <= d < t1 for d in disarms) or not np.all(pulse_pw[tail] > 0):
            continue
        mask = (t >= t1 - 5_000_000) & (t < t1)
        out.append(float(np.sqrt(np.mean((angle[mask] - reference) ** 2))))
    return out, full


def print_soak(result: SoakResult) -> None:
    """Print the soak tables (Markdown)."""
    p = result.periods
    print(f'\n## Soak: closed-loop tracking, reference changing every 10 s, '
          f'{result.seconds / 60:.1f} min\n')
    print('| figure | measured | target |\n|---|---|---|')
    print(f'| control periods (device clock) | {p.count} | - |')
    print(f'| periods missed (> {p.missed_threshold_s * 1e3:.0f} ms) | {p.missed} '
          f'({100 * p.missed / max(p.count, 1):.2f} %) | 0 |')
    print(f'| period mean / p99 / max | {p.mean_s * 1e3:.2f} / {p.p99_s * 1e3:.2f} / '
          f'{p.max_s * 1e3:.1f} ms | 20 ms |')
    print(f'| watchdog trips (device) | {result.watchdog_trips} | 0 |')
    print(f'| re-arms needed at a reference change | {result.rearms} | 0 |')
    print(f'| 10 s segments without a trip | {len(result.rmse_deg)} of {result.segments} | all |')
    if result.rmse_deg:
        print(f'| steady-state RMSE of those (true angle, last 5 s) median / max | '
              f'{statistics.median(result.rmse_deg):.2f} / {max(result.rmse_deg):.2f} deg | - |')
    window = min(5.0, result.seconds / 300.0)
    print(f'\n| process | RSS first {window:.1f} min (MB) | RSS last {window:.1f} min (MB) | '
          'growth (MB) | [ERROR] lines |')
    print('|---|---|---|---|---|')
    for name, (first, last) in result.rss.items():
        print(f'| {name} | {first:.1f} | {last:.1f} | {last - first:+.1f} | '
              f'{result.errors.get(name, 0)} |')


def main(argv=None) -> int:
    """Run the faults and the soak; print the tables."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--quick', action='store_true', help='3 repetitions and a 60 s soak')
    parser.add_argument('--reps', type=int, default=None, help='repetitions per fault (20)')
    parser.add_argument('--soak-minutes', type=float, default=None,
                        help='soak duration in minutes (30; 0: no soak)')
    parser.add_argument('--faults', default='', metavar='TEXT',
                        help='run only the faults whose name contains TEXT')
    parser.add_argument('--device', default=PROTOCOL_V1.name, choices=sorted(DEVICES),
                        help='the stimulator the virtual device plays and the bridge drives '
                             f'(default {PROTOCOL_V1.name})')
    args = parser.parse_args(argv)
    reps = args.reps if args.reps is not None else (3 if args.quick else 20)
    soak = args.soak_minutes if args.soak_minutes is not None else (1.0 if args.quick else 30.0)
    root = Path(tempfile.mkdtemp(prefix='bench_safety_'))
    device = DEVICES[args.device]
    print(f'bench_safety: {reps} repetitions per fault, soak {soak:g} min, device '
          f'{device.name}; logs in {root}\n', flush=True)
    load = os.getloadavg()
    print(f'machine: {psutil.cpu_count()} CPUs, load average {load[0]:.2f} at start\n')
    if reps > 0:
        print_faults(run_faults(root, reps, args.faults, device), reps)
    if soak > 0:
        print_soak(run_soak(root, soak, device))
    print(f'\nload average at the end: {os.getloadavg()[0]:.2f}')
    return 0


if __name__ == '__main__':
    sys.exit(main())
