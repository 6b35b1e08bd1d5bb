# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The control loop with a session controller, on a fake clock: preview, fatigue trip, re-arm."""

import math

from wrist_fes.control.fatigue import FatigueSettings
from wrist_fes.control.guard import Cause, Guard
from wrist_fes.control.loop import ControlLoop, Level, SESSION_FIELDS
from wrist_fes.control.pid import PidGains
from wrist_fes.control.session import Preview, SessionController, SessionSettings
from wrist_fes.control.wiener_pid import WienerPid, WienerPidConfig
from wrist_fes.model.wiener import WienerModel

MODEL = WienerModel.paper('S1')
DT = 0.02


def _loop(**settings) -> ControlLoop:
    config = WienerPidConfig(gains=PidGains(2.0, 8.0), pw_max_us=300.0, angle_max_deg=60.0,
                             feedforward=False, mode='plain')
    pid = WienerPid(config, MODEL)
    session = SessionController(pid, MODEL, SessionSettings(**settings))
    return ControlLoop(pid, Guard(0.1, 60.0), None, session=session)


def test_a_fresh_preview_drives_the_feedforward_and_the_fatigue_topic_values():
    loop = _loop()
    loop.on_armed(True)
    loop.on_reference(30.0)
    loop.on_preview(Preview((30.0,) * 26, received_s=0.0))
    command = loop.on_angle(0.0, 10.0)
    values = dict(zip(SESSION_FIELDS, command.session))
    assert len(command.session) == len(SESSION_FIELDS)
    assert values['preview_used'] == 1.0 and values['capacity'] == 1.0
    assert command.state[8] > 100.0  # feedforward_us: the static inverse of 30 deg
    later = loop.on_angle(0.5, 10.0)  # the preview is 0.5 s old: not used
    assert dict(zip(SESSION_FIELDS, later.session))['preview_used'] == 0.0
    assert loop.diagnostics(0.5).values['fatigue_state'] == 'ok'


def test_a_ramp_down_trips_the_guard_disarms_and_a_new_arm_restarts():
    loop = _loop(fatigue=FatigueSettings(saturation_s=0.5, rampdown_after_s=0.5,
                                         rampdown_s=0.2))
    loop.on_armed(True)
    t, commands = 0.0, []
    while t < 6.0:
        loop.on_reference(60.0)  # out of the model's reach at 300 us
        command = loop.on_angle(t, 20.0)  # the wrist stays at 20 deg
        if command is not None:
            commands.append(command)
        t = round(t + DT, 6)
    tripped = [c for c in commands if c.cause is Cause.FATIGUE]
    assert tripped, 'the ramp-down never tripped the guard'
    first = tripped[0]
    assert first.pulse_width_us == 0.0 and first.disarm
    assert any(n.level is Level.ERROR and 'unreachable' in n.text for c in commands
               for n in c.notes)
    before = commands[commands.index(first) - 5:commands.index(first)]
    assert all(c.pulse_width_us < 300.0 for c in before)  # ramping down, not at pw_max
    after = commands[commands.index(first):]
    assert all(c.pulse_width_us == 0.0 for c in after)  # stays off while still armed
    loop.on_armed(False)
    loop.on_armed(True)
    loop.on_reference(20.0)
    resumed = loop.on_angle(t + 1.0, 10.0)
    assert resumed.pulse_width_us > 0.0 and resumed.cause is None
    assert math.isfinite(dict(zip(SESSION_FIELDS, resumed.session))['capacity'])
