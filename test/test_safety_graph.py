# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Safety of the whole graph (issue 7): real processes, really killed, timed on the device clock.

Every test starts the virtual device and the nodes as separate processes (the
``procs`` fixture), drives them through an operator node in this process, and
judges the outcome from the device's event log: which pulse widths were really
delivered, when (device clock, us), and whether the device ended disarmed.

Host events (a kill, a service call from another process) are placed on the
device clock with a bound from ARM round trips: an ARM command logged at device
time ``d``, requested at host time ``h0`` and answered at ``h1``, puts the offset
device - host in ``[d - h1, d - h0]`` (both clocks are CLOCK_MONOTONIC). A
reaction is measured from the earliest device time the host event can have had,
so it is never under-estimated.
"""

import inspect
import json
from pathlib import Path
import signal
import subprocess
import sys
import time

from harness.rig import BOUND_US, GraphRig, PULSE_US, QUIET_US, REFERENCE_DEG, S1_STEADY
from harness.scripts import REPLAY_SCRIPT, STOP_SCRIPT
from harness.waiting import wait_until
import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from wrist_fes.cli import demo
from wrist_fes.cli.graph import isolated_ros_env
from wrist_fes.sim import realtime
from wrist_fes.storage import bag_reader

S1 = S1_STEADY  # the paper's S1 model with gains that hold the virtual person steadily
PW_MAX_US = int(S1['stimulation.pw_max_us'])
WATCHDOG_US = 100_000  # the device watchdog (protocol v1 default)
TARE_ERROR_DEG = 1.5  # measured minus true angle: accelerometer offsets at 20-30 deg
BIN = Path(sys.executable).parent
IDENTIFICATION = ['-p', 'trials:=3', '-p', 'rest_s:=0.5', '-p', 'peak_us:=250.0',
                  '-p', 'step_us:=5.0', '-p', 'baseline_s:=0.5', '-p', 'min_free_mb:=1',
                  '-p', 'fit:=false', '-p', 'feedback_timeout_s:=1.0',
                  '-p', 'subject_id:=K9', '-p', 'stimulation.amplitude_ma:=25.0',
                  '-p', 'stimulation.frequency_hz:=50.0']


class SafetyGraph(GraphRig):
    """The harness's graph with this file's assertions on the device's event log."""

    def reaction(self, after_us: int, observe_us: int = 400_000, timeout: float = 10.0) -> int:
        """
        Return the delay (us) from ``after_us`` to the first delivered 0 us pulse.

        Checks that the device was stimulating just before ``after_us`` and that
        every later pulse, observed for ``observe_us`` after the first 0, is 0.
        """
        wait_until(lambda: self.zero_delay(after_us) is not None, timeout,
                   f'0 us after {after_us} us')
        reaction = self.zero_delay(after_us)
        self.log.wait_past(after_us + reaction + observe_us)
        t, pw = self.log.pulses()
        before = self.pulses_before(after_us)
        assert before.size and np.all(before > 0), f'not stimulating before the fault: {before}'
        later = pw[t >= after_us + reaction]
        assert np.all(later == 0), f'stimulation resumed after 0: {later[later > 0][:5]}'
        return reaction

    def assert_disarmed(self) -> dict:
        """Assert that the device ended disarmed; return its last state change."""
        states = self.log.states()
        assert states and states[-1]['state'] == 'DISARMED', \
            f'device did not end disarmed (at 0 us but still ARMED): last states {states[-3:]}'
        return states[-1]

    def assert_stays_disarmed(self, since_us: int, host_ready_s: float) -> None:
        """Assert nothing armed the device after ``since_us``, up to 1 s after a restart."""
        quiet = self.quiet(since_us, host_ready_s)
        assert not quiet.arms, f'something armed the device after the fault: {quiet.arms}'
        assert not quiet.armed, f'the device re-armed: {quiet.armed}'
        assert quiet.late_pw.size and np.all(quiet.late_pw == 0), \
            'a pulse above 0 us after the fault'


@pytest.fixture
def graph(procs, tmp_path):
    """Build a :class:`SafetyGraph` on demand; its operator node is closed afterwards."""
    made: list[SafetyGraph] = []

    def make(**kwargs) -> SafetyGraph:
        made.append(SafetyGraph(procs, tmp_path, operator='safety_test_operator', **kwargs))
        return made[-1]
    yield make
    for g in made:
        g.close()


def _seen_at(proc, pattern: str, timeout: float = 30.0) -> float:
    """Wait for ``pattern`` in a process's output; return the host time it was seen."""
    proc.wait_for(pattern, timeout)
    return time.monotonic()


# ---------------------------------------------------------------------- kill -9 of each node


@pytest.mark.ros
@pytest.mark.parametrize('victim', ['wiener_pid', 'angle_filter', 'stim_bridge'])
def test_kill9_of_a_node_gives_zero_within_150ms_disarmed_and_no_rearm(graph, victim):
    g = graph()
    g.stimulate()
    proc = g.graph.members[victim]
    killed_us = g.kill(proc)
    reaction = g.reaction(killed_us)
    print(f'\n{victim} kill -9: 0 us after {reaction / 1000:.1f} ms (device clock, '
          f'+{g.clock.uncertainty_us / 1000:.1f} ms host-clock margin)')
    assert reaction <= BOUND_US, f'{victim} kill: 0 us only after {reaction / 1000:.1f} ms'
    if victim == 'stim_bridge':
        last_command = max(e['t_us'] for e in g.log.commands('SET_PULSE_WIDTH')
                           if e['t_us'] < killed_us + reaction)
        t, pw = g.log.pulses()
        watchdog = realtime.time_to_zero_us(t, pw, last_command)
        assert watchdog is not None and watchdog <= WATCHDOG_US + PULSE_US, watchdog
        assert g.log.states()[-1]['fault'] == 'WATCHDOG'
    g.log.wait_past(killed_us + 300_000)
    final = g.assert_disarmed()
    print(f'{victim} kill -9: device ended {final["state"]}, fault {final["fault"]} '
          f'({final["reason"]})')
    restarted = g.start(victim, wait=False)
    g.assert_stays_disarmed(killed_us, _seen_at(restarted, g.ready_line(victim)))
    wait_until(lambda: g.node.armed is False, 10, 'stim/armed false from the bridge')


@pytest.mark.ros
def test_controller_alone_sends_zero_on_stale_feedback_within_its_bound(graph):
    # Layer 3 in isolation: the device watchdog (400 ms) and the bridge timeout (0.3 s) are
    # set longer than the controller's safety.feedback_timeout_s (0.1 s).
    g = graph(bridge_args=('-p', 'watchdog_ms:=400', '-p', 'command_timeout_s:=0.3'))
    g.stimulate()
    bridge_log_at_kill = len(g.bridge.output())
    killed_us = g.kill(g.angle_filter)
    reaction = g.reaction(killed_us)
    timeout_us = int(S1['safety.feedback_timeout_s'] * 1e6)
    print(f'\ncontroller stale guard alone: 0 us after {reaction / 1000:.1f} ms')
    assert reaction <= timeout_us + 2 * PULSE_US, reaction
    g.controller.wait_for('feedback stale', 5)
    later = [e for e in g.log.states() if e['t_us'] >= killed_us]
    # The controller then asks the bridge to disarm (a plain 'disarm', no fault): that is
    # still layer 3; the device watchdog or the bridge timeout must not have acted.
    assert all(e['reason'] == 'disarm' and e['fault'] == 'NONE' for e in later), \
        f'another layer acted: {later}'
    assert 'no pulse-width command' not in g.bridge.output()[bridge_log_at_kill:]
    t, _ = g.log.pulses()
    commands = [e for e in g.log.commands('SET_PULSE_WIDTH') if e['t_us'] > t[-1] - 300_000]
    assert commands and all(e['value'] == 0 for e in commands), 'the controller must send 0'


@pytest.mark.ros
def test_identification_kill9_mid_ramp_stops_and_keeps_finished_trials(graph, procs, tmp_path):
    g = graph(controller=False)
    full = procs.start('ident_full', ['identification', '--ros-args', *IDENTIFICATION,
                                      '-p', f'output_dir:={tmp_path / "full"}',
                                      '-p', 'min_free_mb:=10000000'])
    assert full.wait_exit(timeout=30) != 0
    assert 'MB free, less than the' in full.output() and 'no stimulation' in full.output()
    assert not [e for e in g.log.commands('ARM') if e['value'] == 1], \
        'a full disk must be reported before anything is armed'
    node, out, bags = None, None, []
    for attempt in range(3):  # a loaded machine can stall a session (watchdog abort, holes)
        wait_until(lambda: g.node.count_publishers('stim/pulse_width') == 0, 60,
                   'no writer on stim/pulse_width (a killed one lingers until its lease ends)')
        out = tmp_path / f'session{attempt}'
        arms_before = len([e for e in g.log.commands('ARM') if e['value'] == 1])
        node = procs.start('identification', ['identification', '--ros-args', *IDENTIFICATION,
                                              '-p', f'output_dir:={out}'])

        def in_ramp_of_trial_3() -> bool:
            t, pw = g.log.pulses()
            arms = [e for e in g.log.commands('ARM') if e['value'] == 1][arms_before:]
            return (len(arms) == 3 and t.size > 0 and pw[-1] >= 150
                    and t[-1] > arms[-1]['t_us'] and g.log.armed())
        wait_until(lambda: in_ramp_of_trial_3() or node.popen.poll() is not None, 60,
                   'the ramp of trial 3')
        if node.popen.poll() is not None:
            print(f'\nsession {attempt} ended early: {node.output().splitlines()[-2:]}')
            continue
        killed_us = g.kill(node)
        reaction = g.reaction(killed_us)
        print(f'\nidentification kill -9: 0 us after {reaction / 1000:.1f} ms')
        assert reaction <= BOUND_US
        g.log.wait_past(killed_us + 300_000)
        g.assert_disarmed()
        restarted = procs.start('identification', [
            'identification', '--ros-args', *IDENTIFICATION, '-p', 'autostart:=false',
            '-p', f'output_dir:={tmp_path / f"again{attempt}"}'])
        g.assert_stays_disarmed(killed_us, _seen_at(restarted, 'call identification/start'))
        restarted.interrupt()
        assert restarted.wait_exit(timeout=20) == 0
        bags = sorted(out.glob('*/bag'))
        assert len(bags) == 1, bags
        holes = _recording_holes(bags[0])
        if not holes:
            break
        print(f'session {attempt}: a stall left holes in the recording {holes}: again')
    assert bags and not _recording_holes(bags[0]), 'no session without recording holes'
    parts = bag_reader.bag_parts(bags)
    assert [(p.label, p.excluded) for p in parts] == [('trial 1', False), ('trial 2', False)]
    with AnyReader([bags[0]]) as reader:
        counts: dict[str, int] = {}
        for connection, t_ns, raw in reader.messages():
            reader.deserialize(raw, connection.msgtype)
            counts[connection.topic] = counts.get(connection.topic, 0) + 1
            assert t_ns * 1e-9 <= parts[-1].end_s + 1e-6, 'trial 3 leaked into the bag'
    assert sum(counts.values()) == sum(p.message_count for p in parts), counts
    assert counts.get('/wrist/angle', 0) > 100 and counts.get('/stim/pulse_width', 0) > 100
    fit = subprocess.run([str(BIN / 'wrist-fes'), 'fit', str(bags[0]), '--structures',
                          'wiener1', '--json'], capture_output=True, text=True, timeout=120)
    assert fit.returncode == 0, fit.stderr[-2000:]
    assert len(json.loads(fit.stdout)['trials']) == 2


def _recording_holes(bag: Path, max_gap_s: float = 0.25) -> list[tuple[str, float]]:
    """Return (trial, gap s) for gaps in wrist/angle longer than ``max_gap_s`` inside a trial."""
    angle = bag_reader.read_series([bag], ['wrist/angle'])['wrist/angle']
    holes = []
    for part in bag_reader.bag_parts([bag]):
        inside = angle.t_s[(angle.t_s >= part.start_s) & (angle.t_s <= part.end_s)]
        gaps = np.diff(inside)
        holes += [(part.label, round(float(gap), 3)) for gap in gaps[gaps > max_gap_s]]
    return holes


# ---------------------------------------------------------------------- stop, limits, writers


@pytest.mark.ros
def test_stop_from_another_terminal_is_immediate_latched_and_needs_arm(graph, procs, tmp_path):
    g = graph()
    trigger = tmp_path / 'stop_now'
    terminal = procs.start('stop_terminal', [sys.executable, '-c', STOP_SCRIPT, str(trigger)])
    terminal.wait_for('ready', 30)
    g.stimulate()
    trigger.touch()
    called = terminal.wait_for(r'calling stim/stop at ([0-9.]+)', 30)
    called_us = g.clock.earliest(float(called.group(1)))
    terminal.wait_for('answer success=True', 15)
    reaction = g.reaction(called_us)
    stop_us = g.log.commands('STOP')[-1]['t_us']
    t, pw = g.log.pulses()
    print(f'\nstim/stop from another process: 0 us after {reaction / 1000:.1f} ms from the call, '
          f'{realtime.time_to_zero_us(t, pw, stop_us) / 1000:.1f} ms from the STOP receipt')
    assert reaction <= BOUND_US
    assert realtime.time_to_zero_us(t, pw, stop_us) <= PULSE_US, 'the next pulse must be 0'
    assert g.assert_disarmed()['fault'] == 'ESTOP'
    g.node.reference(REFERENCE_DEG)  # the controller is alive and commanding: still latched
    g.assert_stays_disarmed(stop_us, time.monotonic())
    assert 'latched until stim/arm' in g.bridge.output()
    arm_us = g.stimulate(steady=False)  # an explicit stim/arm (and a reference) restores it
    assert [e for e in g.log.states() if e['t_us'] >= arm_us][0]['fault'] == 'NONE'


@pytest.mark.ros
def test_angle_above_the_subject_limit_stops_stimulation(graph):
    limit = 20.0
    g = graph(values={**S1, 'safety.angle_max_deg': limit})
    rest = float(np.median(g.log.samples()[1]))
    stopped_us = None
    for _ in range(3):  # a stall on a loaded machine may trip the watchdog first: again
        arm_us = g.stimulate(reference=limit + 10.0, steady=False)
        wait_until(lambda: g.guard_zero_us(arm_us) is not None or not g.log.armed(), 30,
                   'the angle guard or a watchdog')
        stopped_us = g.guard_zero_us(arm_us)
        if stopped_us is not None:
            break
    assert stopped_us is not None, 'the angle guard never stopped the stimulation'
    assert 'clamped to 20 deg' in g.controller.output()
    assert 'above the safety limit safety.angle_max_deg=20' in g.controller.output()
    sample_t, sample_deg = g.log.samples()
    inside = (sample_t > arm_us) & (sample_t <= stopped_us)
    above = [int(t) for t in sample_t[inside & (sample_deg - rest > limit + TARE_ERROR_DEG)]]
    peak = float(sample_deg[inside].max()) - rest
    print(f'\nover-angle: 0 us at {peak:.1f} deg above rest (limit {limit:g}); '
          + (f'{(stopped_us - above[0]) / 1000:.1f} ms after the true angle passed '
             f'{limit + TARE_ERROR_DEG:g} deg' if above else 'before it passed the limit '
             f'+ {TARE_ERROR_DEG} deg'))
    assert peak > limit - TARE_ERROR_DEG, 'stopped far below the limit: not the angle guard'
    assert not above or stopped_us - above[0] <= BOUND_US
    g.log.wait_past(stopped_us + QUIET_US)
    t, pw = g.log.pulses()
    assert np.all(pw[(t >= stopped_us) & (t <= stopped_us + QUIET_US)] == 0), \
        'stimulation resumed without a new reference'


@pytest.mark.ros
def test_second_writer_from_another_process_stops_and_is_reported(graph, procs, tmp_path):
    g = graph()
    trigger = tmp_path / 'replay_now'
    replay = procs.start('bag_replay', [sys.executable, '-c', REPLAY_SCRIPT, str(trigger)])
    replay.wait_for('ready', 30)
    g.stimulate()
    trigger.touch()
    created = replay.wait_for(r'publisher created at ([0-9.]+)', 30)
    created_us = g.clock.earliest(float(created.group(1)))
    g.bridge.wait_for('only one writer is allowed', 15)
    reaction = g.reaction(created_us)
    replayed = [e for e in g.log.commands('SET_PULSE_WIDTH')
                if e['t_us'] >= created_us and e['value'] == PW_MAX_US]
    print(f'\nsecond writer: 0 us {reaction / 1000:.1f} ms after its publisher was created; '
          f'{len(replayed)} replayed command(s) reached the device first')
    # No bound is set for this fault; the time is DDS discovery (benchmark: p50 77 ms, max
    # 1.1 s over 20 repetitions): 2 s catches a check that stopped working.
    assert reaction <= 2_000_000, 'discovery of the second writer took more than 2 s'
    t, pw = g.log.pulses()
    assert pw.max() <= PW_MAX_US, 'a replayed 345 us passed the subject limit'
    g.assert_disarmed()
    status = g.bridge_status(lambda d: d.get('single_writer') == 'False')
    assert 'only one writer' in status['last_reason']
    ok, text = g.node.arm(True)
    assert not ok and 'more than one publisher' in text
    replay.interrupt()
    replay.wait_for('replay ended', 15)
    g.bridge.wait_for('one writer on stim/pulse_width again', 15)
    g.assert_stays_disarmed(created_us + reaction, time.monotonic())


# ---------------------------------------------------------------------- the serial link


@pytest.mark.ros
def test_line_noise_and_a_vanishing_port_no_crash_counted_recovered_disarmed(graph):
    # The virtual device inserts the garbage anywhere, also inside frames: at 10 % of the
    # bytes most frames are lost (a few samples per second arrive), so the loop cannot run.
    g = graph(device_args=('--garbage-fraction', '0.1', '--bitflip-rate', '0.0005'),
              need_angle=False)
    noisy = g.bridge_status(lambda d: int(d['frames_bad']) > 0 and int(d['frames_ok']) > 0)
    assert noisy['link'] == 'up'
    ok, text = g.call_arm(True)  # the ACK may be lost in the noise: the device decides
    g.node.reference(REFERENCE_DEG)
    g.log.wait_past(g.log.last_t_us() + 2_000_000)
    t, pw = g.log.pulses()
    print(f'\nunder line noise: arm answered {ok} ({text}); {np.count_nonzero(pw)} pulses '
          f'above 0 us, max {pw.max():g} us; diagnostics {noisy}')
    assert pw.max() <= PW_MAX_US
    vanish_us = g.clock.earliest(time.monotonic())
    g.device.popen.send_signal(signal.SIGUSR1)
    g.bridge.wait_for('link down', 10)
    g.device.wait_for(r'virtual device ready(.|\n)*virtual device ready', 10)
    g.bridge.wait_for(r'link up(.|\n)*link up', 15)
    g.log.wait_past(vanish_us + WATCHDOG_US + 2 * PULSE_US)
    g.assert_disarmed()
    g.assert_stays_disarmed(vanish_us - BOUND_US + WATCHDOG_US + 2 * PULSE_US,
                            time.monotonic())
    after = g.bridge_status(lambda d: d['link'] == 'up' and int(d['connects']) >= 2)
    print(f'bridge diagnostics after the reconnect: {after}')
    assert int(after['disconnects']) >= 1 and int(after['frames_bad']) > 0
    assert after['state'] == 'DISARMED'
    for proc in (g.device, g.bridge, g.angle_filter, g.controller):
        assert proc.popen.poll() is None, f'{proc.name} crashed:\n{proc.output()[-2000:]}'
    assert 'Traceback' not in g.bridge.output()


# ---------------------------------------------------------------------- discovery scope


def test_graph_processes_discover_on_localhost_only(monkeypatch):
    for key in ('ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOCALHOST_ONLY', 'ROS_STATIC_PEERS',
                'ROS_DOMAIN_ID'):
        monkeypatch.delenv(key, raising=False)
    env = isolated_ros_env(42)
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'  # Iron and later
    assert env['ROS_LOCALHOST_ONLY'] == '1'  # Humble
    assert env['ROS_DOMAIN_ID'] == '42'
    assert 'ROS_STATIC_PEERS' not in env
    assert 'isolated_ros_env()' in inspect.getsource(demo.run), \
        'the demo must start its processes with isolated_ros_env()'
