# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The science-mode-4 package against the byte examples of Hasomed's C library.

The P24 backend sends through science-mode-4 and the emulator is written from the
P24 Instructions for Use; both are checked against the frames Hasomed's ScienceMode4
C library builds (test/data/sciencemode4_examples.txt, printed by
test/data/sciencemode4_examples.c: ``smpt_build_cmd``, ``smpt_build_ml_init``,
``smpt_build_ml_update``, ``smpt_build_ml_get_current_data`` for the commands;
``smpt_build_ml_get_current_data_ack``, ``smpt_build_get_stim_status_ack`` and
``smpt_build_ack`` for the responses). So the emulator is not tested only against
one library's reading of the protocol.
"""

import logging
from pathlib import Path

import pytest

sm = pytest.importorskip('science_mode_4', reason='science-mode-4 (Python >= 3.11) is optional')
logging.getLogger('science_mode_4').setLevel(logging.ERROR)

from science_mode_4.general.general_device_id import PacketGeneralGetDeviceId  # noqa: E402
from science_mode_4.general.general_stim_status import PacketGeneralGetStimStatus  # noqa: E402
from science_mode_4.general.general_version import PacketGeneralGetExtendedVersion  # noqa: E402
from science_mode_4.mid_level import (MidLevelChannelConfiguration,  # noqa: E402
                                      PacketMidLevelGetCurrentData, PacketMidLevelInit,
                                      PacketMidLevelStop, PacketMidLevelUpdate)
from science_mode_4.protocol.channel_point import ChannelPoint  # noqa: E402
from science_mode_4.protocol.packet_factory import PacketFactory  # noqa: E402
from science_mode_4.protocol.protocol import Protocol  # noqa: E402
from science_mode_4.protocol.types import ResultAndError, StimStatus  # noqa: E402

EXAMPLES_FILE = Path(__file__).parents[1] / 'data' / 'sciencemode4_examples.txt'
WIRE = {label: bytes.fromhex(wire) for label, wire in (
    line.split(': ', 1) for line in EXAMPLES_FILE.read_text(encoding='ascii').splitlines())}


def _update(channel: int, period_ms: int, width_us: int, current_ma: float, ramp: int = 0):
    packet = PacketMidLevelUpdate()
    config = MidLevelChannelConfiguration(True, ramp, period_ms, [
        ChannelPoint(width_us, current_ma), ChannelPoint(width_us, -current_ma)])
    packet.channel_configuration = [None] * (channel - 1) + [config]
    return packet


def _init(stop_all: bool):
    packet = PacketMidLevelInit()
    packet.do_stop_on_all_errors = stop_all
    return packet


COMMANDS = {
    'get_stim_status pn1': (PacketGeneralGetStimStatus, 1),
    'get_device_id pn2': (PacketGeneralGetDeviceId, 2),
    'get_extended_version pn3': (PacketGeneralGetExtendedVersion, 3),
    'ml_stop pn5': (PacketMidLevelStop, 5),
    'ml_stop pn60': (PacketMidLevelStop, 60),
    'ml_init stop_all pn4': (lambda: _init(True), 4),
    'ml_init continue pn0': (lambda: _init(False), 0),
    'ml_update ch1 20ms 250us +-25mA pn6': (lambda: _update(1, 20, 250, 25.0), 6),
    'ml_update ch1 20ms 250us +-0mA pn7': (lambda: _update(1, 20, 250, 0.0), 7),
    'ml_update ch3 25ms 100us +-12.5mA ramp3 pn60': (lambda: _update(3, 25, 100, 12.5, 3), 60),
    'ml_update ch8 20ms 350us +-25mA pn9': (lambda: _update(8, 20, 350, 25.0), 9),
    'ml_get_current_data channels pn8': (PacketMidLevelGetCurrentData, 8),
}


@pytest.mark.parametrize('label', sorted(COMMANDS))
def test_science_mode_4_builds_the_c_library_bytes(label):
    make, number = COMMANDS[label]
    packet = make()
    packet.number = number
    assert Protocol.packet_to_bytes(packet) == WIRE[label]


def _read(label: str):
    wire = WIRE[label]
    assert Protocol.find_packet_in_buffer(wire) == (0, len(wire) - 1)
    command, number, payload = Protocol.extract_packet_data(wire)
    return PacketFactory().create_packet_with_data(command, number, payload)


def test_science_mode_4_reads_the_c_library_current_data_ack():
    ack = _read('ml_get_current_data_ack ch1 electrode ch4 timeout ch7 lowcurrent ch2 running '
                'pn9')
    assert ack.number == 9 and ack.result_error == ResultAndError.NO_ERROR
    assert ack.is_stimulation_active_per_channel == [False, True] + [False] * 6
    assert ack.channel_error == [
        ResultAndError.ELECTRODE_ERROR, ResultAndError.NO_ERROR, ResultAndError.NO_ERROR,
        ResultAndError.PULSE_TIMEOUT_ERROR, ResultAndError.NO_ERROR, ResultAndError.NO_ERROR,
        ResultAndError.PULSE_LOW_CURRENT_ERROR, ResultAndError.NO_ERROR]


def test_science_mode_4_reads_the_c_library_acks():
    status = _read('get_stim_status_ack ml_running hv150 pn12')
    assert status.successful and status.stim_status == StimStatus.MID_LEVEL_RUNNING
    assert status.high_voltage_on
    refused = _read('ml_update_ack not_initialized pn7')
    assert refused.number == 7 and refused.result_error == ResultAndError.NOT_INITIALIZED
    assert _read('general_error transfer pn0').result_error == ResultAndError.TRANSFER_ERROR
    assert _read('get_device_id_ack VIRTUALP24 pn2').device_id == 'VIRTUALP24'
    version = _read('get_extended_version_ack fw1.2.3 smpt4.0.0 hash1a2b3c4d git valid pn3')
    assert (version.firmware_version, version.science_mode_version) == ('1.2.3', '4.0.0')
