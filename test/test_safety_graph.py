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
import math
from pathlib import Path
import signal
import subprocess
import sys
import time
from typing import Callable, Dict, List, Optional, Tuple

from diagnostic_msgs.msg import DiagnosticArray
import numpy as np
import pytest
from rosbags.highlevel import AnyReader

from wrist_fes.cli import demo
from wrist_fes.cli.graph import isolated_ros_env
from wrist_fes.nodes.operator import OperatorThread
from wrist_fes.sim import realtime
from wrist_fes.storage import bag_reader
from wrist_fes.storage.subject import paper_subject, write_subject

# The paper's S1 model with gains that hold the virtual person steadily: both the placeholder
# gains of paper_subject() and those of `wrist-fes tune` on the paper model make it oscillate
# between 0 and pw_max (kp 0.01, ki 0.05 hold 30 deg within 0.1 deg in an offline VirtualRig run).
S1 = {**paper_subject('S1'), 'control.kp': 0.01, 'control.ki': 0.05, 'control.kd': 0.0,
      'control.n': 20.0}
PW_MAX_US = int(S1['stimulation.pw_max_us'])
BOUND_US = 150_000  # issue 7: delivered pulse width 0 within 150 ms
WATCHDOG_US = 100_000  # the device watchdog (protocol v1 default)
PULSE_US = 20_000  # one pulse period at 50 Hz
QUIET_US = 1_000_000  # a restarted node must leave the device disarmed this long
REFERENCE_DEG = 30.0
TARE_ERROR_DEG = 1.5  # measured minus true angle: accelerometer offsets at 20-30 deg
BIN = Path(sys.executable).parent
IDENTIFICATION = ['-p', 'trials:=3', '-p', 'rest_s:=0.5', '-p', 'peak_us:=250.0',
                  '-p', 'step_us:=5.0', '-p', 'baseline_s:=0.5', '-p', 'min_free_mb:=1',
                  '-p', 'fit:=false', '-p', 'feedback_timeout_s:=1.0',
                  '-p', 'subject_id:=K9']

# A terminal of its own: started (and its rclpy loaded) before the test stimulates, so that
# its start-up does not load the CPU at the moment measured; calls stim/stop once the
# trigger file given as argv[1] appears.
STOP_SCRIPT = """
import os, sys, time
import rclpy
from std_srvs.srv import Trigger
rclpy.init()
node = rclpy.create_node('safety_test_stop_terminal')
client = node.create_client(Trigger, 'stim/stop')
if not client.wait_for_service(timeout_sec=30.0):
    print('stim/stop not available', flush=True)
    sys.exit(1)
print('ready', flush=True)
while not os.path.exists(sys.argv[1]):
    time.sleep(0.002)
print(f'calling stim/stop at {time.monotonic():.6f}', flush=True)
future = client.call_async(Trigger.Request())
rclpy.spin_until_future_complete(node, future, timeout_sec=10.0)
result = future.result()
print(f'answer success={result.success} message={result.message}', flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""

# Like `ros2 bag play` of a recorded session: another process that starts publishing
# stim/pulse_width (345 us, above the subject limit) once the trigger file appears.
REPLAY_SCRIPT = """
import os, sys, time
import rclpy
from rclpy.executors import ExternalShutdownException
from std_msgs.msg import Float64
rclpy.init()
node = rclpy.create_node('safety_test_bag_replay')
print('ready', flush=True)
while not os.path.exists(sys.argv[1]):
    time.sleep(0.002)
pub = node.create_publisher(Float64, 'stim/pulse_width', 10)
print(f'publisher created at {time.monotonic():.6f}', flush=True)
node.create_timer(0.02, lambda: pub.publish(Float64(data=345.0)))
try:
    rclpy.spin(node)
except (KeyboardInterrupt, ExternalShutdownException):
    pass
finally:
    node.destroy_node()
    rclpy.try_shutdown()
    print('replay ended', flush=True)
"""


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    """Poll ``condition`` (an event in another process) until it holds or fail naming it."""
    deadline = time.monotonic() + timeout
    while not condition():
        assert time.monotonic() < deadline, f'timed out after {timeout} s waiting for {what}'
        time.sleep(0.02)


class EventTail:
    """The device's JSON-lines event log, read incrementally (complete lines only)."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._offset = 0
        self._rest = b''
        self.kinds: Dict[str, List[dict]] = {}

    def update(self) -> Dict[str, List[dict]]:
        """Read what was appended since the last call; return every event by kind."""
        try:
            with open(self.path, 'rb') as handle:
                handle.seek(self._offset)
                data = handle.read()
        except FileNotFoundError:
            return self.kinds
        self._offset += len(data)
        lines = (self._rest + data).split(b'\n')
        self._rest = lines.pop()
        for line in lines:
            try:
                event = json.loads(line)
            except json.JSONDecodeError:
                continue
            self.kinds.setdefault(event.get('kind', ''), []).append(event)
        return self.kinds

    def pulses(self) -> Tuple[np.ndarray, np.ndarray]:
        """Return (t_us, pw_us) of every delivered pulse so far."""
        return realtime.delivered_pulses(self.update())

    def last_t_us(self) -> int:
        """Return the device time of the newest pulse (-1 if none yet)."""
        pulses = self.update().get('pulse', [])
        return int(pulses[-1]['t_us']) if pulses else -1

    def commands(self, msg: str) -> List[dict]:
        """Return the logged commands of one type (SET_PULSE_WIDTH, ARM, STOP, CONFIGURE)."""
        return [e for e in self.update().get('command', []) if e.get('msg') == msg]

    def states(self) -> List[dict]:
        """Return the state changes so far."""
        return list(self.update().get('state', []))

    def armed(self) -> bool:
        """Return True if the newest state change armed the device."""
        states = self.states()
        return bool(states) and states[-1]['state'] == 'ARMED'

    def wait_past(self, t_us: int, timeout: float = 10.0) -> None:
        """Wait until the log holds a pulse at or after device time ``t_us``."""
        wait_until(lambda: self.last_t_us() >= t_us, timeout, f'device time {t_us} us')


class DeviceClock:
    """Bounds on the offset device clock - host monotonic clock (us), from ARM round trips."""

    def __init__(self) -> None:
        self.low = -math.inf
        self.high = math.inf

    def add(self, device_us: int, host_before_s: float, host_after_s: float) -> None:
        """Narrow the bounds with a command logged at ``device_us`` between two host times."""
        self.low = max(self.low, device_us - host_after_s * 1e6)
        self.high = min(self.high, device_us - host_before_s * 1e6)

    def earliest(self, host_s: float) -> int:
        """Return the earliest device time (us) a host event at ``host_s`` can have had."""
        assert math.isfinite(self.low), 'the device clock was never calibrated'
        return int(math.floor(host_s * 1e6 + self.low))

    @property
    def uncertainty_us(self) -> float:
        """Return the width of the offset interval (us)."""
        return self.high - self.low


class SafetyGraph:
    """Virtual device, stim_bridge, angle_filter and (optionally) wiener_pid, and an operator."""

    def __init__(self, procs, tmp_path: Path, values: Optional[dict] = None,
                 device_args: Tuple[str, ...] = (), bridge_args: Tuple[str, ...] = (),
                 controller: bool = True, need_angle: bool = True) -> None:
        self.procs = procs
        self.bridge_args = list(bridge_args)
        self.link = tmp_path / 'tty'
        self.subject = write_subject(tmp_path / 'subject.yaml', values or S1)
        self.log = EventTail(tmp_path / 'events.jsonl')
        self.clock = DeviceClock()
        self.attempts = 0
        self.device = procs.start('vdev', ['wrist-fes', 'virtual-device', '--link',
                                           str(self.link), '--events', str(self.log.path),
                                           *device_args])
        self.device.wait_for('virtual device ready')
        self.bridge = self.start_bridge(wait=False)
        self.filter = self.start_filter(wait=False)
        self.controller = self.start_controller(wait=False) if controller else None
        self.bridge.wait_for('configure: ok', 30)
        self.op = OperatorThread('safety_test_operator')
        self.node = self.op.node
        self.diagnostics: List[Dict[str, str]] = []
        self.node.create_subscription(DiagnosticArray, 'diagnostics', self._on_diagnostics, 10)
        assert self.node.wait_for_bridge(30), 'stim/arm and stim/stop never appeared'
        assert not need_angle or self.node.wait_for_angle(30), 'no wrist/angle'
        if controller:
            self.controller.wait_for('wiener_pid for', 30)
            wait_until(lambda: self.node.count_publishers('stim/pulse_width') == 1, 30,
                       'wiener_pid on stim/pulse_width')
        for _ in range(3):
            self.call_arm(False)

    # ------------------------------------------------------------------ processes

    def start_bridge(self, wait: bool = True):
        """Start stim_bridge with the subject file, as the launch file does."""
        proc = self.procs.start('bridge', ['stim_bridge', '--ros-args', '--params-file',
                                           str(self.subject), '-p', f'port:={self.link}',
                                           *self.bridge_args])
        if wait:
            proc.wait_for('configure: ok', 30)
        return proc

    def start_filter(self, wait: bool = True):
        """Start angle_filter with the subject file and a short start-up calibration."""
        proc = self.procs.start('filter', ['angle_filter', '--ros-args', '--params-file',
                                           str(self.subject), '-p', 'calibration_s:=0.5'])
        if wait:
            proc.wait_for('publishing wrist/angle', 30)
        return proc

    def start_controller(self, wait: bool = True):
        """Start wiener_pid with the subject file."""
        proc = self.procs.start('wiener_pid', ['wiener_pid', '--ros-args', '--params-file',
                                               str(self.subject)])
        if wait:
            proc.wait_for('wiener_pid for', 30)
        return proc

    def close(self) -> None:
        """Destroy the operator node (the processes end with the procs fixture)."""
        self.op.close()

    # ------------------------------------------------------------------ operator

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.startswith('stim_bridge'):
                self.diagnostics.append({kv.key: kv.value for kv in status.values})

    def call_arm(self, arm: bool) -> Tuple[bool, str]:
        """
        Call stim/arm; use the ARM command it logs to bound the device clock.

        The bound holds even if the ACK was lost: the command left after ``before``
        and reached the device before the call returned.
        """
        count = len(self.log.commands('ARM'))
        before = time.monotonic()
        ok, text = self.node.arm(arm)
        after = time.monotonic()
        try:
            wait_until(lambda: len(self.log.commands('ARM')) > count, 3, 'the ARM in the log')
        except AssertionError:
            return False, f'{text} (no ARM reached the device)'
        event = self.log.commands('ARM')[count]
        if event['value'] == int(arm):
            self.clock.add(int(event['t_us']), before, after)
        return ok, text

    def steady(self) -> bool:
        """Return True after one second of stimulation (every pulse > 0, angle within 6 deg)."""
        t, pw = self.log.pulses()
        samples = self.log.update().get('sample', [])
        if t.size < 60 or len(samples) < 100 or not self.log.armed():
            return False
        recent = pw[t >= t[-1] - 1_000_000]
        angles = [s['true_angle_deg'] for s in samples[-100:]]
        return bool(np.all(recent > 0)) and max(angles) - min(angles) < 6.0

    def stimulate(self, reference: float = REFERENCE_DEG, timeout: float = 60.0,
                  steady: bool = True) -> int:
        """
        Arm, command ``reference`` and wait for steady stimulation; return the arm time (us).

        A loaded machine can stall the loop until a guard trips (which is correct); then
        this arms and commands again, as an operator would, until ``timeout``. With
        ``steady`` False one pulse above 0 us after the arm is enough.
        """
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.attempts += 1
            ok, _ = self.call_arm(True)
            if ok:
                arm_us = self.log.commands('ARM')[-1]['t_us']
                self.node.reference(reference)
                attempt_end = min(deadline, time.monotonic() + 8.0)
                while time.monotonic() < attempt_end and self.log.armed():
                    if self.steady() if steady else self.stimulated_since(arm_us):
                        return arm_us
                    time.sleep(0.05)
            self.node.arm(False)
            time.sleep(0.5)  # an operator's pace, not a tight loop of arm requests
        raise AssertionError(f'no steady stimulation at {reference} deg within {timeout} s '
                             f'({self.attempts} attempts)')

    def kill(self, proc) -> int:
        """SIGKILL a process; return the earliest device time (us) of the kill."""
        now = time.monotonic()
        proc.kill9()
        return self.clock.earliest(now)

    def reaction(self, after_us: int, observe_us: int = 400_000, timeout: float = 10.0) -> int:
        """
        Return the delay (us) from ``after_us`` to the first delivered 0 us pulse.

        Checks that the device was stimulating just before ``after_us`` and that
        every later pulse, observed for ``observe_us`` after the first 0, is 0.
        """
        def zero_delay() -> Optional[int]:
            t, pw = self.log.pulses()
            return realtime.time_to_zero_us(t, pw, after_us)
        wait_until(lambda: zero_delay() is not None, timeout, f'0 us after {after_us} us')
        reaction = zero_delay()
        self.log.wait_past(after_us + reaction + observe_us)
        t, pw = self.log.pulses()
        before = pw[(t < after_us) & (t >= after_us - 3 * PULSE_US)]
        assert before.size and np.all(before > 0), f'not stimulating before the fault: {before}'
        later = pw[t >= after_us + reaction]
        assert np.all(later == 0), f'stimulation resumed after 0: {later[later > 0][:5]}'
        return reaction

    def stimulated_since(self, t_us: int) -> bool:
        """Return True if a pulse above 0 us was delivered after device time ``t_us``."""
        t, pw = self.log.pulses()
        return bool(np.any(pw[t > t_us] > 0))

    def assert_disarmed(self) -> dict:
        """Assert that the device ended disarmed; return its last state change."""
        states = self.log.states()
        assert states and states[-1]['state'] == 'DISARMED', \
            f'device did not end disarmed (at 0 us but still ARMED): last states {states[-3:]}'
        return states[-1]

    def assert_stays_disarmed(self, since_us: int, host_ready_s: float) -> None:
        """Assert nothing armed the device after ``since_us``, up to 1 s after a restart."""
        until = self.clock.earliest(host_ready_s) + QUIET_US
        self.log.wait_past(until)
        arms = [e for e in self.log.commands('ARM') if e['t_us'] > since_us and e['value'] == 1]
        assert not arms, f'something armed the device after the fault: {arms}'
        armed = [e for e in self.log.states() if e['t_us'] > since_us and e['state'] == 'ARMED']
        assert not armed, f'the device re-armed: {armed}'
        t, pw = self.log.pulses()
        late = pw[(t > since_us + BOUND_US) & (t <= until)]
        assert late.size and np.all(late == 0), 'a pulse above 0 us after the fault'

    def bridge_status(self, predicate: Callable[[Dict[str, str]], bool],
                      timeout: float = 10.0) -> Dict[str, str]:
        """Wait for a stim_bridge diagnostics status satisfying ``predicate``; return it."""
        start = len(self.diagnostics)
        wait_until(lambda: any(predicate(d) for d in self.diagnostics[start:]), timeout,
                   'a matching stim_bridge diagnostics status')
        return next(d for d in self.diagnostics[start:] if predicate(d))


@pytest.fixture
def graph(procs, tmp_path):
    """Build a :class:`SafetyGraph` on demand; its operator node is closed afterwards."""
    made: List[SafetyGraph] = []

    def make(**kwargs) -> SafetyGraph:
        made.append(SafetyGraph(procs, tmp_path, **kwargs))
        return made[-1]
    yield make
    for g in made:
        g.close()


def _seen_at(proc, pattern: str, timeout: float = 30.0) -> float:
    """Wait for ``pattern`` in a process's output; return the host time it was seen."""
    proc.wait_for(pattern, timeout)
    return time.monotonic()


# ---------------------------------------------------------------------- kill -9 of each node

RESTART = {'wiener_pid': ('start_controller', 'wiener_pid for'),
           'angle_filter': ('start_filter', 'publishing wrist/angle'),
           'stim_bridge': ('start_bridge', 'configure: ok')}


@pytest.mark.ros
@pytest.mark.parametrize('victim', ['wiener_pid', 'angle_filter', 'stim_bridge'])
def test_kill9_of_a_node_gives_zero_within_150ms_disarmed_and_no_rearm(graph, victim):
    g = graph()
    g.stimulate()
    proc = {'wiener_pid': g.controller, 'angle_filter': g.filter, 'stim_bridge': g.bridge}[victim]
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
    start, ready = RESTART[victim]
    restarted = getattr(g, start)(wait=False)
    g.assert_stays_disarmed(killed_us, _seen_at(restarted, ready))
    wait_until(lambda: g.node.armed is False, 10, 'stim/armed false from the bridge')


@pytest.mark.ros
def test_controller_alone_sends_zero_on_stale_feedback_within_its_bound(graph):
    # Layer 3 in isolation: the device watchdog (400 ms) and the bridge timeout (0.3 s) are
    # set longer than the controller's safety.feedback_timeout_s (0.1 s).
    g = graph(bridge_args=('-p', 'watchdog_ms:=400', '-p', 'command_timeout_s:=0.3'))
    g.stimulate()
    bridge_log_at_kill = len(g.bridge.output())
    killed_us = g.kill(g.filter)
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
        counts: Dict[str, int] = {}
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


def _recording_holes(bag: Path, max_gap_s: float = 0.25) -> List[Tuple[str, float]]:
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


def _guard_zero_us(g: SafetyGraph, since_us: int) -> Optional[int]:
    """Return when the host first brought the output to 0 us after ``since_us`` (no fault)."""
    pulses = [e for e in g.log.update().get('pulse', []) if e['t_us'] > since_us]
    first_on = next((k for k, e in enumerate(pulses) if e['pw_us'] > 0), None)
    if first_on is None:
        return None
    zero = next((int(e['t_us']) for e in pulses[first_on:] if e['pw_us'] == 0), None)
    if zero is None:
        return None
    # 0 us from the host side: armed at 0, or disarmed on request ('disarm', no fault)
    # by the controller's guard; a watchdog trip is another layer, not the guard.
    faults = [e for e in g.log.update().get('state', [])
              if since_us < e['t_us'] <= zero and e['fault'] != 'NONE']
    return None if faults else zero


@pytest.mark.ros
def test_angle_above_the_subject_limit_stops_stimulation(graph):
    limit = 20.0
    g = graph(values={**S1, 'safety.angle_max_deg': limit})
    rest = float(np.median([s['true_angle_deg'] for s in g.log.update()['sample']]))
    stopped_us = None
    for _ in range(3):  # a stall on a loaded machine may trip the watchdog first: again
        arm_us = g.stimulate(reference=limit + 10.0, steady=False)
        wait_until(lambda: _guard_zero_us(g, arm_us) is not None or not g.log.armed(), 30,
                   'the angle guard or a watchdog')
        stopped_us = _guard_zero_us(g, arm_us)
        if stopped_us is not None:
            break
    assert stopped_us is not None, 'the angle guard never stopped the stimulation'
    assert 'clamped to 20 deg' in g.controller.output()
    assert 'above the safety limit safety.angle_max_deg=20' in g.controller.output()
    samples = [s for s in g.log.update()['sample'] if arm_us < s['t_us'] <= stopped_us]
    above = [s['t_us'] for s in samples if s['true_angle_deg'] - rest > limit + TARE_ERROR_DEG]
    peak = max(s['true_angle_deg'] for s in samples) - rest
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
    for proc in (g.device, g.bridge, g.filter, g.controller):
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
