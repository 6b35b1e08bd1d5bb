# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The one process life cycle of every node: init, spin, signals, safe exit, exit code.

:func:`run_node` is each node's ``main``. It takes over SIGINT and SIGTERM itself
(rclpy's own handler would shut the context down at once, so the node's last
messages, above all the 0 us command, would go out on an invalid context: "publisher's
context is invalid"). A signal ends the spin within one spin slice (0.1 s, plus the
callback running at that moment); the node's ``safe_exit`` then runs with the context
still valid (it commands 0 us before anything else, then closes links and files), and
a second signal cannot interrupt it. Only
then is the node destroyed and rclpy shut down.

Exit codes, the same for every node (:class:`ExitCode`):

====  ==============  ===============================================================
code  name            meaning
====  ==============  ===============================================================
0     DONE            finished, or stopped by SIGINT/SIGTERM
1     ABORTED         a session stopped before its end (lost feedback, disarm, signal)
2     BAD_PARAMETER   a parameter or output folder was refused at start; nothing ran,
                      no stimulation was sent
3     FIT_FAILED      the session ran but the model fit failed (the bag is kept)
====  ==============  ===============================================================
"""

from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
import signal
from typing import Any, Generic, TypeVar

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions

from wrist_fes.errors import BagError, ConfigError
from wrist_fes.gc_pauses import describe, freeze_startup, PauseWatch
from wrist_fes.nodes.params import declare, ParamSpec
from wrist_fes.nodes.spinning import spin_until_shutdown
from wrist_fes.scheduling import PRIORITY_RANGE, request_realtime

N = TypeVar('N', bound=Node)
STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)
START_ERRORS = (ConfigError, BagError, ParameterException)
SAFETY_PATH_PRIORITY = 10  # SCHED_FIFO priority of the bridge, filter and controller
GC_REPORT_PERIOD_S = 5.0  # long garbage collections are logged at most this often


def realtime_spec(default: int) -> ParamSpec:
    """Return the ``realtime_priority`` parameter spec with the node's default."""
    low, high = PRIORITY_RANGE
    return ParamSpec('realtime_priority', 'int', low, high, '-',
                     'SCHED_FIFO priority of every thread of this node (0: normal '
                     'scheduling); a system that refuses it gets nice -10 or normal, logged',
                     default=default)


class ExitCode(IntEnum):
    """The exit codes of every node (see the module's table)."""

    DONE = 0
    ABORTED = 1
    BAD_PARAMETER = 2
    FIT_FAILED = 3


@dataclass
class _Run(Generic[N]):
    """What the signal handler needs to know about the run."""

    node: N | None = None
    stop: bool = False


def run_node(factory: Callable[[], N], name: str, args: list[str] | None = None, *,
             safe_exit: Callable[[N], None] | None = None,
             on_signal: Callable[[N, str], bool] | None = None,
             finished: Callable[[N], int | None] | None = None,
             realtime_priority: int = 0) -> int:
    """
    Run one node process from start to exit; return its :class:`ExitCode`.

    :param factory: builds the node (declares parameters; a ConfigError, BagError or
        rclpy ParameterException here is a refused start: logged, code 2).
    :param name: logger name for errors raised before the node exists.
    :param safe_exit: called once on the way out, before the node is destroyed: command
        0 us first, then close links and files.
    :param on_signal: called with (node, 'SIGINT'|'SIGTERM'); return True if the node
        handles the signal itself and keeps spinning (e.g. aborts a session first);
        a signal it does not handle, or any later one, stops the spin.
    :param finished: the node's exit code once it is done (the spin ends), else None.
    :param realtime_priority: default of the node's ``realtime_priority`` parameter
        (declared here for every node; :mod:`wrist_fes.scheduling` applies it to
        every thread once the node exists, and the outcome is logged).
    """
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    run: _Run[N] = _Run()

    def handle(signum: int, _frame: Any) -> None:
        node = run.node
        if (node is not None and on_signal is not None and not run.stop
                and on_signal(node, signal.Signals(signum).name)):
            return
        # Only mark the stop: the spin loop sees it within one slice (0.1 s). Raising
        # KeyboardInterrupt here instead would unwind through the executor mid-dispatch,
        # and rclpy's EventsExecutor then aborts the process when it is destroyed
        # ("Destroying callback manager with callbacks remaining"): seen under load.
        run.stop = True

    previous = {s: signal.signal(s, handle) for s in STOP_SIGNALS}
    code = int(ExitCode.DONE)
    try:
        try:
            run.node = factory()
        except START_ERRORS as err:
            rclpy.logging.get_logger(name).error(
                f'bad parameter: {err}; not started, no stimulation sent')
            return int(ExitCode.BAD_PARAMETER)
        node = run.node
        try:
            _schedule(node, realtime_priority)
        except START_ERRORS as err:
            node.get_logger().error(f'bad parameter: {err}; not started, no stimulation sent')
            return int(ExitCode.BAD_PARAMETER)
        watch = _watch_collections(node)
        try:
            if not run.stop:
                spin_until_shutdown(node, stop=lambda: run.stop or (
                    finished is not None and finished(node) is not None))
        finally:
            watch.remove()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if run.node is not None:
            if safe_exit is not None:
                safe_exit(run.node)
            if finished is not None:
                code = int(finished(run.node) or ExitCode.DONE)
            run.node.destroy_node()
        rclpy.try_shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return code


def _watch_collections(node: Node) -> PauseWatch:
    """
    Freeze what the node built at start, then log long garbage collections.

    A collection over everything rclpy and the node built at start would stop the
    process for tens of ms (wrist_fes.gc_pauses); frozen, only later objects are
    walked. A collection of 20 ms or more is logged (a warning, every 5 s at most)
    with its duration, so a guard trip it caused can be told from one the host caused.
    """
    freeze_startup()
    watch = PauseWatch().install()

    def report() -> None:
        text = describe(watch.take(), watch.threshold_s)
        if text:
            node.get_logger().warning(text)
    node.create_timer(GC_REPORT_PERIOD_S, report)
    return watch


def _schedule(node: Node, default: int) -> None:
    """Declare ``realtime_priority`` and apply it to every thread of this process; log it."""
    priority = declare(node, [realtime_spec(default)]).integer('realtime_priority')
    outcome = request_realtime(priority)
    if outcome.realtime or priority == 0:
        node.get_logger().info(str(outcome))
    else:
        node.get_logger().warning(f'{outcome}: control periods may be late on a busy host '
                                  '(docs/safety.md, real-time scheduling)')
