# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
``wrist-fes check SUBJECT.yaml``: the tuning check on the person; verifies the gains.

Needs ``stim_bridge`` and ``angle_filter`` running (the person's graph; the same
ROS_DOMAIN_ID) and no other writer on ``stim/pulse_width``. Per round it starts
``wiener_pid`` in check mode with the round's gains (``--ros-args -p
check_mode:=true``), makes the check steps (arm, step to a fraction of the
span, hold, back to 0 deg, disarm, rest), judges each on the measured
``wrist/angle`` (:mod:`wrist_fes.control.check`: overshoot, oscillation,
settling, the run-time oscillation guard) and stops ``wiener_pid``. A failed
round repeats with every gain and the dead-zone offset x0.6, at most 3 rounds.
When a round passes, the file gets the verified gains, ``control.verified`` (the
fingerprint that lets ``wiener_pid`` run them) and the check's figures under
``check:``; when none
passes, only the ``check:`` report (``result: failed``) is written, and the
command exits with code 4. The main job (``wrist-fes demo``) runs the same
check after tuning.
"""

import argparse
from collections.abc import Callable
from dataclasses import replace
import io
import json
import os
from pathlib import Path
import shutil
import sys
import tempfile
import time
from typing import Any

from ruamel.yaml import YAML

from wrist_fes.cli.graph import Graph, GraphError
from wrist_fes.cli.tune import gains_of, rewrite_control
from wrist_fes.control.check import check_reference_deg, CheckSettings, judge_step, StepResult
from wrist_fes.control.check import TuningCheck
from wrist_fes.control.verification import fingerprint, VERIFIED_KEY
from wrist_fes.errors import ConfigError
from wrist_fes.model.wiener import WienerModel
from wrist_fes.storage.subject import load_subject

EXIT_NOT_VERIFIED = 4
GUARD_LINES = ('gains reduced', 'oscillation guard')
# the controller's own stops for the wrist's motion: they judge the gains
CONTROLLER_STOPS = ('oscillation guard', 'angle above the safety limit')
SETTLE_S = 1.0  # after wiener_pid is connected, before the first step
VIRTUAL_STEP_RETRIES = 2  # on the virtual device: an interrupted step is made again this often


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the arguments of ``wrist-fes check``."""
    parser.add_argument('subject', metavar='SUBJECT.yaml', type=Path,
                        help='subject file; the verified gains and the check are written '
                        'into it')
    defaults = CheckSettings()
    parser.add_argument('--fraction', type=float, default=defaults.fraction,
                        help='check step to this fraction of the span (default 0.4)')
    parser.add_argument('--steps', type=int, default=defaults.steps,
                        help='check steps per round (default 2)')
    parser.add_argument('--max-rounds', type=int, default=defaults.max_rounds,
                        help='rounds at most, each after the first with gains x0.6 '
                        '(default 3)')
    parser.add_argument('--logs', type=Path,
                        help='folder for the per-round subject files and wiener_pid logs '
                        '(default: beside the subject file)')
    parser.add_argument('--json', action='store_true', help='print the report as JSON')


def settings_from(args: argparse.Namespace) -> CheckSettings:
    """Return the check settings of the command line (validated)."""
    return replace(CheckSettings(), fraction=args.fraction, steps=args.steps,
                   max_rounds=args.max_rounds)


def reference_for(path: Path, settings: CheckSettings) -> float:
    """Return the check reference (deg) of a subject file: the fraction of its span."""
    subject = load_subject(path)
    model = WienerModel.from_subject(subject)
    reach = float(model.static_curve(subject['stimulation.pw_max_us'])) - model.rest_angle_deg
    return check_reference_deg(reach, subject['safety.angle_max_deg'], settings)


def _yaml() -> YAML:
    yaml = YAML(typ='rt')
    yaml.preserve_quotes = True
    yaml.width = 4096
    return yaml


def write_check(path: Path, check: TuningCheck) -> None:
    """
    Write the check into the subject file (ruamel round trip, atomic, read back).

    Verified: the verified gains, ``control.verified`` and the ``check:`` report.
    Failed: the ``check:`` report only (``control.verified`` stays none).
    """
    passed = check.verified
    if passed is not None:
        # resets control.verified and drops the old check: report
        rewrite_control(path, passed.gains, offset_us=passed.offset_us)
    yaml = _yaml()
    tree = yaml.load(path.read_text(encoding='utf-8'))
    params = next(iter(tree.values()))['ros__parameters']
    params['check'] = check.report()
    if passed is not None:
        params['control'][VERIFIED_KEY.split('.')[1]] = fingerprint(load_subject(path).values)
    out = io.StringIO()
    yaml.dump(tree, out)
    handle, tmp_name = tempfile.mkstemp(prefix=f'.{path.name}.', dir=str(path.parent))
    tmp = Path(tmp_name)
    try:
        with os.fdopen(handle, 'w', encoding='utf-8') as stream:
            stream.write(out.getvalue())
        written = load_subject(tmp)
        if written.check.get('result') != check.report()['result']:
            raise ConfigError(f'{path}: the check report does not read back')
        os.replace(tmp, path)
    finally:
        tmp.unlink(missing_ok=True)


def count_lines(text: str, lines: tuple[str, ...] = GUARD_LINES) -> int:
    """Return how often the phrases ``lines`` occur in a process's output ``text``."""
    return sum(text.count(line) for line in lines)


def _hold(graph: Graph, seconds: float, watched: list[str]) -> None:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        graph.check_alive(watched)
        time.sleep(0.05)


class StepInterrupted(GraphError):
    """A check step that stimulation stopped for a reason outside the gains."""


def _hold_armed(graph: Graph, operator: Any, seconds: float, watched: list[str]) -> bool:
    """Hold ``seconds`` (s); return False if the bridge was disarmed meanwhile."""
    armed = True
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        graph.check_alive(watched)
        armed = armed and operator.armed is not False
        time.sleep(0.02)
    return armed


def _step(graph: Graph, operator: Any, name: str, reference: float,
          settings: CheckSettings, watched: list[str]) -> StepResult:
    """
    Make one check step on the graph and judge it.

    :raises StepInterrupted: if the bridge disarmed during the step and the
        controller's log names none of :data:`CONTROLLER_STOPS` (feedback stale, the
        bridge's command timeout or the device's watchdog: a stall of the host, not
        the gains); a stop of the controller's own guards is judged (a failure).
    """
    member = graph.members[name]
    before = member.output()
    guard_before = count_lines(before)
    stops_before = count_lines(before, CONTROLLER_STOPS)
    ok, text = operator.arm_when_connected()
    if not ok:
        raise GraphError(f'stim_bridge refused to arm for the tuning check: {text}')
    start_deg = operator.angle_deg
    t0 = time.monotonic()
    operator.reference(reference)
    stayed_armed = _hold_armed(graph, operator, settings.step_s, watched)
    samples = operator.angles_since(t0)
    if not stayed_armed:
        after = member.output()
        if count_lines(after, CONTROLLER_STOPS) == stops_before:
            operator.reference(0.0)
            operator.arm(False)
            raise StepInterrupted('stimulation stopped during the step, not by the '
                                  "controller's guards (see stim_bridge's log: feedback "
                                  'stale, command timeout or device watchdog)')
    operator.reference(0.0)
    _hold(graph, 0.5, watched)
    ok, text = operator.arm(False)
    if not ok:
        raise GraphError(f'stim_bridge did not disarm after a check step: {text}')
    if len(samples) < 10:
        raise GraphError(f'only {len(samples)} wrist/angle samples in a {settings.step_s:g} s '
                         'check step')
    acted = count_lines(member.output()) > guard_before
    return judge_step([t - t0 for t, _ in samples], [a for _, a in samples], reference,
                      float(start_deg), settings, acted)


def _step_again(graph: Graph, operator: Any, name: str, reference: float,
                settings: CheckSettings, watched: list[str], show: Callable[[str], None],
                number: int, retries: int = 0) -> StepResult:
    """
    Make a check step; an interrupted one again after a rest, at most ``retries`` times.

    Making it again re-arms the stimulator after a stop the operator did not ask
    for: only the virtual device's callers allow it (``retries`` > 0). With 0 (a
    real stimulator) the first interruption ends the check with its reason.
    """
    for attempt in range(retries + 1):
        try:
            return _step(graph, operator, name, reference, settings, watched)
        except StepInterrupted as err:
            if attempt == retries:
                raise StepInterrupted(f'check step {number} interrupted {attempt + 1} '
                                      f'time(s): {err}; nothing verified') from None
            show(f'  step {number} interrupted: {err}; making it again after the rest')
            _hold(graph, settings.rest_s, watched)
    raise AssertionError('unreachable')


def run_on_graph(graph: Graph, operator: Any, path: Path, settings: CheckSettings,
                 logs: Path, show: Callable[[str], None] = print,
                 step_retries: int = 0) -> TuningCheck:
    """
    Run the tuning check on a running graph (bridge and filter); write the subject file.

    :param graph: starts and stops ``wiener_pid`` (one process per round).
    :param operator: an :class:`~wrist_fes.nodes.operator.Operator` on the same graph.
    :param path: the subject file (rewritten in place).
    :param step_retries: how often a step that a host stall stopped is made again
        (re-arming); 0 for a real stimulator, :data:`VIRTUAL_STEP_RETRIES` on the
        virtual device.
    :raises GraphError: if a process fails or the bridge refuses.
    """
    if operator.writers() > 0:
        raise GraphError('another writer is on stim/pulse_width (a running wiener_pid or '
                         'identification?): stop it before the tuning check')
    reference = reference_for(path, settings)
    subject = load_subject(path)
    check = TuningCheck(gains_of(subject), settings,
                        tuned_offset_us=subject['control.offset_us'])
    logs.mkdir(parents=True, exist_ok=True)
    while not check.done:
        k = len(check.rounds) + 1
        round_file = logs / f'{path.stem}.check{k}.yaml'
        shutil.copyfile(path, round_file)
        rewrite_control(round_file, check.gains, offset_us=check.offset_us)
        name = f'wiener_pid_check{k}'
        graph.start(name, ['wiener_pid', '--ros-args', '--params-file', str(round_file),
                           '-p', 'check_mode:=true'])
        try:
            graph.wait_for(name, r'0 us until armed and a reference', 30)
            deadline = time.monotonic() + 30
            while not operator.node_on_topics('wiener_pid', 'stim/pulse_width',
                                              'wrist/reference'):
                graph.check_alive([name])
                if time.monotonic() > deadline:
                    raise GraphError(f'{name}: not connected within 30 s')
                time.sleep(0.1)
            _hold(graph, SETTLE_S, [name])
            show(f'tuning check round {k}: gains x{check.factor:.3g} (kp {check.gains.kp:.4g}, '
                 f'ki {check.gains.ki:.4g}, kd {check.gains.kd:.4g}, offset '
                 f'{check.offset_us:g} us), {settings.steps} steps to {reference:.1f} deg')
            steps = []
            for j in range(settings.steps):
                result = _step_again(graph, operator, name, reference, settings, [name],
                                     show, j + 1, step_retries)
                steps.append(result)
                show(f'  step {j + 1}: overshoot {result.overshoot_pct:.1f} %, settling '
                     f'{result.settling_s:.2f} s, sign changes {result.sign_changes}'
                     + (f'; failed: {", ".join(result.failures)}' if result.failures else '')
                     + (' (slow)' if result.slow else ''))
                _hold(graph, settings.rest_s, [name])
        finally:
            graph.stop(name)
        check.record(steps)
    write_check(path, check)
    show(f'tuning check: {check.summary()}')
    return check


def run(args: argparse.Namespace) -> int:
    """Run the check on the running graph; return 0 when verified, 4 when not."""
    from wrist_fes.nodes.operator import OperatorThread
    settings = settings_from(args)
    path = args.subject.resolve()
    load_subject(path)  # a bad file is refused before anything starts
    logs = (args.logs or path.parent / f'{path.stem}-check').resolve()
    graph = Graph(dict(os.environ), logs)
    operator = OperatorThread('wrist_fes_check')
    try:
        node = operator.node
        if not node.wait_for_bridge(30):
            raise GraphError('stim_bridge: services stim/arm and stim/stop did not appear '
                             'within 30 s (is the graph running in this ROS_DOMAIN_ID?)')
        if not node.wait_for_angle(30):
            raise GraphError('angle_filter: no wrist/angle within 30 s')
        check = run_on_graph(graph, node, path, settings, logs,
                             show=lambda text: print(text, flush=True))
    except KeyboardInterrupt:
        operator.node.arm(False)
        print('wrist-fes check: interrupted; disarmed, nothing verified', file=sys.stderr)
        return 130
    except GraphError as err:
        operator.node.arm(False)
        print(f'wrist-fes check: {err}', file=sys.stderr)
        return 1
    finally:
        graph.stop_all([])
        operator.close()
    if args.json:
        print(json.dumps(_json_report(check), indent=2))
    return 0 if check.verified is not None else EXIT_NOT_VERIFIED


def _json_report(check: TuningCheck) -> dict[str, Any]:
    report = check.report()
    report['verified_gains'] = (None if check.verified is None else
                                {'kp': check.verified.gains.kp, 'ki': check.verified.gains.ki,
                                 'kd': check.verified.gains.kd, 'n': check.verified.gains.n})
    return report
