# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The controller's guard: causes as an enum, latching, resuming only on a new reference."""

import pytest

from wrist_fes.control.guard import Cause, Guard
from wrist_fes.errors import ConfigError


class TestGuard:
    """The guard: causes, latching, and resuming only on a new reference."""

    def _armed_running(self):
        guard = Guard(feedback_timeout_s=0.1, angle_max_deg=70.0)
        guard.reference_received()
        assert guard.check(1.0, 20.0, 1.0, armed=True).active
        return guard

    def test_starts_inactive_without_reference(self):
        guard = Guard(0.1, 70.0)
        status = guard.check(0.0, 10.0, 0.0, armed=True)
        assert not status.active and status.reason == 'no reference yet'

    def test_no_angle_yet_stops(self):
        guard = Guard(0.1, 70.0)
        guard.reference_received()
        assert guard.check(0.0, None, None, True).reason == 'no angle received yet'

    def test_stale_feedback_stops_and_names_the_age(self):
        guard = self._armed_running()
        status = guard.check(1.25, 20.0, 1.1, armed=True)
        assert not status.active
        assert 'stale' in status.reason and '0.150 s' in status.reason

    def test_over_angle_stops_and_names_the_limit(self):
        guard = self._armed_running()
        status = guard.check(1.02, 71.0, 1.02, armed=True)
        assert not status.active and 'safety.angle_max_deg=70' in status.reason

    def test_disarmed_stops(self):
        guard = self._armed_running()
        assert guard.check(1.02, 20.0, 1.02, armed=False).reason == 'stimulator not armed'

    def test_resumes_only_on_a_new_reference_after_the_cause_clears(self):
        guard = self._armed_running()
        assert not guard.check(1.25, 20.0, 1.1, True).active  # stale
        guard.reference_received()  # arrives while still stale: does not count
        assert not guard.check(1.26, 20.0, 1.1, True).active
        fresh = guard.check(1.30, 20.0, 1.30, True)  # the cause cleared
        assert not fresh.active and fresh.cause is None
        assert fresh.latched is Cause.STALE
        assert fresh.reason.startswith('waiting for a new reference after: feedback stale')
        guard.reference_received()
        assert guard.check(1.32, 20.0, 1.32, True).active

    def test_rearm_needs_a_reference_after_arming(self):
        guard = self._armed_running()
        assert not guard.check(1.02, 20.0, 1.02, armed=False).active
        assert not guard.check(1.04, 20.0, 1.04, armed=True).active  # arming alone: no
        guard.reference_received()
        assert guard.check(1.06, 20.0, 1.06, armed=True).active

    def test_reference_sent_while_disarmed_counts_once_armed(self):
        # the operator arms by service, then publishes; stim/armed may arrive later
        guard = self._armed_running()
        assert not guard.check(1.02, 20.0, 1.02, armed=False).active
        guard.reference_received()
        assert not guard.check(1.04, 20.0, 1.04, armed=False).active
        assert guard.check(1.06, 20.0, 1.06, armed=True).active

    def test_reference_before_the_first_angle_counts(self):
        guard = Guard(0.1, 70.0)
        assert guard.check(0.0, None, None, True).reason == 'no angle received yet'
        guard.reference_received()
        assert not guard.check(0.01, None, None, True).active
        assert guard.check(0.02, 10.0, 0.02, True).active

    def test_over_angle_needs_a_reference_after_it_cleared(self):
        guard = self._armed_running()
        assert not guard.check(1.02, 75.0, 1.02, True).active
        guard.reference_received()
        assert not guard.check(1.04, 72.0, 1.04, True).active
        assert not guard.check(1.06, 60.0, 1.06, True).active
        guard.reference_received()
        assert guard.check(1.08, 60.0, 1.08, True).active

    def test_rejects_bad_settings(self):
        with pytest.raises(ConfigError, match='feedback_timeout_s'):
            Guard(0.0, 70.0)

    def test_causes_are_kinds_and_the_sentence_carries_the_numbers(self):
        guard = self._armed_running()
        first = guard.check(1.25, 20.0, 1.1, True)
        second = guard.check(1.40, 20.0, 1.1, True)
        assert first.cause is second.cause is Cause.STALE
        assert first.kind == second.kind and first.reason != second.reason
        assert Cause.STALE.fault and Cause.NOT_ARMED.waiting

    def test_a_trip_is_a_fault_that_needs_a_later_reference(self):
        guard = self._armed_running()
        guard.trip(Cause.OSCILLATION, '5 sign changes')
        status = guard.check(1.02, 20.0, 1.02, True)
        assert not status.active and status.cause is Cause.OSCILLATION
        assert status.reason == 'oscillation guard: 5 sign changes'
        after = guard.check(1.04, 20.0, 1.04, True)
        assert not after.active and after.latched is Cause.OSCILLATION
        guard.reference_received()
        assert guard.check(1.06, 20.0, 1.06, True).active

    def test_a_trip_wins_over_a_waiting_cause(self):
        guard = self._armed_running()
        guard.trip(Cause.OSCILLATION, 'x')
        assert guard.check(1.02, 20.0, 1.02, armed=False).cause is Cause.OSCILLATION

    def test_only_faults_can_be_tripped(self):
        with pytest.raises(ConfigError, match='NOT_ARMED'):
            Guard(0.1, 70.0).trip(Cause.NOT_ARMED)
