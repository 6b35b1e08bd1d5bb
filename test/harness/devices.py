# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The devices a graph can run against: how to start each (virtual) and the bridge for it.

A :class:`Device` names the extra arguments of ``wrist-fes virtual-device`` and of
``stim_bridge`` for one kind of stimulator (``{link}`` in an argument is replaced by
the rig's link path), the line each prints once it is ready, the event-log names of
its pulse-width commands, and optionally a function that rewrites each of its
event-log entries in protocol v1's words (ARM, SET_PULSE_WIDTH, ...), so that the
checks written for protocol v1 read another device's log unchanged. Adding a
backend to the fault table and the process tests is one more entry in
:data:`DEVICES`.
"""

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class Device:
    """One kind of stimulator as the harness starts it."""

    name: str
    device_args: tuple[str, ...] = ()
    bridge_args: tuple[str, ...] = ()
    device_ready: str = r'virtual device ready'
    bridge_ready: str = r'configure: ok'
    pw_commands: tuple[str, ...] = ('SET_PULSE_WIDTH',)
    normalise: Callable[[dict], dict] | None = None  # an event-log entry in v1's words

    def device_argv(self, link: Path, events: Path | None = None,
                    extra: tuple[str, ...] = ()) -> list[str]:
        """Return the virtual device's command line for ``link`` (and an event log ``events``)."""
        log = [] if events is None else ['--events', str(events)]
        return ['wrist-fes', 'virtual-device', '--link', str(link), *log,
                *self._fill(self.device_args, link), *extra]

    def bridge_ros_args(self, link: Path) -> list[str]:
        """Return stim_bridge's ROS arguments (after ``--ros-args``) for the port ``link``."""
        return ['-p', f'port:={link}', *self._fill(self.bridge_args, link)]

    @staticmethod
    def _fill(args: tuple[str, ...], link: Path) -> list[str]:
        return [arg.replace('{link}', str(link)) for arg in args]


RS2_AS_V1 = {'INIT_CHANNEL_LIST_MODE': ('ARM', 1), 'STOP_CHANNEL_LIST_MODE': ('ARM', 0)}


def rehastim2_as_v1(event: dict) -> dict:
    """
    Return a virtual RehaStim2's event-log entry in protocol v1's words.

    InitChannelListMode is the arm (ARM 1), StopChannelListMode the disarm (ARM 0),
    StartChannelListMode the pulse-width command (its value 0 when the wrist channel's
    current is 0 mA: no charge). Other entries are unchanged.
    """
    if event.get('kind') != 'command':
        return event
    msg = event.get('msg')
    if msg in RS2_AS_V1:
        name, value = RS2_AS_V1[msg]
        return {**event, 'msg': name, 'value': value}
    if msg == 'START_CHANNEL_LIST_MODE':
        return {**event, 'msg': 'SET_PULSE_WIDTH',
                'value': event.get('value') if event.get('current_ma') else 0}
    return event


P24_AS_V1 = {'ML_INIT': ('ARM', 1), 'ML_STOP': ('ARM', 0)}


def p24_as_v1(event: dict) -> dict:
    """
    Return a virtual P24's event-log entry in protocol v1's words.

    Ml_init is the arm (ARM 1), Ml_stop the disarm (ARM 0), Ml_update the pulse-width
    command (its value 0 when the wrist channel's current is 0 mA: no charge). Other
    entries are unchanged.
    """
    if event.get('kind') != 'command':
        return event
    msg = event.get('msg')
    if msg in P24_AS_V1:
        name, value = P24_AS_V1[msg]
        return {**event, 'msg': name, 'value': value}
    if msg == 'ML_UPDATE':
        return {**event, 'msg': 'SET_PULSE_WIDTH',
                'value': event.get('value') if event.get('current_ma') else 0}
    return event


PROTOCOL_V1 = Device('protocol_v1')
REHASTIM2 = Device('rehastim2', device_args=('--device', 'rehastim2'),
                   bridge_args=('-p', 'device:=rehastim2', '-p', 'imu_port:={link}_imu'),
                   bridge_ready=r'InitAck sent', normalise=rehastim2_as_v1)
P24 = Device('p24', device_args=('--device', 'p24'),
             bridge_args=('-p', 'device:=p24', '-p', 'imu_port:={link}_imu'),
             bridge_ready=r'P24 \S+ connected', normalise=p24_as_v1)
DEVICES = {device.name: device for device in (PROTOCOL_V1, REHASTIM2, P24)}


def device_named(device: Device | str) -> Device:
    """Return ``device``, or the entry of :data:`DEVICES` it names."""
    if isinstance(device, Device):
        return device
    if device not in DEVICES:
        raise KeyError(f'device {device!r} is not one of {sorted(DEVICES)}')
    return DEVICES[device]
