# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The check's steps on a fake graph and clock: a stop the gains did not cause is made again.

A platform stall (feedback stale, the bridge's command timeout, the device's
watchdog) disarms the bridge during a step; judged, that step looked unsettled and
failed gains that were fine. A stop of the controller's own guards (oscillation,
angle limit) is judged as before.
"""

import pytest

from wrist_fes.cli import check
from wrist_fes.cli.check import _step_again, StepInterrupted, VIRTUAL_STEP_RETRIES
from wrist_fes.control.check import CheckSettings

REFERENCE = 20.0


class FakeClock:
    """time.monotonic and time.sleep on a counter (s)."""

    def __init__(self) -> None:
        self.now = 100.0

    def monotonic(self) -> float:
        return self.now

    def sleep(self, seconds: float) -> None:
        self.now += seconds


class FakeMember:
    """A process's log."""

    def __init__(self) -> None:
        self.text = ''

    def output(self) -> str:
        return self.text


class FakeGraph:
    """The one member the check watches."""

    def __init__(self) -> None:
        self.members = {'wiener_pid_check1': FakeMember()}

    def check_alive(self, names) -> None:
        pass


class FakeOperator:
    """The person as the check sees it: the angle follows the reference in 0.3 s."""

    def __init__(self, clock: FakeClock, graph: FakeGraph, stops: list[str]) -> None:
        self.clock, self.graph = clock, graph
        self.stops = list(stops)  # per step: '' (none), 'stall' or a controller log line
        self.armed = False
        self.angle_deg = 0.0
        self.steps = 0
        self._t0 = 0.0
        self._stop = ''

    def arm_when_connected(self):
        self.armed = True
        self._stop = self.stops[self.steps] if self.steps < len(self.stops) else ''
        self.steps += 1
        return True, 'arm: ok'

    def reference(self, value: float) -> bool:
        self._t0 = self.clock.now
        return True

    def arm(self, on: bool):
        self.armed = on
        return True, 'ok'

    def angles_since(self, t0: float):
        out = []
        for k in range(1, 301):
            t = t0 + 0.02 * k
            y = REFERENCE * min(1.0, (t - t0) / 0.3)
            if self._stop and t - t0 > 2.0:
                y = 0.0  # stimulation stopped: the wrist falls back
            out.append((t, y))
        return out

    def __getattribute__(self, name):
        value = object.__getattribute__(self, name)
        if name == 'armed':
            stop = object.__getattribute__(self, '_stop')
            clock = object.__getattribute__(self, 'clock')
            t0 = object.__getattribute__(self, '_t0')
            if value and stop and clock.now - t0 > 2.0:
                member = object.__getattribute__(self, 'graph').members['wiener_pid_check1']
                if stop != 'stall' and stop not in member.text:
                    member.text += f'[ERROR] 0 us: {stop}\n'
                object.__setattr__(self, 'armed', False)
                return False
        return value


@pytest.fixture
def clock(monkeypatch):
    fake = FakeClock()
    monkeypatch.setattr(check, 'time', fake)
    return fake


def _run(clock, stops, retries=VIRTUAL_STEP_RETRIES):
    graph = FakeGraph()
    operator = FakeOperator(clock, graph, stops)
    shown = []
    result = _step_again(graph, operator, 'wiener_pid_check1', REFERENCE,
                         CheckSettings(), ['wiener_pid_check1'], shown.append, 1, retries)
    return result, operator, shown


def test_a_step_without_a_stop_is_judged_once(clock):
    result, operator, shown = _run(clock, [''])
    assert result.passed and operator.steps == 1 and shown == []


def test_a_stall_stop_is_made_again_and_then_judged(clock):
    result, operator, shown = _run(clock, ['stall', ''])
    assert operator.steps == 2
    assert result.passed  # the repeated step, not the interrupted one
    assert len(shown) == 1 and 'step 1 interrupted' in shown[0]


def test_stalls_on_every_try_end_the_check_with_the_reason(clock):
    with pytest.raises(StepInterrupted, match=f'interrupted {VIRTUAL_STEP_RETRIES + 1} time'):
        _run(clock, ['stall'] * (VIRTUAL_STEP_RETRIES + 1))


def test_on_a_real_stimulator_a_stall_ends_the_check_and_is_never_re_armed(clock):
    graph = FakeGraph()
    operator = FakeOperator(clock, graph, ['stall', ''])
    with pytest.raises(StepInterrupted, match='interrupted 1 time'):
        _step_again(graph, operator, 'wiener_pid_check1', REFERENCE, CheckSettings(),
                    ['wiener_pid_check1'], lambda text: None, 1)  # retries default 0
    assert operator.steps == 1  # armed once, for the step the stall stopped


@pytest.mark.parametrize('line', ['angle above the safety limit: 75 deg',
                                  'oscillation guard: 4 sign changes'])
def test_a_stop_of_the_controllers_guards_is_judged_not_repeated(clock, line):
    result, operator, shown = _run(clock, [line, ''])
    assert operator.steps == 1 and shown == []
    assert not result.passed and 'unsettled' in result.failures
