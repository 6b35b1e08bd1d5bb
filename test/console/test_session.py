# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The console's state model and policies on a fake clock (no sleep, no ROS)."""

import math

from hypothesis import given, strategies as st
import pytest

from wrist_fes.console.session import (ARM_RETRY_PERIOD_S, ARM_RETRY_S, arm_retrying,
                                       ArmConfirm, ArmOutcome, ArmWatch, check_reference,
                                       link_summary, NodeStatus, preset_steps, SampleLog,
                                       StatusBoard)
from wrist_fes.link.backend import NO_WRITER

LIMIT = 72.32


@pytest.mark.parametrize('value', [0, 0.0, 30, '30', '30.5', LIMIT, f'{LIMIT}'])
def test_references_within_the_limit_are_sent(value):
    decision = check_reference(value, LIMIT)
    assert decision.ok and decision.value_deg == pytest.approx(float(value))


@pytest.mark.parametrize('value,words', [
    (-0.1, 'out of range: allowed 0 to 72.32 deg'), (72.33, 'out of range'),
    (99, 'safety.angle_max_deg'), ('abc', 'not a number'), ('', 'not a number'),
    (None, 'not a number'), (True, 'not a number'), ([30], 'not a number'),
    (math.nan, 'not finite'), ('inf', 'not finite'), (-math.inf, 'not finite'),
])
def test_bad_references_are_refused_with_the_reason(value, words):
    decision = check_reference(value, LIMIT)
    assert not decision.ok and words in decision.reason


def test_no_reference_without_a_known_limit():
    assert 'not known' in check_reference(10, None).reason
    assert not check_reference(10, math.nan).ok


@given(st.floats(allow_nan=True, allow_infinity=True))
def test_a_sent_reference_is_always_within_the_limit(value):
    decision = check_reference(value, LIMIT)
    assert not decision.ok or 0.0 <= decision.value_deg <= LIMIT


def test_presets_stop_at_the_limit():
    assert preset_steps(LIMIT) == [0, 10, 20, 30, 40, 50]
    assert preset_steps(25.0) == [0, 10, 20]
    assert preset_steps(None) == []


def test_arm_needs_the_code_of_the_request_in_time():
    confirm = ArmConfirm(window_s=15.0)
    assert confirm.confirm('a', 'x', 0.0) == (False, 'no arm request to confirm (press ARM '
                                                     'first)')
    code = confirm.request('a', 10.0)
    assert confirm.confirm('a', code, 24.9) == (True, '')
    assert not confirm.confirm('a', code, 25.0)[0], 'a code is used once'
    code = confirm.request('a', 30.0)
    assert 'allowed within 15 s' in confirm.confirm('a', code, 45.1)[1]
    code = confirm.request('a', 50.0)
    assert 'another page' in confirm.confirm('b', code, 51.0)[1]
    code = confirm.request('a', 60.0)
    assert 'wrong' in confirm.confirm('a', code + 'x', 61.0)[1]
    first = confirm.request('a', 70.0)
    confirm.request('a', 71.0)
    assert not confirm.confirm('a', first, 72.0)[0], 'a new request voids the old code'


def test_the_arming_page_closed_for_over_1_s_stops():
    watch = ArmWatch(timeout_s=1.0)
    watch.opened('page', 0.0)
    watch.armed_by('page', 1.0)
    watch.contact('page', 2.0)
    assert watch.tick(2.5) is None
    watch.closed('page', 3.0)
    assert watch.tick(3.9) is None and watch.tick(4.0) is None
    reason = watch.tick(4.01)
    assert reason is not None and 'lost its connection for 1.010 s' in reason
    assert watch.tick(5.0) is None, 'one stop per loss; the owner is released'


def test_a_reload_of_the_arming_page_within_1_s_does_not_stop():
    watch = ArmWatch(timeout_s=1.0)
    watch.opened('page', 0.0)
    watch.armed_by('page', 0.0)
    watch.closed('page', 1.0)
    assert watch.tick(1.5) is None
    watch.opened('page', 1.9)  # the same tab reloaded: the same session id
    assert watch.tick(2.05) is None
    watch.contact('page', 2.5)
    assert watch.tick(3.4) is None and watch.owner == 'page'


def test_a_connected_but_silent_page_counts_as_lost():
    watch = ArmWatch(timeout_s=1.0)
    watch.opened('page', 0.0)
    watch.armed_by('page', 0.0)
    watch.contact('page', 0.5)
    assert watch.tick(1.5) is None
    assert watch.tick(1.51) is not None


def test_other_pages_and_disarm_release_and_policy_off():
    watch = ArmWatch(timeout_s=1.0)
    watch.opened('a', 0.0)
    watch.opened('b', 0.0)
    watch.armed_by('a', 0.0)
    watch.closed('b', 0.1)
    watch.contact('a', 5.0)
    assert watch.tick(5.5) is None, 'another page closing does not stop'
    watch.armed_changed(False, 0.3)
    assert watch.owner == 'a', 'a disarm reported within the grace may predate the arm'
    watch.armed_changed(False, 6.0)
    assert watch.owner is None
    watch.closed('a', 6.0)
    assert watch.tick(8.0) is None, 'disarmed: nothing to stop'
    off = ArmWatch(timeout_s=1.0, enabled=False)
    off.opened('a', 0.0)
    off.armed_by('a', 0.0)
    off.closed('a', 0.0)
    assert off.tick(100.0) is None
    with pytest.raises(ValueError, match='above 0'):
        ArmWatch(timeout_s=0.0)


def test_an_owner_never_seen_is_absent():
    watch = ArmWatch(timeout_s=1.0)
    watch.armed_by('ghost', 0.0)
    assert watch.absence_s('ghost', 0.1) == math.inf
    assert watch.tick(0.1) is not None


def test_forget_idle_keeps_the_owner():
    watch = ArmWatch()
    for s in ('a', 'b'):
        watch.opened(s, 0.0)
        watch.closed(s, 0.0)
    watch.armed_by('a', 0.0)
    watch.forget_idle(100.0)
    assert watch.absence_s('a', 100.0) == 100.0 and watch.absence_s('b', 100.0) == math.inf


def test_sample_log_keeps_30_s_and_returns_what_is_new():
    log = SampleLog(horizon_s=30.0)
    for i in range(4000):
        log.append(i * 0.01, float(i))
    assert log.seq == 4000
    assert log.after(3990) == [(pytest.approx(i * 0.01), float(i)) for i in range(3990, 4000)]
    assert log.after(4000) == []
    window = log.after(0)
    assert window[-1][0] - window[0][0] <= 30.0 and len(window) == 3001
    assert log.latest() == (pytest.approx(39.99), 3999.0)
    assert SampleLog().latest() is None


def _status(name, level='OK', t=0.0, **values):
    return NodeStatus(name, level, f'{name} says {level}', {k: str(v) for k, v in values.items()},
                      t)


def test_status_board_marks_stale_rows():
    board = StatusBoard(stale_s=3.0)
    board.update(_status('stim_bridge: link', t=0.0))
    board.update(_status('angle_filter: wrist angle', 'WARN', t=9.0))
    rows = {r['name']: r for r in board.rows(10.0)}
    assert rows['stim_bridge: link']['level'] == 'STALE'
    assert 'no status for 10 s' in rows['stim_bridge: link']['message']
    assert rows['angle_filter: wrist angle']['level'] == 'WARN'


def test_link_summary_armed_fault_and_rate():
    board = StatusBoard()
    assert link_summary(board, None, 0.0)['state'] == 'unknown'
    board.update(_status('stim_bridge: link', t=0.0, link='up', fault='NONE',
                         sample_rate_hz='99.50'))
    assert link_summary(board, True, 1.0) == {'link': 'up', 'state': 'armed', 'cause': '',
                                              'imu_rate_hz': 99.5}
    board.update(_status('angle_filter: wrist angle', t=1.0, imu_rate_hz='100.0'))
    assert link_summary(board, False, 1.5)['imu_rate_hz'] == 100.0
    board.update(_status('stim_bridge: link', 'ERROR', t=2.0, link='up', fault='ESTOP',
                         last_reason='stim/stop'))
    summary = link_summary(board, False, 2.5)
    assert summary['state'] == 'fault' and summary['cause'] == 'ESTOP: stim/stop'
    board.update(_status('stim_bridge: link', 'ERROR', t=3.0, link='down', fault='NONE'))
    assert link_summary(board, False, 3.5)['link'] == 'down'
    assert link_summary(board, False, 10.0)['link'] == 'unknown', 'stale bridge status'


class FakeClock:
    """A clock that only moves when the code under test sleeps."""

    def __init__(self) -> None:
        self.t = 100.0
        self.sleeps: list[float] = []

    def __call__(self) -> float:
        return self.t

    def sleep(self, seconds: float) -> None:
        self.sleeps.append(seconds)
        self.t += seconds


class FakeArmService:
    """stim/arm as the bridge answers: the given answers in turn, then the last one again."""

    def __init__(self, *answers: tuple[bool, str]) -> None:
        self.answers = list(answers)
        self.calls = 0

    def __call__(self) -> tuple[bool, str]:
        self.calls += 1
        return self.answers[min(self.calls, len(self.answers)) - 1]


REFUSED = (False, f'{NO_WRITER}: no pulse-width command has arrived yet (allowed 0.1 s); '
                  'start the controller')


def test_arm_retries_the_no_writer_refusal_until_the_bridge_arms():
    clock = FakeClock()
    service = FakeArmService(REFUSED, REFUSED, REFUSED, (True, 'armed'))
    outcome = arm_retrying(service, NO_WRITER, clock, clock.sleep)
    assert outcome == ArmOutcome(True, 'armed', 4)
    assert clock.sleeps == [ARM_RETRY_PERIOD_S] * 3


def test_arm_gives_up_on_the_no_writer_refusal_after_a_few_s_and_returns_it():
    clock = FakeClock()
    service = FakeArmService(REFUSED)
    outcome = arm_retrying(service, NO_WRITER, clock, clock.sleep)
    assert not outcome.ok and outcome.message == REFUSED[1]
    # the last try at or just past the deadline, the one before it still before
    assert 100.0 + ARM_RETRY_S <= clock.t < 100.0 + ARM_RETRY_S + ARM_RETRY_PERIOD_S
    assert service.calls == outcome.tries == len(clock.sleeps) + 1
    assert 30 <= outcome.tries <= 32


@pytest.mark.parametrize('answer', [
    (False, 'arm refused: the device has not acknowledged CONFIGURE since the link came up'),
    (False, 'link to /dev/ttyACM0 is down: cannot arm'),
    (False, 'service stim/arm is not available'),
    (False, f'the bridge said {NO_WRITER}'),  # the prefix only, not anywhere in the text
])
def test_arm_never_retries_any_other_refusal(answer):
    clock = FakeClock()
    service = FakeArmService(answer, (True, 'armed'))
    outcome = arm_retrying(service, NO_WRITER, clock, clock.sleep)
    assert outcome == ArmOutcome(False, answer[1], 1) and clock.sleeps == []


def test_arm_without_a_retryable_refusal_tries_once():
    for retryable in (None, ''):
        service = FakeArmService(REFUSED, (True, 'armed'))
        clock = FakeClock()
        assert arm_retrying(service, retryable, clock, clock.sleep).tries == 1


def test_a_stop_ends_the_retries_and_no_arm_follows_it():
    clock = FakeClock()
    service = FakeArmService(REFUSED, REFUSED, (True, 'armed'))
    stopped = []
    outcome = arm_retrying(service, NO_WRITER, clock, lambda s: stopped.append(s),
                           cancelled=lambda: bool(stopped))
    assert outcome.abandoned and not outcome.ok and 'STOP was pressed' in outcome.message
    assert service.calls == 1, 'an arm call after the STOP'
