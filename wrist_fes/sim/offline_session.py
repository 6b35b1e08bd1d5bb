# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The identification session offline: the node's session object on a virtual rig, no ROS.

:func:`record_session` plays the ``identification`` node's part faster than real time:
it drives :class:`~wrist_fes.identification.session.RampSession` (the same object the
node runs) with the rig's clock, feeds it the angle of the paper's complementary filter
(calibrated at rest first, as ``angle_filter`` does) at 100 Hz, ticks it at 50 Hz,
carries out its actions against an ideal bridge (arm and disarm answered within one
sample, a command delivered from the next pulse while armed) and writes the session
bag with :class:`~wrist_fes.storage.bag_writer.BagWriter`, so the bag goes through
:func:`wrist_fes.identification.pipeline.fit_bags` like a recorded one. The true angle
is kept beside it for benchmarks, in memory and on ``sim/true_angle`` in the bag (a
topic no node publishes; ``fit_bags(..., angle_topic='sim/true_angle')`` fits it).
Compared with the process graph this leaves out the transport: the command reaches
the next pulse at once (the graph adds 0-20 ms until that pulse plus a few ms of
messaging), and the angle is on time.
"""

from collections.abc import Callable
from dataclasses import dataclass, field
import json
from pathlib import Path
from typing import Any

import numpy as np

from wrist_fes.errors import BagError, IdentificationError
from wrist_fes.estimation.complementary import FilterConfig, FilterState, update
from wrist_fes.estimation.rest import apply_calibration, BiasCalibrator
from wrist_fes.identification import session as ids
from wrist_fes.sim.rig import SAMPLE_PERIOD_US, VirtualRig
from wrist_fes.storage import bag_format, bag_messages
from wrist_fes.storage.bag_writer import BagWriter

EPOCH_S = 1.7e9  # bag times: this many s since the epoch + the rig clock
TRUE_ANGLE_TOPIC = 'sim/true_angle'  # the rig's true angle (deg), for benchmarks only
TOPICS = (('stim/pulse_width', bag_format.FLOAT64),
          ('stim/applied_pulse_width', bag_format.FLOAT64),
          ('wrist/angle', bag_format.FLOAT64), (TRUE_ANGLE_TOPIC, bag_format.FLOAT64))
CALIBRATION_S = 2.0
MAX_CALIBRATION_S = 30.0


@dataclass
class OfflineRecording:
    """
    What an offline session produced.

    ``outcome``: the session's end; ``t_s`` / ``true_angle_deg``: the rig clock (s) and
    the true angle (deg) at every 10 ms sample; ``logs``: the session's log lines.
    """

    bag: Path
    outcome: ids.Outcome | None
    levels: Any
    t_s: np.ndarray = field(repr=False)
    true_angle_deg: np.ndarray = field(repr=False)
    logs: list[str] = field(default_factory=list, repr=False)


class _OfflineNode:
    """The node's part on a rig: see the module docstring."""

    def __init__(self, rig: VirtualRig, config: ids.SessionConfig, bag: Path,
                 filtered: bool) -> None:
        self.rig = rig
        self.bag = bag
        self.filtered = filtered
        self.filter_config = FilterConfig()
        self.state = FilterState()
        self.rest_deg = 0.0
        if filtered:
            self._calibrate()
        self.rest_deg = rig.true_angle_deg
        self.session = ids.RampSession(config, rig.t_s)
        self.writer: BagWriter | None = None
        self.armed = False
        self.command = 0.0
        self.answers: list[ids.Arm] = []
        self.outcome: ids.Outcome | None = None
        self.logs: list[str] = []
        self.t: list[float] = []
        self.truth: list[float] = []

    def _calibrate(self) -> None:
        calibrator = BiasCalibrator(self.filter_config, CALIBRATION_S)
        result = None
        for _ in range(int(MAX_CALIBRATION_S / CALIBRATION_S)):
            for reading in self.rig.rest(CALIBRATION_S):
                calibrator.add(reading)
                self.state, _ = update(self.filter_config, self.state, reading)
            result = calibrator.evaluate()
            if result.ok:
                self.state = apply_calibration(self.state, result)
                return
        raise IdentificationError(f'rest calibration refused for {MAX_CALIBRATION_S:g} s: '
                                  f'{result.reason if result else "no result"}')

    def _t_ns(self) -> int:
        return int(round((EPOCH_S + self.rig.t_s) * 1e9))

    def _write(self, topic: str, value: float) -> None:
        if self.writer is not None and self.writer.part_open:
            self.writer.write(topic, self._t_ns(), bag_messages.float64(value))

    def sample(self, delivered_us: float) -> None:
        """Run 10 ms of the rig, read the IMU, filter, feed the session and the bag."""
        self.rig.advance_us(SAMPLE_PERIOD_US, delivered_us)
        now = self.rig.t_s
        if self.filtered:
            self.state, out = update(self.filter_config, self.state, self.rig.sample())
            angle = out.angle_deg if out.valid else float('nan')
        else:
            angle = self.rig.true_angle_deg - self.rest_deg
        self.t.append(now)
        self.truth.append(self.rig.true_angle_deg)
        self._write('stim/applied_pulse_width', delivered_us)
        self._write('wrist/angle', angle)
        self._write(TRUE_ANGLE_TOPIC, self.rig.true_angle_deg)
        self.session.on_angle(now, angle)
        answers, self.answers = self.answers, []
        for arm in answers:
            self.armed = arm.on
            self.command = 0.0
            self.apply(self.session.on_arm_answer(now, arm.request, True, 'ok'))
        self.session.on_armed(now, self.armed)

    def period(self) -> None:
        """Run one 20 ms stimulation period, then tick the session."""
        delivered = self.command if self.armed else 0.0
        self.sample(delivered)
        self.sample(delivered)
        self.apply(self.session.tick(self.rig.t_s, ids.Bridge(True, True)))

    # --- actions ------------------------------------------------------------------------
    def apply(self, actions: list) -> None:
        for action in actions:
            handler: Callable[[Any], None] = getattr(self, '_' + type(action).__name__.lower())
            handler(action)

    def _send(self, a: ids.Send) -> None:
        self.command = a.pw_us if self.armed else 0.0
        self._write('stim/pulse_width', a.pw_us)

    def _arm(self, a: ids.Arm) -> None:
        self.answers.append(a)

    def _disarmnow(self, a: ids.DisarmNow) -> None:
        self.armed, self.command = False, 0.0

    def _stop(self, a: ids.Stop) -> None:
        self.armed, self.command = False, 0.0

    def _openbag(self, a: ids.OpenBag) -> None:
        try:
            self.writer = BagWriter(self.bag, custom_data={'wrist_fes.session': json.dumps(
                {'offline': True, 'subject': self.rig.profile.code})})
            for topic, msgtype in TOPICS:
                self.writer.add_topic(topic, msgtype)
        except BagError as err:
            self.apply(self.session.bag_opened(self.rig.t_s, str(err)))
            return
        self.apply(self.session.bag_opened(self.rig.t_s))

    def _openpart(self, a: ids.OpenPart) -> None:
        assert self.writer is not None
        self.writer.open_part()
        self.apply(self.session.part_opened(self.rig.t_s))

    def _closepart(self, a: ids.ClosePart) -> None:
        assert self.writer is not None
        part = self.writer.close_part(a.label, excluded=a.excluded, reason=a.reason)
        assert part is not None  # the session closes only a part it opened
        self.apply(self.session.part_closed(self.rig.t_s, part.file, part.message_count))

    def _closebag(self, a: ids.CloseBag) -> None:
        if self.writer is not None:
            self.writer.close()

    def _release(self, a: ids.Release) -> None:
        self.command = 0.0

    def _fit(self, a: ids.Fit) -> None:
        self.apply(self.session.fit_done(self.rig.t_s, True))  # the caller fits the bag

    def _finish(self, a: ids.Finish) -> None:
        self.outcome = a.code

    def _log(self, a: ids.Log) -> None:
        self.logs.append(f'[{a.level}] {a.text}')


def record_session(subject: str, seed: int, config: ids.SessionConfig, bag: Path, *,
                   filtered: bool = True, max_s: float = 7200.0) -> OfflineRecording:
    """
    Run one identification session on virtual subject ``subject``; write its bag.

    :param subject: virtual subject name (S1, S2, F01 ...).
    :param seed: seed of the person and the sensor.
    :param config: the session (its ``fit`` is ignored: fit the bag afterwards).
    :param bag: the bag folder to create (must not exist).
    :param filtered: the angle of the complementary filter (True, as the graph) or the
        true angle above rest (False).
    :param max_s: stop after this much simulated time (s).
    :raises IdentificationError: if the rest calibration never accepts.
    """
    rig = VirtualRig(subject, seed)
    node = _OfflineNode(rig, config, Path(bag), filtered)
    end = rig.t_s + max_s
    while node.outcome is None and rig.t_s < end:
        node.period()
    if node.outcome is None:
        node.apply(node.session.shutdown('offline run ended'))
    return OfflineRecording(bag=Path(bag), outcome=node.outcome, levels=node.session.levels,
                            t_s=np.asarray(node.t), true_angle_deg=np.asarray(node.truth),
                            logs=node.logs)
