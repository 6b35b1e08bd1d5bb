# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The profile player on a fake clock: start, pause, resume, stop, done, disarm."""

import pytest

from wrist_fes.control.player import PlayerState, ProfilePlayer
from wrist_fes.control.profiles import check_profile, Ramp, Repeat, Step
from wrist_fes.errors import ProfileError


def _player(profile=None, limit=60.0):
    player = ProfilePlayer(preview_samples=5)
    player.load(check_profile(profile or Ramp(0.0, 10.0, 2.0), limit))
    return player


def test_idle_publishes_nothing_and_start_needs_a_profile():
    empty = ProfilePlayer()
    assert not empty.tick(0.0).publish
    with pytest.raises(ProfileError, match='no profile loaded'):
        empty.start(0.0)
    player = _player()
    assert player.state == PlayerState.IDLE and not player.tick(5.0).publish


def test_running_follows_the_clock_not_the_tick_count():
    player = _player()
    assert 'started ramp profile of 2.00 s' in player.start(100.0)
    tick = player.tick(100.0)
    assert tick.publish and tick.reference_deg == 0.0 and tick.state == PlayerState.RUNNING
    tick = player.tick(101.0)  # a tick late by 0.98 s still lands at 1 s of profile time
    assert tick.elapsed_s == pytest.approx(1.0) and tick.reference_deg == pytest.approx(5.0)
    assert tick.lookahead.values_deg == pytest.approx((5.0, 5.1, 5.2, 5.3, 5.4))
    with pytest.raises(ProfileError, match='already running'):
        player.start(101.0)


def test_pause_holds_and_resume_continues_where_it_stopped():
    player = _player()
    player.start(0.0)
    assert player.pause(0.5) == 'paused at 0.50 s'
    held = player.tick(3.0)
    assert held.state == PlayerState.PAUSED and held.reference_deg == pytest.approx(2.5)
    assert held.lookahead.values_deg == pytest.approx((2.5,))  # nothing ahead while paused
    assert 'resumed' in player.start(10.0)
    assert player.tick(10.5).reference_deg == pytest.approx(5.0)
    with pytest.raises(ProfileError, match='nothing to pause'):
        ProfilePlayer().pause(0.0)


def test_the_end_sends_zero_once_and_a_new_start_begins_again():
    player = _player()
    player.start(0.0)
    done = player.tick(2.5)
    assert done.publish and done.state == PlayerState.DONE and done.reference_deg == 0.0
    assert not player.tick(2.52).publish
    player.start(3.0)
    assert player.tick(3.0).reference_deg == 0.0 and player.state == PlayerState.RUNNING


def test_stop_sends_zero_once_and_load_waits_for_it():
    player = _player()
    player.start(0.0)
    with pytest.raises(ProfileError, match='stop it before'):
        player.load(check_profile(Step(5.0, 1.0), 60.0))
    assert player.stop(1.0) == 'stopped at 1.00 s: reference 0 deg'
    tick = player.tick(1.02)
    assert tick.publish and tick.reference_deg == 0.0 and tick.state == PlayerState.STOPPED
    assert not player.tick(1.04).publish
    assert 'nothing to stop' in player.stop(2.0)
    player.load(check_profile(Step(5.0, 1.0), 60.0))
    assert player.state == PlayerState.IDLE


def test_a_disarm_pauses_a_running_profile():
    player = _player()
    assert player.disarmed(0.0) == ''
    player.start(0.0)
    assert 'the stimulator disarmed' in player.disarmed(1.0)
    assert player.state == PlayerState.PAUSED


def test_sections_and_repetitions_in_the_ticks():
    player = _player(Repeat(Step(20.0, 1.0), 3, rest_s=0.5))
    assert player.repetitions == 3
    player.start(0.0)
    ticks = [player.tick(t) for t in (0.2, 1.2, 1.7, 3.2)]
    assert [t.repetition for t in ticks] == [1, 0, 2, 3]
    assert [t.section for t in ticks] == [0, 1, 2, 4]
    assert ticks[0].lookahead.task_key == Step(20.0, 1.0).key()
    assert ticks[2].lookahead.index == 10 and ticks[2].lookahead.samples == 50


def test_clamped_values_are_what_is_played():
    player = _player(Step(80.0, 1.0), limit=50.0)
    player.start(0.0)
    assert player.tick(0.1).reference_deg == 50.0


def test_bad_preview_length_is_refused():
    with pytest.raises(ProfileError, match='preview_samples'):
        ProfilePlayer(0)
