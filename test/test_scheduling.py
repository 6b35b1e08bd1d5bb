# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Tests of wrist_fes.scheduling: the FIFO request, its fallbacks, and a real child process."""

import subprocess
import sys

import pytest

from wrist_fes.errors import ConfigError
from wrist_fes.scheduling import FALLBACK_NICE, request_normal, request_realtime


def _refuse(*_args) -> None:
    raise PermissionError(1, 'Operation not permitted')


def test_fifo_is_applied_to_every_thread():
    calls = []
    outcome = request_realtime(12, threads=lambda: [11, 12, 13],
                               set_fifo=lambda tid, prio: calls.append((tid, prio)),
                               set_nice=_refuse)
    assert calls == [(11, 12), (12, 12), (13, 12)]
    assert outcome.realtime and outcome.value == 12 and outcome.threads == 3
    assert 'SCHED_FIFO priority 12' in str(outcome)


def test_refused_fifo_falls_back_to_nice_and_says_why():
    nice = []
    outcome = request_realtime(10, threads=lambda: [5], set_fifo=_refuse,
                               set_nice=lambda tid, value: nice.append((tid, value)))
    assert nice == [(5, FALLBACK_NICE)]
    assert outcome.policy == 'nice' and not outcome.realtime
    assert 'Operation not permitted' in str(outcome) and 'refused' in str(outcome)


def test_refused_nice_too_stays_normal_and_names_both_refusals():
    outcome = request_realtime(10, threads=lambda: [5], set_fifo=_refuse, set_nice=_refuse)
    assert outcome.policy == 'normal' and outcome.threads == 0
    assert 'SCHED_FIFO 10' in outcome.reason and f'nice {FALLBACK_NICE}' in outcome.reason


def _gone(tid, *_args) -> None:
    if tid == 12:
        raise ProcessLookupError(3, 'No such process')


def test_a_thread_that_ended_meanwhile_is_skipped_not_a_refusal():
    # The link's configure thread ends while the node starts: ESRCH for that thread
    # only. Seen in CI: the bridge fell back to normal scheduling for all threads.
    outcome = request_realtime(10, threads=lambda: [11, 12, 13], set_fifo=_gone,
                               set_nice=_refuse)
    assert outcome.realtime and outcome.threads == 2
    back = request_normal(threads=lambda: [11, 12, 13], set_other=_gone)
    assert back.threads == 2 and 'refused' not in back.reason


def test_priority_zero_changes_nothing():
    outcome = request_realtime(0, threads=lambda: pytest.fail('no thread listed'),
                               set_fifo=_refuse, set_nice=_refuse)
    assert outcome.policy == 'normal' and 'is 0' in outcome.reason


@pytest.mark.parametrize('bad', [-1, 50, 99, 2.5, True, '10'])
def test_out_of_range_priority_is_a_config_error_naming_it(bad):
    with pytest.raises(ConfigError, match='out of range'):
        request_realtime(bad)


def test_a_real_process_gets_what_the_outcome_says():
    code = ('import os, threading\n'
            'from wrist_fes.scheduling import request_realtime\n'
            'out = request_realtime(7)\n'
            'seen = []\n'
            't = threading.Thread(target=lambda: seen.append(os.sched_getscheduler(0)))\n'
            't.start(); t.join()\n'
            'print(out.policy, os.sched_getscheduler(0) == os.SCHED_FIFO, '
            'seen[0] == os.SCHED_FIFO)\n')
    result = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    policy, main_fifo, child_fifo = result.stdout.split()[-3:]
    expected = str(policy == 'SCHED_FIFO')
    assert (main_fifo, child_fifo) == (expected, expected)


def test_request_normal_puts_every_thread_back_and_reports_a_refusal():
    seen = []
    outcome = request_normal(threads=lambda: [11, 12], set_other=seen.append)
    assert seen == [11, 12] and outcome.policy == 'normal' and outcome.threads == 2

    def refuse(tid):
        raise PermissionError(1, 'Operation not permitted')
    refused = request_normal(threads=lambda: [11], set_other=refuse)
    assert refused.threads == 0 and 'back to normal refused: Operation not permitted' in \
        refused.reason
