# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""Waiting on an event in another process: poll a condition until it holds, or fail naming it."""

from collections.abc import Callable
import time

POLL_S = 0.02  # s between two looks at the condition


class NotReady(AssertionError):
    """
    The graph did not reach the state a check needs within its time.

    An AssertionError, so a test reports it as a failure naming what it waited
    for; a benchmark counts it as a set-up retry, not as a safety result.
    """


def wait_until(condition: Callable[[], bool], timeout: float, what: str) -> None:
    """
    Poll ``condition`` every 20 ms until it holds.

    :raises NotReady: naming ``what`` after ``timeout`` s.
    """
    deadline = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > deadline:
            raise NotReady(f'timed out after {timeout:g} s waiting for {what}')
        time.sleep(POLL_S)
