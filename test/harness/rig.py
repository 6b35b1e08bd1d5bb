# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The graph on a device: virtual device, stim_bridge, angle_filter and wiener_pid as processes.

:class:`GraphRig` starts the device and the nodes as separate processes of a
:class:`wrist_fes.cli.graph.Graph`, drives them through an operator node in this
process (arm, stop, references) and judges the outcome from the device's event
log: which pulse widths were really delivered, when (device clock, us), and
whether the device ended disarmed. The process tests (``test/test_safety_graph.py``,
``test/nodes/test_stim_bridge.py``) and the benchmarks (``bench_safety``,
``bench_graph``) put their assertions or their tables on top of it.
"""

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
import time

from diagnostic_msgs.msg import DiagnosticArray
from harness.devices import Device, device_named, PROTOCOL_V1
from harness.events import DeviceClock, EventTail, guard_zero_us
from harness.processes import isolated_graph
from harness.waiting import NotReady, wait_until
import numpy as np

from wrist_fes.cli.graph import Graph, Member
from wrist_fes.control.verification import verified
from wrist_fes.hardware import CONTROL_PERIOD_S
from wrist_fes.nodes.operator import OperatorThread
from wrist_fes.sim import realtime
from wrist_fes.storage.subject import paper_subject, STIMULATION, write_stimulation, write_subject

# The paper's S1 model with gains that hold the virtual person steadily: both the placeholder
# gains of paper_subject() and those of `wrist-fes tune` on the paper model make it oscillate
# between 0 and pw_max (kp 0.01, ki 0.05 hold 30 deg within 0.1 deg in an offline VirtualRig run).
S1_STEADY = {**paper_subject('S1'), 'control.kp': 0.01, 'control.ki': 0.05, 'control.kd': 0.0,
             'control.n': 20.0}
# Tracking a changing reference: the law `wrist-fes tune` keeps for virtual S1 (a plain PID on
# degrees with a dead-zone offset; gains from an offline run of the main job's path).
TRACKING_CONTROL = {'control.mode': 'plain', 'control.kp': 0.95, 'control.ki': 4.4,
                    'control.kd': 0.026, 'control.n': 8.8, 'control.feedforward': False,
                    'control.offset_us': 110.0}
PULSE_US = round(CONTROL_PERIOD_S * 1e6)  # one pulse period at 50 Hz (us)
BOUND_US = 150_000  # the requirement: delivered pulse width 0 within 150 ms of a fault
QUIET_US = 1_000_000  # a restarted node must leave the device disarmed this long
REFERENCE_DEG = 30.0
READY = {'angle_filter': 'publishing wrist/angle', 'wiener_pid': 'wiener_pid for',
         'identification': 'call identification/start'}
STOP_ORDER = ['identification', 'wiener_pid', 'angle_filter', 'stim_bridge', 'virtual_device']


@dataclass(frozen=True)
class Quiet:
    """What the device did from a fault to 1 s after the graph was whole again."""

    until_us: int
    arms: list[dict]  # ARM commands with value 1 after the fault
    armed: list[dict]  # ARMED state changes after the fault
    late_pw: np.ndarray  # pulse widths delivered from the fault + its bound to until_us (us)


class GraphRig:
    """
    A virtual device, stim_bridge, (optionally) angle_filter and wiener_pid, and an operator.

    :param graph: the processes' owner (a test's ``procs`` or an isolated graph);
        this process must already be on its ROS domain.
    :param workdir: where the link, the subject file and the event log go.
    :param values: subject values for the nodes' ``--params-file`` (None: no subject
        file; the bridge then gets a stimulation-only file, the paper's 25 mA and 50 Hz
        with the 350 us ceiling, and no controller can run).
    :param device: which stimulator the virtual device plays and the bridge drives
        (a :class:`harness.devices.Device` or the name of one in ``DEVICES``).
    """

    def __init__(self, graph: Graph, workdir: Path, values: dict | None = S1_STEADY, *,
                 device: Device | str = PROTOCOL_V1, device_args: tuple[str, ...] = (),
                 bridge_args: tuple[str, ...] = (), angle_filter: bool = True,
                 controller: bool = True, need_angle: bool = True,
                 operator: str = 'harness_operator') -> None:
        self.graph = graph
        self.workdir = workdir
        self.device_kind = device = device_named(device)
        self.bridge_args = list(bridge_args)
        self.link = workdir / 'tty'
        # verified: the rigs test the safety paths, not the gains (docs/safety.md)
        self.subject = None if values is None else write_subject(workdir / 'subject.yaml',
                                                                 verified(values))
        self.stimulation = self.subject or write_stimulation(
            workdir / 'stimulation.yaml', {**{k: paper_subject('S1')[k] for k in STIMULATION},
                                           'stimulation.pw_max_us': 350.0})
        self.log = EventTail(workdir / 'events.jsonl', device.pw_commands, device.normalise)
        self.clock = DeviceClock()
        self.attempts = 0
        self.diagnostics: list[dict[str, str]] = []
        self.op: OperatorThread | None = None
        try:
            self._bring_up(device_args, angle_filter, controller, need_angle, operator)
        except BaseException:
            self.close()
            raise

    @classmethod
    def isolated(cls, workdir: Path, values: dict | None = S1_STEADY, **options) -> 'GraphRig':
        """
        Return a rig on a graph of its own (fresh ROS domain, joined here) in a new ``workdir``.

        The processes' logs go to ``workdir/logs``; if the rig does not come up, the
        processes it started are stopped before the error propagates.
        """
        workdir.mkdir(parents=True)
        graph = isolated_graph(workdir / 'logs')
        try:
            return cls(graph, workdir, values, **options)
        except BaseException:
            graph.stop_all(STOP_ORDER)
            raise

    def _bring_up(self, device_args: tuple[str, ...], angle_filter: bool, controller: bool,
                  need_angle: bool, operator: str) -> None:
        self.graph.start('virtual_device', self.device_kind.device_argv(
            self.link, self.log.path, device_args))
        self.graph.wait_for('virtual_device', self.device_kind.device_ready, 30)
        self.start('stim_bridge', wait=False)
        if angle_filter:
            self.start('angle_filter', wait=False)
        if controller:
            self.start('wiener_pid', wait=False)
        self.graph.wait_for('stim_bridge', self.device_kind.bridge_ready, 30)
        self.op = OperatorThread(operator)
        self.node.create_subscription(DiagnosticArray, 'diagnostics', self._on_diagnostics, 10)
        if not self.node.wait_for_bridge(30):
            raise NotReady('stim/arm and stim/stop never appeared')
        if need_angle and not self.node.wait_for_angle(30):
            raise NotReady('no wrist/angle')
        if controller:
            self.graph.wait_for('wiener_pid', READY['wiener_pid'], 30)
            wait_until(lambda: self.node.count_publishers('stim/pulse_width') == 1, 30,
                       'wiener_pid on stim/pulse_width')
        for _ in range(3):
            self.call_arm(False)

    # ------------------------------------------------------------------ processes

    @property
    def node(self):
        """Return the operator node in this process (an Operator of wrist_fes.nodes.operator)."""
        assert self.op is not None, 'the operator node is closed'
        return self.op.node

    @property
    def device(self) -> Member:
        """Return the virtual device process."""
        return self.graph.members['virtual_device']

    @property
    def bridge(self) -> Member:
        """Return the newest stim_bridge process."""
        return self.graph.members['stim_bridge']

    @property
    def angle_filter(self) -> Member:
        """Return the newest angle_filter process."""
        return self.graph.members['angle_filter']

    @property
    def controller(self) -> Member | None:
        """Return the newest wiener_pid process (None if none was started)."""
        return self.graph.members.get('wiener_pid')

    def ready_line(self, name: str) -> str:
        """Return the pattern a node prints once it is ready."""
        return self.device_kind.bridge_ready if name == 'stim_bridge' else READY[name]

    def start(self, name: str, wait: bool = True, extra: tuple[str, ...] = ()) -> Member:
        """(Re)start a node process with the subject file; wait until it is ready."""
        subject = [] if self.subject is None else ['--params-file', str(self.subject)]
        args = {'stim_bridge': ['--params-file', str(self.stimulation),
                                *self.device_kind.bridge_ros_args(self.link), *self.bridge_args],
                'angle_filter': [*subject, '-p', 'calibration_s:=0.5'],
                'wiener_pid': subject}.get(name, [])
        member = self.graph.start(name, [name, '--ros-args', *args, *extra])
        if wait:
            member.wait_for(self.ready_line(name), 30)
        return member

    def stop(self) -> None:
        """Stop every process in a safe order (controller first, device last), then close."""
        self.graph.stop_all(STOP_ORDER)
        self.close()

    def close(self) -> None:
        """Destroy the operator node (the processes end with their graph)."""
        if self.op is not None:
            self.op.close()
            self.op = None

    # ------------------------------------------------------------------ operator

    def _on_diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            if status.name.startswith('stim_bridge'):
                self.diagnostics.append({kv.key: kv.value for kv in status.values})

    def call_arm(self, arm: bool) -> tuple[bool, str]:
        """
        Call stim/arm; use the ARM command it logs to bound the device clock.

        The bound holds even if the ACK was lost: the command left after ``before``
        and reached the device before the call returned.
        """
        count = len(self.log.commands('ARM'))
        before = time.monotonic()
        ok, text = self.node.arm_when_connected() if arm else self.node.arm(False)
        after = time.monotonic()
        try:
            wait_until(lambda: len(self.log.commands('ARM')) > count, 3, 'the ARM in the log')
        except NotReady:
            return False, f'{text} (no ARM reached the device)'
        event = self.log.commands('ARM')[count]
        if event['value'] == int(arm):
            self.clock.add(int(event['t_us']), before, after)
        return ok, text

    def steady(self) -> bool:
        """Return True after one second of stimulation (every pulse > 0, angle within 6 deg)."""
        t, pw = self.log.pulses()
        angles = self.log.sample_deg[-100:]
        if t.size < 60 or len(angles) < 100 or not self.log.armed():
            return False
        recent = pw[t >= t[-1] - 1_000_000]
        return bool(np.all(recent > 0)) and max(angles) - min(angles) < 6.0

    def stimulated_since(self, t_us: int) -> bool:
        """Return True if a pulse above 0 us was delivered after device time ``t_us``."""
        t, pw = self.log.pulses()
        return bool(np.any(pw[t > t_us] > 0))

    def stimulate(self, reference: float = REFERENCE_DEG, timeout: float = 60.0,
                  steady: bool = True) -> int:
        """
        Arm, command ``reference`` and wait for steady stimulation; return the arm time (us).

        A loaded machine can stall the loop until a guard trips (which is correct); then
        this arms and commands again, as an operator would, until ``timeout``. With
        ``steady`` False one pulse above 0 us after the arm is enough.

        :raises NotReady: if no attempt got there within ``timeout`` s.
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
                # A guard may disarm within one poll of the first pulse (the angle limit
                # 0.25 s after the arm): the pulse is in the log all the same.
                if not steady and self.stimulated_since(arm_us):
                    return arm_us
            self.node.arm(False)
            time.sleep(0.5)  # an operator's pace, not a tight loop of arm requests
        raise NotReady(f'no steady stimulation at {reference} deg within {timeout} s '
                       f'({self.attempts} attempts)')

    # ------------------------------------------------------------------ faults

    def kill(self, member: Member) -> int:
        """SIGKILL a process; return the earliest device time (us) of the kill."""
        now = time.monotonic()
        member.kill9()
        return self.clock.earliest(now)

    def zero_delay(self, after_us: int) -> int | None:
        """Return the delay (us) from ``after_us`` to the first delivered 0 us pulse, or None."""
        return realtime.time_to_zero_us(*self.log.pulses(), after_us)

    def pulses_before(self, after_us: int) -> np.ndarray:
        """Return the pulse widths (us) delivered in the 3 pulse periods before ``after_us``."""
        t, pw = self.log.pulses()
        return pw[(t < after_us) & (t >= after_us - 3 * PULSE_US)]

    def guard_zero_us(self, since_us: int) -> int | None:
        """Return when the host first brought the output to 0 us after ``since_us`` (no fault)."""
        return guard_zero_us(self.log, since_us)

    def quiet(self, since_us: int, host_ready_s: float, bound_us: int = BOUND_US) -> Quiet:
        """
        Wait 1 s past ``host_ready_s`` (device clock); return what followed ``since_us``.

        Pulses count as late from ``since_us + bound_us`` (the fault's bound, us) on.
        """
        until = self.clock.earliest(host_ready_s) + QUIET_US
        self.log.wait_past(until)
        arms = [e for e in self.log.commands('ARM') if e['t_us'] > since_us and e['value'] == 1]
        armed = [e for e in self.log.states() if e['t_us'] > since_us and e['state'] == 'ARMED']
        t, pw = self.log.pulses()
        return Quiet(until, arms, armed, pw[(t > since_us + bound_us) & (t <= until)])

    def events_now(self, timeout: float = 10.0) -> None:
        """Wait until the event log holds everything the device did up to this moment."""
        self.log.wait_past(self.clock.latest(time.monotonic()), timeout)

    def bridge_status(self, predicate: Callable[[dict[str, str]], bool],
                      timeout: float = 10.0) -> dict[str, str]:
        """Wait for a stim_bridge diagnostics status satisfying ``predicate``; return it."""
        start = len(self.diagnostics)
        wait_until(lambda: any(predicate(d) for d in self.diagnostics[start:]), timeout,
                   'a matching stim_bridge diagnostics status')
        return next(d for d in self.diagnostics[start:] if predicate(d))
