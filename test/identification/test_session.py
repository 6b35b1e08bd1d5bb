# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The identification session (pure) on a fake clock, against a fake bridge and bag.

:class:`Harness` plays the node: every 10 ms it delivers an angle sample (1 deg +
0.5 deg per us of the pulse width delivered while armed, like the process test's
fake bridge), every 20 ms it ticks the session, and it carries out the actions:
sends are recorded with the time and the armed state, arm requests are answered
after ``answer_delay_s`` (or never), bag parts are kept in a list.
"""

import math

import numpy as np
import pytest

from wrist_fes.errors import ConfigError
from wrist_fes.identification import excitation
from wrist_fes.identification import session as ids
from wrist_fes.identification.ramp import ramp_profile

PEAK_US = 30.0
FAST = {'rest_s': 0.5, 'peak_us': PEAK_US, 'step_us': 1.0, 'baseline_s': 0.3, 'fit': False,
        'feedback_timeout_s': 0.3, 'excitation_trials': 0, 'where': '/tmp/T1',
        'bag': '/tmp/T1/bag'}


class Harness:
    """The node's part, on a fake clock; see the module docstring."""

    def __init__(self, answer_delay_s: float = 0.005, arm_ok: bool = True,
                 answer: bool = True, flat_trials=(), silent_above_us=None,
                 disarm_above_us=None, nan_above_us=None, arm_ready: bool = True,
                 stop_ready: bool = True, **config) -> None:
        self.now = 0.0
        self.session = ids.RampSession(ids.SessionConfig(**{**FAST, **config}), self.now)
        self.answer_delay_s, self.arm_ok, self.answer = answer_delay_s, arm_ok, answer
        self.flat_trials, self.silent_above_us = set(flat_trials), silent_above_us
        self.disarm_above_us, self.nan_above_us = disarm_above_us, nan_above_us
        self.bridge = ids.Bridge(arm_ready, stop_ready)
        self.armed = False
        self.arms = 0
        self.silent = False
        self.pw = 0.0  # last command the bridge took (0 while disarmed)
        self.sends: list[tuple[float, float, bool]] = []  # (t, us, armed)
        self.arm_requests: list[tuple[float, bool]] = []
        self.pending: list[tuple[float, ids.Arm]] = []
        self.actions: list[tuple[float, object]] = []
        self.parts: list[ids.ClosePart] = []
        self.part_open = False
        self.logs: list[tuple[str, str]] = []
        self.finish: ids.Finish | None = None
        self.finishes: list[ids.Finish] = []
        self.stops = 0
        self.fail_open_bag: str | None = None
        self.fail_open_part: str | None = None
        self.fit_ok = True

    # --- the node's side -----------------------------------------------------------
    def apply(self, actions) -> None:
        for action in actions:
            self.actions.append((self.now, action))
            getattr(self, '_' + type(action).__name__.lower())(action)

    def _send(self, a: ids.Send) -> None:
        self.sends.append((self.now, a.pw_us, self.armed))
        self.pw = a.pw_us if self.armed else 0.0
        if self.disarm_above_us is not None and self.armed and a.pw_us >= self.disarm_above_us:
            self.armed, self.pw, self.disarm_above_us = False, 0.0, None
            self.session.on_armed(self.now, False)
        if self.silent_above_us is not None and a.pw_us >= self.silent_above_us:
            self.silent = True

    def _arm(self, a: ids.Arm) -> None:
        self.arm_requests.append((self.now, a.on))
        if self.answer:
            self.pending.append((self.now + self.answer_delay_s, a))

    def _disarmnow(self, a: ids.DisarmNow) -> None:
        self.arm_requests.append((self.now, False))
        self.armed, self.pw = False, 0.0

    def _stop(self, a: ids.Stop) -> None:
        self.stops += 1
        self.armed, self.pw = False, 0.0

    def _openbag(self, a: ids.OpenBag) -> None:
        self.apply(self.session.bag_opened(self.now, self.fail_open_bag))

    def _openpart(self, a: ids.OpenPart) -> None:
        if self.fail_open_part is None:
            self.part_open = True
        self.apply(self.session.part_opened(self.now, self.fail_open_part))

    def _closepart(self, a: ids.ClosePart) -> None:
        assert self.part_open, f'{a} without an open part'
        self.part_open = False
        self.parts.append(a)
        self.apply(self.session.part_closed(self.now, f'part_{len(self.parts)}.mcap', 10))

    def _closebag(self, a: ids.CloseBag) -> None:
        pass

    def _release(self, a: ids.Release) -> None:
        self.sends.append((self.now, 0.0, self.armed))

    def _fit(self, a: ids.Fit) -> None:
        self.apply(self.session.fit_done(self.now, self.fit_ok))

    def _finish(self, a: ids.Finish) -> None:
        self.finishes.append(a)
        if a.leave:
            self.finish = a

    def _log(self, a: ids.Log) -> None:
        self.logs.append((a.level, a.text))

    # --- the bridge and the clock --------------------------------------------------------
    def _answer_due(self) -> None:
        due = [(t, a) for t, a in self.pending if t <= self.now]
        self.pending = [(t, a) for t, a in self.pending if t > self.now]
        for _, a in due:
            if self.arm_ok:
                self.armed = a.on
                self.arms += int(a.on)
                if not a.on:
                    self.pw = 0.0
            self.apply(self.session.on_arm_answer(self.now, a.request, self.arm_ok,
                                                  'ok' if self.arm_ok else 'device fault'))

    def _angle(self) -> float:
        flat = self.arms in self.flat_trials
        pw = self.pw if self.armed else 0.0
        if self.nan_above_us is not None and pw >= self.nan_above_us:
            return math.nan
        return 1.0 + (0.0 if flat else 0.5 * pw)

    def step(self) -> None:
        """Run 20 ms: two angle samples (10 ms apart), answers due, one tick."""
        for _ in range(2):
            self.now = round(self.now + 0.01, 9)
            self._answer_due()
            if not self.silent:
                self.session.on_angle(self.now, self._angle())
            self.session.on_armed(self.now, self.armed)
        self.apply(self.session.tick(self.now, self.bridge))

    def run(self, seconds: float = 120.0, until=None) -> None:
        end = self.now + seconds
        while self.now < end and self.finish is None:
            self.step()
            if until is not None and until():
                return

    # --- reading what happened --------------------------------------------------------------
    def text(self) -> str:
        return '\n'.join(t for _, t in self.logs)

    def armed_runs(self) -> list[np.ndarray]:
        """Per arm window, the commands sent while armed, zeros trimmed."""
        starts = [t for t, on in self.arm_requests if on]
        ends = [t for t, on in self.arm_requests if not on]
        runs = []
        for t0, t1 in zip(starts, ends):
            v = np.array([us for t, us, armed in self.sends if armed and t0 <= t <= t1])
            nz = np.flatnonzero(v)
            runs.append(v[nz[0]:nz[-1] + 1] if nz.size else v[:0])
        return runs


# ---------------------------------------------------------------------- a whole session

def test_two_trials_follow_the_ramp_disarm_between_and_flag_the_flat_one():
    h = Harness(flat_trials={2}, trials=2)
    h.run()
    assert h.finish == ids.Finish(ids.Outcome.DONE, True)
    assert [on for _, on in h.arm_requests] == [True, False, True, False]
    assert all(us == 0.0 for _, us, armed in h.sends if not armed), \
        'a non-zero pulse width was sent while disarmed'
    profile = ramp_profile(PEAK_US, 1.0)
    for run in h.armed_runs():
        np.testing.assert_array_equal(run, profile[1:-1])
    assert [p.label for p in h.parts] == ['trial 1', 'trial 2']
    assert [p.excluded for p in h.parts] == [False, True]
    assert 'electrode off' in h.parts[1].reason
    assert h.session.kept == ['trial 1'] and h.session.flagged == ['trial 2']
    assert 'trial 2/2 ramp' in h.text() and 'FLAGGED' in h.text()
    assert 'fit=false: run `wrist-fes fit /tmp/T1/bag`' in h.text()


def test_one_ramp_step_per_tick_and_zero_us_through_baseline_and_tail():
    h = Harness(trials=1)
    h.run()
    sent = np.array([us for _, us, _ in h.sends])
    times = np.array([t for t, _, _ in h.sends])
    nonzero = np.flatnonzero(sent)
    assert np.allclose(np.diff(times[nonzero]), 0.02), 'one ramp value per 20 ms tick'
    before = times < times[nonzero[0]]
    assert np.all(sent[before] == 0.0) and before.sum() >= int(0.3 / 0.02) - 1, \
        '0 us through the baseline before the ramp'
    assert sent[-1] == 0.0


def test_fit_runs_at_the_end_and_its_result_is_the_exit_code():
    h = Harness(trials=2, fit=True)
    h.run()
    assert any(isinstance(a, ids.Fit) for _, a in h.actions)
    assert h.finish == ids.Finish(ids.Outcome.DONE, True)
    failed = Harness(trials=2, fit=True)
    failed.fit_ok = False
    failed.run()
    assert failed.finish == ids.Finish(ids.Outcome.FIT, True)


def test_all_trials_flagged_is_a_fit_failure_without_fitting():
    h = Harness(trials=2, fit=True, flat_trials={1, 2})
    h.run()
    assert h.finish == ids.Finish(ids.Outcome.FIT, True)
    assert not any(isinstance(a, ids.Fit) for _, a in h.actions)
    assert 'no usable trial to fit' in h.text()


def test_the_publisher_is_released_at_the_end_and_a_later_stop_exits_with_zero():
    h = Harness(trials=1, exit_when_done=False)
    h.run(seconds=30)
    assert h.finish is None, 'exit_when_done=false keeps the node running'
    assert ids.Finish(ids.Outcome.DONE, False) in h.finishes
    released = [i for i, (_, a) in enumerate(h.actions) if isinstance(a, ids.Release)]
    assert len(released) == 1
    assert not any(isinstance(a, ids.Send) for _, a in h.actions[released[0]:]), \
        'nothing is sent after the publisher is released'
    h.session.request_abort('SIGINT received')
    h.step()
    assert h.finish == ids.Finish(ids.Outcome.DONE, True)


# ---------------------------------------------------------------------- aborts

def _abort_batch(h: Harness, t0: float) -> tuple[float, list]:
    """Return the time and the actions of the first batch after t0 that disarms."""
    t_abort = min(t for t, a in h.actions if t > t0 and (
        isinstance(a, ids.Arm) and not a.on or isinstance(a, ids.Stop)))
    return t_abort, [a for t, a in h.actions if t == t_abort]


def test_lost_feedback_sends_zero_and_disarms_first_then_closes_then_fails():
    h = Harness(trials=2, silent_above_us=10.0, feedback_timeout_s=0.3)
    h.run()
    assert h.finish == ids.Finish(ids.Outcome.ABORTED, True)
    assert [on for _, on in h.arm_requests] == [True, False]
    silent_t = next(t for t, us, _ in h.sends if us >= 10.0)
    abort_t, batch = _abort_batch(h, silent_t)
    assert batch[0] == ids.Send(0.0) and isinstance(batch[1], ids.Arm) and not batch[1].on, \
        '0 us first, then the disarm request'
    kinds = [type(a) for a in batch]
    assert kinds.index(ids.ClosePart) > kinds.index(ids.Arm)
    aborted = next(i for i, a in enumerate(batch)
                   if isinstance(a, ids.Log) and 'ABORTED' in a.text)
    assert aborted > kinds.index(ids.CloseBag), 'the reason is logged after the files are closed'
    assert abort_t - silent_t == pytest.approx(0.32, abs=0.021), 'within the timeout + a tick'
    assert max(us for _, us, _ in h.sends) < PEAK_US
    assert 'lost feedback' in h.text() and 'limit 0.3 s' in h.text()
    assert len(h.parts) == 1 and h.parts[0].excluded and h.parts[0].reason.startswith('aborted')


def test_stale_angles_nan_values_are_not_feedback():
    h = Harness(trials=1, nan_above_us=5.0, feedback_timeout_s=0.3)
    h.run()
    assert h.finish == ids.Finish(ids.Outcome.ABORTED, True)
    assert 'lost feedback: no wrist/angle for 0.3' in h.text()
    assert max(us for _, us, _ in h.sends) < 5.0 + 0.3 * 50 + 1


def test_no_angle_ever_aborts_at_the_baseline_without_arming():
    h = Harness(trials=1)
    h.silent = True
    h.session.on_angle(0.0, 1.0)  # the bridge was up once: the session starts
    h.run()
    assert 'lost feedback' in h.text()
    assert [on for _, on in h.arm_requests] == [False], 'no arm request, only the abort disarm'
    assert all(us == 0.0 for _, us, _ in h.sends)


def test_unrequested_disarm_mid_ramp_aborts_with_one_disarm_and_no_second_trial():
    h = Harness(trials=2, disarm_above_us=12.0)
    h.run()
    assert h.finish == ids.Finish(ids.Outcome.ABORTED, True)
    assert 'stim/armed went false' in h.text()
    assert [on for _, on in h.arm_requests] == [True, False], 'no second trial, one disarm'
    assert h.sends[-1][1] == 0.0


def test_a_stale_armed_false_just_after_arming_does_not_abort():
    h = Harness(trials=1, answer=False)
    h.run(until=lambda: h.session.phase == ids.Phase.ARMING)
    request = next(a for _, a in h.actions if isinstance(a, ids.Arm))
    h.armed, h.arms, h.answer = True, 1, True
    h.apply(h.session.on_arm_answer(h.now, request.request, True, 'ok'))
    assert h.session.phase == ids.Phase.RAMP
    h.session.on_armed(h.now, False)  # an old message, sent before the arm took effect
    h.step()
    assert h.session.abort_reason is None
    h.run()
    assert h.finish == ids.Finish(ids.Outcome.DONE, True)
    assert h.session.kept == ['trial 1']


def test_sigint_mid_ramp_sends_zero_before_anything_else():
    h = Harness(trials=2)
    h.run(until=lambda: any(us >= 5 for _, us, _ in h.sends))
    t_signal = h.now
    h.session.request_abort('SIGINT received')
    h.run()
    t_abort, batch = _abort_batch(h, t_signal)
    assert t_abort == pytest.approx(t_signal + 0.02), 'at the next tick'
    assert batch[0] == ids.Send(0.0)
    assert isinstance(batch[1], ids.Arm) and not batch[1].on
    assert not any(us > 0 for t, us, _ in h.sends if t > t_signal)
    assert [on for _, on in h.arm_requests] == [True, False]
    assert h.finish == ids.Finish(ids.Outcome.ABORTED, True)
    assert 'ABORTED' in h.text() and 'SIGINT' in h.text()


def test_abort_without_the_arm_service_calls_stop():
    h = Harness(trials=1)
    h.run(until=lambda: any(us >= 5 for _, us, _ in h.sends))
    h.bridge = ids.Bridge(arm_ready=False, stop_ready=True)
    h.session.request_abort('identification/stop was called')
    h.step()
    assert h.stops == 1 and h.finish == ids.Finish(ids.Outcome.ABORTED, True)


@pytest.mark.parametrize('arm_ok, answer, text', [
    (False, True, 'stim/arm refused to arm for trial 1: device fault'),
    (True, False, 'stim/arm did not answer within 2 s')])
def test_a_refused_or_unanswered_arm_aborts(arm_ok, answer, text):
    h = Harness(trials=1, arm_ok=arm_ok, answer=answer)
    h.run()
    assert text in h.text()
    assert h.finish is not None and h.finish.code == ids.Outcome.ABORTED
    assert all(us == 0.0 for _, us, _ in h.sends)


def test_an_unanswered_abort_disarm_falls_back_to_stop():
    h = Harness(trials=1)
    h.run(until=lambda: any(us >= 5 for _, us, _ in h.sends))
    h.answer = False
    h.session.request_abort('SIGTERM received')
    h.run()
    assert 'disarm not answered; calling stim/stop' in h.text() and h.stops == 1
    assert h.finish == ids.Finish(ids.Outcome.ABORTED, True)


def test_a_late_answer_to_an_old_request_is_ignored():
    h = Harness(trials=1)
    h.run(until=lambda: h.session.phase == ids.Phase.RAMP)
    assert h.session.on_arm_answer(h.now, 999, False, 'late') == []
    h.run()
    assert h.finish == ids.Finish(ids.Outcome.DONE, True)


def test_abort_in_the_tail_keeps_the_complete_trial():
    h = Harness(trials=2)
    h.run(until=lambda: h.session.phase == ids.Phase.TAIL)
    h.session.request_abort('SIGINT received')
    h.run()
    assert [p.excluded for p in h.parts] == [False]
    assert h.session.kept == ['trial 1']


def test_shutdown_mid_ramp_sends_zero_disarms_and_closes_the_files():
    h = Harness(trials=2)
    h.run(until=lambda: any(us >= 5 for _, us, _ in h.sends))
    actions = h.session.shutdown('process exit')
    assert actions[0] == ids.Send(0.0) and actions[1] == ids.DisarmNow()
    assert isinstance(actions[2], ids.ClosePart) and actions[2].excluded
    assert actions[2].reason == 'aborted: process exit'
    assert ids.CloseBag() in actions and actions[-1] == ids.Release()
    assert h.session.tick(h.now + 0.02, h.bridge)[0] == ids.Send(0.0), \
        'no profile value after the shutdown'


# ---------------------------------------------------------------------- start, waiting, I/O

def test_autostart_false_waits_for_the_start_request():
    h = Harness(trials=1, autostart=False)
    h.run(seconds=2.0)
    assert h.arm_requests == [] and 'call identification/start' in h.text()
    ok, text = h.session.request_start()
    assert ok and text == 'session started: /tmp/T1'
    assert h.session.request_start() == (False, 'no new session: this one is '
                                         'waiting for identification/start')
    h.run()
    assert h.finish == ids.Finish(ids.Outcome.DONE, True) and len(h.parts) == 1


def test_waiting_for_the_bridge_times_out_without_stimulation():
    h = Harness(trials=1, arm_ready=False, wait_timeout_s=1.0)
    h.run()
    assert h.finish == ids.Finish(ids.Outcome.ABORTED, True)
    assert 'still waiting for service stim/arm' in h.text()
    assert h.arm_requests == [] and all(us == 0.0 for _, us, _ in h.sends)


def test_a_bag_that_cannot_be_created_ends_the_session_before_any_arm():
    h = Harness(trials=1)
    h.fail_open_bag = '/x is not writable'
    h.run()
    assert h.finish == ids.Finish(ids.Outcome.CONFIG, True)
    assert 'cannot create the session bag: /x is not writable' in h.text()
    assert h.arm_requests == []


def test_no_space_before_a_trial_aborts_it():
    h = Harness(trials=2)
    h.run(until=lambda: len(h.parts) == 1)
    h.fail_open_part = 'only 1 MB free'
    h.run()
    assert 'before trial 2: only 1 MB free' in h.text()
    assert [on for _, on in h.arm_requests] == [True, False, False]
    assert h.finish == ids.Finish(ids.Outcome.ABORTED, True)


# ---------------------------------------------------------------------- progress

def test_session_left_counts_down_with_the_clock():
    h = Harness(trials=2, rest_s=1.0)
    ramp_s = ramp_profile(PEAK_US, 1.0).size * 0.02
    total = 2 * (2 * 0.3 + ramp_s) + 2 * 1.0  # the first trial's rest is counted too
    assert h.session.session_left(0.0) == pytest.approx(total)
    h.run(until=lambda: h.session.phase == ids.Phase.RAMP)
    left_at_ramp = h.session.session_left(h.now)
    assert left_at_ramp == pytest.approx(ramp_s + 0.3 + 1.0 + 2 * 0.3 + ramp_s, abs=0.05)
    h.run(seconds=0.5)
    assert h.session.session_left(h.now) == pytest.approx(left_at_ramp - 0.5, abs=0.03)


def test_progress_lines_every_two_seconds_name_the_trial_and_the_time_left():
    h = Harness(trials=1, peak_us=100.0)
    h.run()
    lines = [(t, a.text) for t, a in h.actions
             if isinstance(a, ids.Log) and 'left in phase' in a.text]
    ramp = [(t, text) for t, text in lines if 'trial 1/1 ramp' in text]
    assert len(ramp) >= 2 and ramp[1][0] - ramp[0][0] == pytest.approx(2.0, abs=0.021)
    assert 'session 0:0' in ramp[0][1]


def test_minutes_format():
    assert ids.minutes(0) == '0:00' and ids.minutes(61.4) == '1:01' and ids.minutes(-3) == '0:00'


def test_angle_rose_needs_more_than_two_degrees_above_the_baseline_median():
    baseline = [5.0, 5.2, 40.0]  # one outlier: the median (5.2) is the rest angle
    assert ids.angle_rose(baseline, [5.0, 7.3])
    assert not ids.angle_rose(baseline, [5.0, 7.2])
    assert not ids.angle_rose(baseline, [])
    assert ids.angle_rose([], [3.0, 5.5]), 'without a baseline the first angle is the rest'
    assert not ids.angle_rose([], [3.0, 4.9])


def test_config_checks_what_one_range_cannot():
    with pytest.raises(ConfigError, match='step_us'):
        ids.SessionConfig(peak_us=10.0, step_us=20.0)
    with pytest.raises(ConfigError, match='excitation_low'):
        ids.SessionConfig(excitation_low=0.6, excitation_high=0.4)


# ---------------------------------------------------------------------- the excitation block

def test_excitation_trials_follow_the_ramps_with_steps_between_safe_levels():
    h = Harness(trials=2, excitation_trials=2, excitation_s=3.0)
    h.run()
    assert h.finish == ids.Finish(ids.Outcome.DONE, True)
    assert [p.label for p in h.parts] == ['trial 1', 'trial 2', 'excitation 1', 'excitation 2']
    assert not any(p.excluded for p in h.parts)
    assert [on for _, on in h.arm_requests] == [True, False] * 4
    levels = h.session.levels
    # the fake: angle = 1 + 0.5 pw, so 5 % / 95 % of 15 deg are passed at 1.5 and 28.5 us
    assert levels.threshold_us == pytest.approx(2.0, abs=1.0)
    assert levels.saturation_us == pytest.approx(29.0, abs=1.0)
    runs = h.armed_runs()
    for run in runs[2:]:
        assert run.size == pytest.approx(3.0 * 50, abs=2)
        assert set(np.unique(run)) <= set(levels.levels_us)
        assert len(set(np.unique(run))) == 3, 'all three levels are visited'
        assert run[0] == levels.low_us and np.count_nonzero(np.diff(run)) >= 2
    assert not np.array_equal(runs[2], runs[3]), 'each trial has its own seeded sequence'
    assert 'excitation block: 2 trial(s)' in h.text()
    assert 'excitation 1/2 steps' in h.text()
    assert 'session done: 2 of 2 ramp trials usable, 2 excitation trial(s)' in h.text()


def test_excitation_is_left_out_when_no_ramp_responded():
    h = Harness(trials=2, excitation_trials=2, flat_trials={1, 2})
    h.run()
    assert [p.label for p in h.parts] == ['trial 1', 'trial 2']
    assert 'excitation block left out' in h.text()


def test_lost_feedback_during_excitation_aborts_the_same_way():
    h = Harness(trials=1, excitation_trials=1, excitation_s=3.0)
    h.run(until=lambda: h.session.trial is not None and h.session.trial.kind == 'excitation'
          and h.session.phase == ids.Phase.RAMP)
    h.silent = True
    t0 = h.now
    h.run()
    t_abort, batch = _abort_batch(h, t0)
    assert t_abort == pytest.approx(t0 + 0.32, abs=0.011)
    assert batch[0] == ids.Send(0.0) and isinstance(batch[1], ids.Arm) and not batch[1].on
    assert h.parts[-1].label == 'excitation 1' and h.parts[-1].excluded
    assert h.finish == ids.Finish(ids.Outcome.ABORTED, True)


def test_excitation_levels_and_profile():
    levels = excitation.levels_between(130.0, 280.0, 0.2, 0.6)
    assert (levels.low_us, levels.high_us) == pytest.approx((160.0, 220.0))
    profile = excitation.excitation_profile(levels, 6.0, 50.0, seed=3)
    assert profile.size == 300 and np.all(profile[:50] == 160.0)
    assert np.all((profile >= 160.0) & (profile <= 220.0))
    again = excitation.excitation_profile(levels, 6.0, 50.0, seed=3)
    np.testing.assert_array_equal(profile, again)
    capped = excitation.levels_between(200.0, 400.0, 0.2, 0.9, peak_us=300.0)
    assert capped.high_us == 300.0
    with pytest.raises(Exception, match='less than 6 us apart'):
        excitation.levels_between(130.0, 140.0, 0.2, 0.6)
    with pytest.raises(ConfigError, match='excitation_s'):
        excitation.excitation_profile(levels, 0.5, 50.0, 0)
