# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
``wrist-fes demo``: the main job, from nothing to a report.

Starts the virtual device (or uses a real port), the bridge, the angle filter,
the recorder and the identification node as separate processes; runs the
identification session; fits and tunes; runs the tuning check on the person
(``wrist-fes check``: small steps, detuned until within bounds, the verified gains
written into the subject file); starts the controller with the verified subject
file; commands the references the tuner chose on ``wrist/reference``
(the paper's 30 and 50 deg where the identified range covers them with margin,
else 40 % and 60 % of the range: :mod:`wrist_fes.control.references`); then plays
a short trajectory (a sine after a minimum-jerk lead-in) and a repeated-task block
(minimum-jerk 0 -> 40 -> 0 deg moves with rests) through the ``reference_profile``
node; stops every process; writes the report. Any failure turns stimulation off first, names
the process and the cause, and exits non-zero.
"""

import argparse
from dataclasses import dataclass
import datetime
import json
import os
from pathlib import Path
import shutil
import subprocess
import sys
import time
from typing import Any

from wrist_fes.cli.graph import executable, Graph, GraphError, isolated_ros_env
from wrist_fes.errors import WristFesError
from wrist_fes.link.backend import DEVICES, READY_PATTERN
from wrist_fes.sim.family import NAMES

STOP_ORDER = ['reference_profile', 'wiener_pid', 'identification', 'console', 'angle_filter',
              'recorder', 'stim_bridge', 'virtual_device']
CONSOLE_STOP = 'STOP from the console'  # the console logs this on every stim/stop it calls
CONSOLE_DISARM = 'stim/arm False from the console'  # ... and this on a disarm from the page
CONSOLE_PAUSE = 'reference_profile/pause from the console'  # a pause from the page
CONSOLE_START = 'reference_profile/start from the console'  # a start or resume from the page
GRAPH_NODES = ['stim_bridge', 'angle_filter', 'wiener_pid', 'recorder']


@dataclass(frozen=True)
class Plan:
    """What one run does (counts and durations in s)."""

    subject: str
    seed: int
    id_trials: int
    id_rest_s: float
    references: tuple  # until the tuner has chosen (see DemoSession.references)
    track_trials: int
    track_s: float
    track_rest_s: float
    calibration_s: float
    excitation_trials: int = 2
    excitation_s: float = 6.0
    profiles: tuple = ()
    fatigue: str = 'mild'

    def estimate_s(self) -> float:
        """Return a rough total duration (s) for the progress display."""
        ramp_s = 14.2
        ident = self.id_trials * ramp_s + (self.id_trials - 1) * self.id_rest_s + 15.0
        ident += self.excitation_trials * (self.excitation_s + 2.0 + self.id_rest_s)
        track = len(self.references) * self.track_trials * (self.track_s + self.track_rest_s)
        played = sum(p.duration_s + PROFILE_REST_S for _, p in self.profiles)
        check = 30.0  # one round of the tuning check; more if it detunes
        return 25.0 + ident + 30.0 + check + track + played + 10.0


PROFILE_REST_S = 5.0  # rest (disarmed) after each profile, s
MAX_PROFILE_REARMS = 2  # re-arms after a trip within one profile, as an operator would
PROFILE_REARM_PAUSE_S = 1.0  # pause before such a re-arm, s


def demo_profiles(quick: bool):
    """
    Return the profiles the demo plays after the steps: (name, profile) pairs.

    A trajectory: minimum-jerk 0 -> 30 deg in 2 s, 1 s hold, a sine 30 +- 10 deg at
    0.25 Hz (16 s, quick 8 s), back to 0 deg in 1.5 s; and a repeated task: minimum-jerk
    0 -> 40 -> 0 deg in 3 s (0.5 s holds), 5 repetitions (quick 3) with 2 s rests.
    """
    from wrist_fes.control.profiles import MinimumJerk, Move, Repeat, Sequence, Sine
    trajectory = Sequence((MinimumJerk(0.0, (Move(30.0, 2.0, 1.0),)),
                           Sine(30.0, 10.0, 0.25, 8.0 if quick else 16.0),
                           MinimumJerk(30.0, (Move(0.0, 1.5, 0.5),))))
    task = MinimumJerk(0.0, (Move(40.0, 1.0, 0.5), Move(0.0, 1.0, 0.5)))
    return (('trajectory', trajectory), ('repeated task', Repeat(task, 3 if quick else 5, 2.0)))


def plan_from_args(args: argparse.Namespace) -> Plan:
    """Build the plan: the paper's protocol, or the short --quick one."""
    quick = bool(args.quick)
    return Plan(subject=args.subject, seed=args.seed,
                id_trials=args.trials or (5 if quick else 10),
                id_rest_s=args.rest if args.rest is not None else (4.0 if quick else 30.0),
                references=(30.0, 50.0), track_trials=args.track_trials or (2 if quick else 5),
                track_s=10.0, track_rest_s=3.0 if quick else 10.0, calibration_s=2.0,
                profiles=() if args.no_profiles else demo_profiles(quick),
                fatigue=args.fatigue)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the demo's options."""
    parser.add_argument('--subject', choices=NAMES, default='S1', metavar='NAME',
                        help='virtual subject: S1, S2 (calibrated to the paper) or a family '
                        'member F01 .. F20 (docs/virtual_device.md; default S1)')
    parser.add_argument('--port', help='a real stimulator port instead of the virtual device')
    parser.add_argument('--device', choices=DEVICES, default='protocol_v1',
                        help='stimulator: the protocol v1 board (default), a RehaStim2 '
                             '(ScienceMode2) or a P24 (ScienceMode4; needs science-mode-4), '
                             'the last two with a separate IMU')
    parser.add_argument('--imu-port',
                        help='rehastim2 or p24 with --port: the IMU port (protocol v1 SAMPLE '
                             'frames)')
    parser.add_argument('--stimulation', type=Path,
                        help="the person's stimulation file (stimulation.amplitude_ma, "
                        'frequency_hz, pw_max_us; ROS parameter format): required with '
                        "--port; default for the virtual device: the virtual subject's "
                        'settings (paper: 25 mA, 50 Hz) with the 350 us ramp ceiling')
    parser.add_argument('--quick', action='store_true',
                        help='fewer trials and shorter rests: the whole run under 5 minutes')
    parser.add_argument('--out', type=Path, help='report folder (default runs/<timestamp>)')
    parser.add_argument('--seed', type=int, default=0, help='virtual subject seed')
    parser.add_argument('--trials', type=int, help='identification trials (default 10)')
    parser.add_argument('--rest', type=float, help='rest between identification trials, s')
    parser.add_argument('--track-trials', type=int, help='tracking trials per reference')
    parser.add_argument('--no-profiles', action='store_true',
                        help='skip the trajectory and the repeated-task block after the steps')
    parser.add_argument('--fatigue', choices=('mild', 'session'), default='mild',
                        help="virtual person's fatigue preset (default mild; session: a "
                             '10-minute session loses 30-50 %% of capacity)')
    parser.add_argument('--console', action='store_true',
                        help='also start the operator console (a web page on 127.0.0.1); its '
                             'URL is printed; STOP on the page ends the demo')
    parser.add_argument('--console-port', type=int, default=8765,
                        help='TCP port of the console (default 8765; 0: any free port)')


class Progress:
    """One status line: phase, step k/N, elapsed / remaining."""

    def __init__(self, total_s: float) -> None:
        self.start = time.monotonic()
        self.total_s = total_s
        self.phase = 'starting'
        self._last = 0.0

    def enter(self, phase: str) -> None:
        """Enter a phase and print it."""
        self.phase = phase
        self.show(force=True)

    def show(self, detail: str = '', force: bool = False) -> None:
        """Print the status line (at most once a second unless forced)."""
        now = time.monotonic()
        if not force and now - self._last < 1.0:
            return
        self._last = now
        elapsed = now - self.start
        remaining = max(self.total_s - elapsed, 0.0)
        print(f'[{_clock(elapsed)} elapsed, ~{_clock(remaining)} left] {self.phase}'
              f'{": " + detail if detail else ""}', flush=True)


def _clock(seconds: float) -> str:
    return f'{int(seconds // 60):02d}:{int(seconds % 60):02d}'


def run(args: argparse.Namespace) -> int:
    """Run the main job; return the exit code."""
    if args.port is not None and args.stimulation is None:
        print('wrist-fes demo: error: --port needs --stimulation FILE: the current, pulse '
              "rate and pulse-width ceiling of this person's stimulation come from their "
              'file', file=sys.stderr)
        return 2
    if args.device == 'p24':
        from wrist_fes.link.p24 import load_library
        try:
            load_library()
        except WristFesError as err:
            print(f'wrist-fes demo: error: {err}', file=sys.stderr)
            return 2
    plan = plan_from_args(args)
    out = args.out or Path('runs') / datetime.datetime.now().strftime('%Y%m%d-%H%M%S')
    out = out.resolve()
    out.mkdir(parents=True, exist_ok=True)
    progress = Progress(plan.estimate_s())
    env = isolated_ros_env()
    for key in ('ROS_DOMAIN_ID', 'ROS_AUTOMATIC_DISCOVERY_RANGE', 'ROS_LOCALHOST_ONLY'):
        os.environ[key] = env[key]  # this process's operator node joins the same graph
    graph = Graph(env, out / 'logs')
    print(f'wrist-fes demo: subject {plan.subject}, report in {out}', flush=True)
    session = DemoSession(plan, out, graph, progress, port=args.port,
                          stimulation=args.stimulation, device=args.device,
                          imu_port=args.imu_port,
                          console_port=args.console_port if args.console else None)
    try:
        session.execute()
    except (GraphError, WristFesError) as err:
        session.abort(str(err))
        return 1
    except KeyboardInterrupt:
        session.abort('interrupted (Ctrl-C)')
        return 130
    finally:
        session.close()
    return session.report()


class DemoSession:
    """The steps of one run, with the state they share."""

    def __init__(self, plan: Plan, out: Path, graph: Graph, progress: Progress,
                 port: str | None, stimulation: Path | None = None,
                 device: str = 'protocol_v1', imu_port: str | None = None,
                 console_port: int | None = None) -> None:
        self.plan = plan
        self.console_port = console_port
        self.console_url: str | None = None
        self.out = out
        self.graph = graph
        self.progress = progress
        self.port = port
        self.device = device
        self.link = port or str(out / 'ttyVFES')
        self.imu_link = imu_port or (self.link + '_imu' if port is None else '')
        self.events = out / 'device_events.jsonl'
        self.operator: Any = None  # an OperatorThread once the graph is up
        self.subject_yaml = out / f'{plan.subject}.yaml'
        self.stimulation = stimulation or self._virtual_stimulation()
        self.tracking_window_us: list[int] = []
        self.tracking_wall_s: list[float] = []  # the step trials, wall time (bag receive)
        self.profile_windows: list[tuple] = []  # (name, device us at start, at end)
        self.trips: list[str] = []  # the profiles re-armed after a trip, one entry each
        self.tune_json: dict = {}
        self.check: Any = None  # the TuningCheck once it ran
        self.references: tuple = plan.references
        self.references_text = 'not chosen yet (the run stopped before tuning)'
        self.failed: str | None = None

    def _virtual_stimulation(self) -> Path:
        """Write the virtual subject's stimulation file (ramps reach the 350 us ceiling)."""
        from wrist_fes.hardware import PW_HARD_MAX_US
        from wrist_fes.storage.subject import paper_subject, STIMULATION, write_stimulation
        values = {**{k: paper_subject(self.plan.subject)[k] for k in STIMULATION},
                  'stimulation.pw_max_us': PW_HARD_MAX_US}
        return write_stimulation(self.out / 'stimulation.yaml', values,
                                 f'virtual subject {self.plan.subject}: the identification '
                                 'session (ramps to the 350 us ceiling)')

    def execute(self) -> None:
        """Run every phase in order."""
        self.start_graph()
        self.identify()
        self.fit_and_tune()
        self.calibrate_angle()
        self.check_on_person()
        self.track()
        self.play_profiles()
        self.stop_graph()

    def start_graph(self) -> None:
        """Start device, bridge, filter and recorder; wait until each is ready."""
        from wrist_fes.nodes.operator import OperatorThread
        self.progress.enter('starting the graph')
        if self.port is None:
            self.graph.start('virtual_device', [
                'wrist-fes', 'virtual-device', '--subject', self.plan.subject,
                '--seed', str(self.plan.seed), '--fatigue', self.plan.fatigue,
                '--link', self.link,
                '--events', str(self.events), '--device', self.device]
                + (['--imu-link', self.imu_link] if self.device != 'protocol_v1' else []))
            self.graph.wait_for('virtual_device', r'virtual device ready', 30)
        bridge = ['stim_bridge', '--ros-args', '--params-file', str(self.stimulation), '-p',
                  f'port:={self.link}']
        if self.device != 'protocol_v1':
            bridge += ['-p', f'device:={self.device}', '-p', f'imu_port:={self.imu_link}']
        self.graph.start('stim_bridge', bridge)
        self.graph.wait_for('stim_bridge', READY_PATTERN, 30)
        self.graph.start('angle_filter', ['angle_filter', '--ros-args', '-p',
                                          f'calibration_s:={self.plan.calibration_s}'])
        if self.console_port is not None:
            self.start_console()
        self.graph.start('recorder', ['recorder', '--ros-args', '-p',
                                      f'output:={self.out / "bag"}'])
        self.operator = OperatorThread('wrist_fes_demo')
        if not self.operator.node.wait_for_bridge(30):
            raise GraphError('stim_bridge: services stim/arm and stim/stop did not appear')
        if not self.operator.node.wait_for_angle(40):
            self.graph.check_alive()
            raise GraphError('angle_filter: no wrist/angle within 40 s:\n'
                             + self.graph.members['angle_filter'].tail())

    def start_console(self) -> None:
        """Start the operator console and print the URL to open (with its token)."""
        self.graph.start('console', ['console', '--ros-args', '-p',
                                     f'port:={self.console_port}'])
        match = self.graph.wait_for('console', r'console: open (http://\S+)', 30)
        self.console_url = match.group(1)
        print(f'operator console: open {self.console_url}  (STOP: Space or Escape on the '
              'page; STOP ends the demo)', flush=True)

    def check_console_stop(self) -> None:
        """Raise GraphError if STOP or a disarm came from the console: the demo never re-arms."""
        member = self.graph.members.get('console')
        if member is None:
            return
        text = member.output()
        if CONSOLE_STOP in text:
            raise GraphError('STOP was pressed on the operator console: stimulation is off '
                             'and the demo ends here')
        if CONSOLE_DISARM in text:
            raise GraphError('the stimulator was disarmed from the operator console: the demo '
                             'ends here (it never re-arms after an operator disarmed)')

    def console_paused_profile(self) -> bool:
        """Return True if the console's last profile action was a pause (not resumed since)."""
        member = self.graph.members.get('console')
        if member is None:
            return False
        text = member.output()
        return text.rfind(CONSOLE_PAUSE) > text.rfind(CONSOLE_START)

    def identify(self) -> None:
        """Run the identification session to its end."""
        plan = self.plan
        self.progress.enter(f'identification: {plan.id_trials} ramp trials, '
                            f'{plan.id_rest_s:g} s rest')
        self.graph.start('identification', [
            'identification', '--ros-args', '--params-file', str(self.stimulation),
            '-p', f'trials:={plan.id_trials}',
            '-p', f'rest_s:={plan.id_rest_s}', '-p', f'output_dir:={self.out / "identification"}',
            '-p', f'subject_id:={plan.subject}', '-p', 'exit_when_done:=true',
            '-p', f'seed:={plan.seed}', '-p', f'excitation_trials:={plan.excitation_trials}',
            '-p', f'excitation_s:={plan.excitation_s}'])
        member = self.graph.members['identification']
        while member.popen.poll() is None:
            self.check_console_stop()
            self.graph.check_alive(['stim_bridge', 'angle_filter', 'recorder']
                                   + (['virtual_device'] if self.port is None else []))
            lines = [ln for ln in member.output().splitlines()
                     if 'trial' in ln.lower() or 'excitation' in ln.lower()]
            self.progress.show(lines[-1].split(']')[-1].strip() if lines else '')
            time.sleep(0.5)
        self.check_console_stop()
        if member.popen.returncode != 0:
            raise GraphError(f'identification exited with code {member.popen.returncode}:\n'
                             f'{member.tail()}')
        found = sorted((self.out / 'identification').rglob(f'{plan.subject}.yaml'))
        if not found:
            raise GraphError('identification finished but wrote no subject YAML under '
                             f'{self.out / "identification"}:\n{member.tail()}')
        shutil.copyfile(found[-1], self.subject_yaml)

    def fit_and_tune(self) -> None:
        """Tune the gains on the identified model (in place in the subject YAML)."""
        self.progress.enter('tuning the controller on the identified model')
        result = subprocess.run([executable('wrist-fes'), 'tune', str(self.subject_yaml),
                                 '--json', '--fallback'], capture_output=True, text=True,
                                timeout=900)
        (self.out / 'tune.log').write_text(result.stdout + result.stderr)
        if result.returncode != 0:
            raise GraphError(f'wrist-fes tune failed ({result.returncode}):\n'
                             f'{result.stderr[-2000:]}')
        self.tune_json = _last_json(result.stdout)
        if self.tune_json.get('references'):
            self.references = tuple(float(r) for r in self.tune_json['references'])
            self.references_text = str(self.tune_json.get('references_text', ''))
        print(f'references: {self.references_text}', flush=True)

    def calibrate_angle(self) -> None:
        """
        Recalibrate the angle at rest (0 us) before tracking: bias, tare, arc offsets.

        angle_filter fits the accelerometer offsets to the identification ramps' arc and
        applies them here; "not enough arc" is only reported, any other refusal fails.
        """
        self.progress.enter('calibrating the angle at rest (bias, tare, arc offsets)')
        ok, text = self.operator.node.calibrate_angle()
        print(f'angle_filter/calibrate: {text}', flush=True)
        if not ok:
            raise GraphError(f'angle_filter/calibrate refused before tracking: {text}')
        if 'arc offsets not applied' in text and 'not enough arc' not in text \
                and 'accel_offset_g is set' not in text:
            raise GraphError(f'angle_filter/calibrate: the arc offsets were refused: {text}')

    def check_on_person(self) -> None:
        """
        Run the tuning check on the person: small steps, detune until within bounds.

        Writes the verified gains, control.verified and the check's figures into the
        subject file; a check that verifies nothing stops the run (no tracking).
        """
        from wrist_fes.cli.check import run_on_graph, VIRTUAL_STEP_RETRIES
        from wrist_fes.control.check import CheckSettings
        self.progress.enter('tuning check on the person (small steps, detune if needed)')
        # a step a stall stopped is made again (re-armed) on the virtual device only
        self.check = run_on_graph(self.graph, self.operator.node, self.subject_yaml,
                                  CheckSettings(), self.out / 'check',
                                  show=lambda text: print(text, flush=True),
                                  step_retries=VIRTUAL_STEP_RETRIES if self.port is None else 0)
        if self.check.verified is None:
            raise GraphError(f'the tuning check verified no gains: {self.check.summary()}')

    def track(self) -> None:
        """Start the controller and run the tracking trials."""
        plan = self.plan
        self.progress.enter('starting wiener_pid with the new subject file')
        # ILC learns only along a repeated task's preview (the block after the steps)
        self.graph.start('wiener_pid', ['wiener_pid', '--ros-args', '--params-file',
                                        str(self.subject_yaml), '-p', 'ilc.enabled:=true'])
        node = self.operator.node
        deadline = time.monotonic() + 30
        while not node.node_on_topics('wiener_pid', 'stim/pulse_width', 'wrist/reference'):
            self.graph.check_alive(['wiener_pid'])
            if time.monotonic() > deadline:
                raise GraphError('wiener_pid: not connected (stim/pulse_width publisher, '
                                 'wrist/reference subscription) within 30 s')
            time.sleep(0.1)
        self.graph.wait_for('wiener_pid', r'0 us until armed and a reference', 30)
        # A new process makes discovery traffic and a short CPU burst in every node:
        # let the graph settle so the first trial does not start in it.
        self._hold(3.0, 'letting the graph settle with the controller running')
        self.tracking_window_us.append(_last_device_time_us(self.events))
        self.tracking_wall_s.append(time.time())
        total = len(self.references) * plan.track_trials
        k = 0
        for reference in self.references:
            for _ in range(plan.track_trials):
                k += 1
                self._tracking_trial(reference, k, total)
        self.tracking_window_us.append(_last_device_time_us(self.events))
        self.tracking_wall_s.append(time.time())

    def _tracking_trial(self, reference: float, k: int, total: int) -> None:
        node = self.operator.node
        self.check_console_stop()
        ok, text = node.arm_when_connected()
        if not ok:
            raise GraphError(f'stim_bridge refused to arm for tracking trial {k}: {text}')
        node.reference(reference)
        self._hold(self.plan.track_s, f'tracking trial {k}/{total}: {reference:g} deg')
        node.reference(0.0)
        self._hold(0.5, f'tracking trial {k}/{total}: back to 0 deg')
        ok, text = node.arm(False)
        if not ok:
            raise GraphError(f'stim_bridge did not disarm after trial {k}: {text}')
        self._hold(self.plan.track_rest_s, f'rest after tracking trial {k}/{total}')

    def play_profiles(self) -> None:
        """Start reference_profile and play each profile of the plan, armed, to its end."""
        import json
        if not self.plan.profiles:
            return
        self.progress.enter('starting reference_profile')
        self.graph.start('reference_profile', ['reference_profile', '--ros-args',
                                               '--params-file', str(self.subject_yaml)])
        self.graph.wait_for('reference_profile', r'reference_profile: angle_max', 30)
        node = self.operator.node
        for name, profile in self.plan.profiles:
            ok, why = node.set_profile(json.dumps(profile.to_dict()))
            if not ok:
                raise GraphError(f'reference_profile refused the {name} profile: {why}')
            ok, text = node.arm_when_connected()
            if not ok:
                raise GraphError(f'stim_bridge refused to arm for the {name}: {text}')
            node.profile_state = None
            ok, text = node.profile('start')
            if not ok:
                raise GraphError(f'reference_profile/start refused the {name}: {text}')
            started = _last_device_time_us(self.events)
            self._follow_profile(name, profile.duration_s)
            self._hold(0.5, f'{name}: done, back at 0 deg', extra=['reference_profile'])
            self.profile_windows.append((name, started, _last_device_time_us(self.events)))
            ok, text = node.arm(False)
            if not ok:
                raise GraphError(f'stim_bridge did not disarm after the {name}: {text}')
            self._hold(PROFILE_REST_S, f'rest after the {name}', extra=['reference_profile'])

    def _follow_profile(self, name: str, duration_s: float) -> None:
        """
        Wait until the profile is done; re-arm after a trip; wait out a pause from the console.

        Paused time does not count against the deadline (the profile's time stands
        still). A pause from the console page is the operator's: the demo waits for the
        page to resume it and never resumes it by itself. A profile stopped from
        outside (reference_profile/stop, e.g. on the page) ends the demo.

        :raises GraphError: past the deadline, on a stop, or as :meth:`_rearm_profile`.
        """
        node = self.operator.node
        allowed_s = duration_s + 15.0
        deadline = last = time.monotonic()
        deadline += allowed_s
        rearms = 0
        while node.profile_state != 3.0:  # DONE
            now = time.monotonic()
            if node.profile_state == 2.0:  # PAUSED: its time stands still
                deadline += now - last
            last = now
            if now > deadline:
                raise GraphError(f'the {name} profile did not finish within {allowed_s:.0f} s '
                                 f'of running (progress state {node.profile_state})')
            if node.profile_state == 4.0:  # STOPPED, not by the demo
                raise GraphError(f'the {name} profile was stopped (reference_profile/stop, '
                                 'e.g. from the console page): the demo ends here')
            if node.profile_state == 2.0 and node.armed is False \
                    and not self.console_paused_profile():  # PAUSED by a trip
                rearms = self._rearm_profile(name, rearms)
            paused = ' (paused from the console: resume it there)' \
                if node.profile_state == 2.0 and self.console_paused_profile() else ''
            self._hold(0.2, f'{name}: {node.profile_elapsed_s:.1f} of {duration_s:.1f} s'
                       + paused, extra=['reference_profile'])

    def _rearm_profile(self, name: str, rearms: int) -> int:
        """
        Re-arm and resume after a guard or the watchdog disarmed mid-profile.

        On the virtual device only (with ``--port`` it stops instead: a guard acted on
        a person). As an operator would, at most ``MAX_PROFILE_REARMS`` times per profile; each
        one is printed and kept in ``self.trips``. The cause is in the nodes' logs (a
        stalled host trips the 100 ms bounds).

        :returns: the re-arms made for this profile so far.
        :raises GraphError: past the limit, or if arming or resuming is refused.
        """
        if self.port is not None:  # a real stimulator: a person decides, never the demo
            raise GraphError(f'the stimulator disarmed during the {name} profile (a guard or '
                             'the device watchdog acted, see the logs); on a real stimulator '
                             'the demo does not re-arm by itself')
        if rearms >= MAX_PROFILE_REARMS:
            raise GraphError(f'the stimulator disarmed during the {name} profile again after '
                             f'{rearms} re-arm(s): stopped (see the logs of the nodes)')
        node = self.operator.node
        self.trips.append(name)
        print(f'{name}: the stimulator disarmed during the profile (a guard or watchdog '
              f'trip, see the logs); re-arming and resuming ({rearms + 1} of at most '
              f'{MAX_PROFILE_REARMS})', flush=True)
        self._hold(PROFILE_REARM_PAUSE_S, f'{name}: paused after a trip',
                   extra=['reference_profile'])
        ok, text = node.arm_when_connected()
        if not ok:
            raise GraphError(f'stim_bridge refused to re-arm for the {name}: {text}')
        ok, text = node.profile('start')
        if not ok:
            raise GraphError(f'reference_profile/start refused to resume the {name}: {text}')
        return rearms + 1

    def _hold(self, seconds: float, detail: str, extra: list[str] | None = None) -> None:
        deadline = time.monotonic() + seconds
        watched = ['stim_bridge', 'angle_filter', 'wiener_pid', 'recorder'] + (extra or [])
        if self.port is None:
            watched.append('virtual_device')
        if 'console' in self.graph.members:
            watched.append('console')
        while time.monotonic() < deadline:
            self.check_console_stop()
            self.graph.check_alive(watched)
            self.progress.show(detail)
            time.sleep(0.05)

    def stop_graph(self) -> None:
        """Stop every process cleanly (controller first) and check the exits."""
        self.progress.enter('stopping the graph')
        for name in STOP_ORDER:
            if name in self.graph.members:
                code = self.graph.stop(name)
                if code not in (0, None) and name != 'identification':
                    print(f'warning: {name} exited with code {code}', flush=True)

    def abort(self, reason: str) -> None:
        """Turn stimulation off first, then say what failed."""
        self.failed = reason
        if self.operator is not None:
            ok, text = self.operator.node.stop()
            print(f'stimulation stop: {text}', flush=True)
        self.graph.stop('reference_profile')
        self.graph.stop('wiener_pid')
        self.graph.stop('identification')
        print(f'wrist-fes demo FAILED: {reason}', file=sys.stderr, flush=True)

    def close(self) -> None:
        """End every process and the operator node."""
        self.graph.stop_all(STOP_ORDER)
        if self.operator is not None:
            self.operator.close()
            self.operator = None

    def report(self) -> int:
        """Analyse the run and write the report; return the exit code."""
        from wrist_fes.cli.report import write_report
        self.progress.enter('writing the report')
        path = write_report(self)
        print(f'report: {path}', flush=True)
        return 0


def _last_device_time_us(events: Path) -> int:
    """Return the device time (us) of the newest event in the log (0 if none)."""
    try:
        with open(events, 'rb') as handle:
            handle.seek(0, 2)
            size = handle.tell()
            handle.seek(max(0, size - 4096))
            lines = handle.read().decode('utf-8', errors='replace').splitlines()
    except OSError:
        return 0
    for line in reversed(lines):
        try:
            return int(json.loads(line)['t_us'])
        except (ValueError, KeyError, TypeError):
            continue
    return 0


def _last_json(text: str) -> dict:
    """Return the last JSON object printed in ``text`` ({} if none)."""
    start = text.find('{')
    if start < 0:
        return {}
    try:
        return json.loads(text[start:])
    except json.JSONDecodeError:
        return {}
