# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Real-time scheduling of a process's threads (Linux), with a fallback that says so.

A node on the safety path (bridge, angle filter, controller) must answer within one
20 ms period although other programs use the CPU. Under the default time-sharing
policy a CPU-bound program at the same priority can delay it by tens of ms
(docs/safety.md, the load benchmark), which trips the 100 ms watchdog and guards.
:func:`request_realtime` puts every thread of this process under ``SCHED_FIFO`` at a
modest priority (RT throttling keeps 5 % of each core for the rest of the system);
where the system refuses it (no root, no ``CAP_SYS_NICE``, no ``rtprio`` limit in
``/etc/security/limits.conf``) it tries a negative nice value, and otherwise stays
at normal priority. The outcome always names what was applied and why.
The OS calls are injected, so the policy is tested without privileges.
"""

from collections.abc import Callable, Iterable
from dataclasses import dataclass
import os
from pathlib import Path

from wrist_fes.errors import ConfigError

PRIORITY_RANGE = (0, 49)  # SCHED_FIFO priorities used here (0: do not ask); kernel IRQs ~50
FALLBACK_NICE = -10


@dataclass(frozen=True)
class SchedulingOutcome:
    """What :func:`request_realtime` applied: policy name, priority or nice, and why."""

    policy: str  # 'SCHED_FIFO', 'nice' or 'normal'
    value: int  # FIFO priority, nice value, or 0
    threads: int  # threads changed
    reason: str

    @property
    def realtime(self) -> bool:
        """Return True if the threads run under SCHED_FIFO."""
        return self.policy == 'SCHED_FIFO'

    def __str__(self) -> str:
        """Return a one-line description for the log."""
        if self.policy == 'SCHED_FIFO':
            return f'real-time scheduling: SCHED_FIFO priority {self.value} on {self.threads} ' \
                   'thread(s)'
        if self.policy == 'nice':
            return f'real-time scheduling refused ({self.reason}); running at nice ' \
                   f'{self.value} instead'
        return f'normal scheduling ({self.reason})'


def thread_ids() -> list[int]:
    """Return the ids of every thread of this process (Linux ``/proc/self/task``)."""
    try:
        return sorted(int(p.name) for p in Path('/proc/self/task').iterdir())
    except OSError:
        return [0]


def _set_fifo(tid: int, priority: int) -> None:
    os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(priority))


def _set_nice(tid: int, nice: int) -> None:
    os.setpriority(os.PRIO_PROCESS, tid, nice)


def _apply(tids: Iterable[int], change: Callable[[int], None]) -> int:
    """
    Apply ``change`` to every thread id; skip a thread that ended meanwhile; return the count.

    A short-lived thread (the link's configure thread, an executor worker) can end
    between the listing of ``/proc/self/task`` and the call: that is ``ESRCH``
    (ProcessLookupError), not a refusal, and must not cost the other threads their
    policy. A refusal (PermissionError, other OSError) propagates.
    """
    changed = 0
    for tid in tids:
        try:
            change(tid)
        except ProcessLookupError:
            continue
        changed += 1
    return changed


def request_realtime(priority: int, *, threads: Callable[[], Iterable[int]] = thread_ids,
                     set_fifo: Callable[[int, int], None] = _set_fifo,
                     set_nice: Callable[[int, int], None] = _set_nice) -> SchedulingOutcome:
    """
    Put every thread of this process under SCHED_FIFO at ``priority`` (0: leave as is).

    Threads created later inherit the policy of their creator. On refusal, try
    nice ``FALLBACK_NICE``; on refusal of that too, stay normal. Never raises for a
    refusal; the outcome says what happened.

    :raises ConfigError: if ``priority`` is outside 0-49.
    """
    low, high = PRIORITY_RANGE
    if isinstance(priority, bool) or not isinstance(priority, int) or \
            not low <= priority <= high:
        raise ConfigError(f'realtime priority {priority!r} is out of range: allowed integers '
                          f'{low} (off) to {high}')
    if priority == 0:
        return SchedulingOutcome('normal', 0, 0, 'realtime_priority is 0')
    tids = list(threads())
    try:
        changed = _apply(tids, lambda tid: set_fifo(tid, priority))
        return SchedulingOutcome('SCHED_FIFO', priority, changed, 'granted')
    except (PermissionError, OSError) as err:
        refused = f'SCHED_FIFO {priority}: {err.strerror or err}'
    try:
        changed = _apply(tids, lambda tid: set_nice(tid, FALLBACK_NICE))
        return SchedulingOutcome('nice', FALLBACK_NICE, changed, refused)
    except (PermissionError, OSError) as err:
        return SchedulingOutcome('normal', 0, 0, f'{refused}; nice {FALLBACK_NICE}: '
                                                 f'{err.strerror or err}')


def _set_other(tid: int) -> None:
    os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
    os.setpriority(os.PRIO_PROCESS, tid, 0)


def request_normal(*, threads: Callable[[], Iterable[int]] = thread_ids,
                   set_other: Callable[[int], None] = _set_other) -> SchedulingOutcome:
    """
    Put every thread of this process back under normal scheduling (SCHED_OTHER, nice 0).

    For long CPU-bound work in a node that no longer commands the stimulator (the
    identification node's fit, after it has given up ``stim/pulse_width``): under
    SCHED_FIFO that work would hold a core for seconds. Never raises for a refusal.
    """
    try:
        changed = _apply(list(threads()), set_other)
    except (PermissionError, OSError) as err:
        return SchedulingOutcome('normal', 0, 0, f'back to normal refused: {err.strerror or err}')
    return SchedulingOutcome('normal', 0, changed, 'back to normal scheduling')
