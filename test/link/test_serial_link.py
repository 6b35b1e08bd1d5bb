# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""The serial link over a real pseudo-terminal: decode, count, vanish, reconnect."""

import os
from pathlib import Path
import queue
import select
import tty

import pytest

from wrist_fes.link.serial_link import SerialLink
from wrist_fes.protocol import v1 as p


class Pty:
    """A pty whose slave is reachable through a stable symlink."""

    def __init__(self, link: Path) -> None:
        self.link = link
        self.master = self.slave = -1
        self.make()

    def make(self) -> None:
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        tmp = self.link.with_suffix('.new')
        if tmp.exists() or tmp.is_symlink():
            tmp.unlink()
        tmp.symlink_to(os.ttyname(self.slave))
        os.replace(tmp, self.link)

    def close(self) -> None:
        for fd in (self.master, self.slave):
            try:
                os.close(fd)
            except OSError:
                pass

    def read_frames(self, timeout: float = 2.0):
        decoder = p.StreamDecoder()
        out = []
        while True:
            ready, _, _ = select.select([self.master], [], [], timeout)
            if not ready:
                return out
            out += decoder.feed(os.read(self.master, 4096))
            timeout = 0.05


@pytest.fixture
def pty_link(tmp_path):
    device = Pty(tmp_path / 'tty')
    yield device
    device.close()


def _link(path, events):
    packets = queue.Queue()
    link = SerialLink(str(path), 921600, packets.put,
                      lambda up, why: events.put((up, why)), backoff_s=0.02, backoff_max_s=0.1)
    return link, packets


def test_link_decodes_device_frames_and_counts_garbage(pty_link):
    events = queue.Queue()
    link, packets = _link(pty_link.link, events)
    link.start()
    try:
        assert events.get(timeout=5)[0] is True
        sample = p.Sample(1000, 1, 2, 16384, 3, 4, 5, 0, 0)
        os.write(pty_link.master, b'\x01\x02\x03\x00' + p.encode_frame(sample, 0)
                 + p.encode_frame(sample, 2))
        assert packets.get(timeout=2).message == sample
        assert packets.get(timeout=2).seq == 2
        stats = link.stats()
        assert (stats.decoder.ok, stats.decoder.bad, stats.decoder.lost) == (2, 1, 1)
    finally:
        link.stop()


def test_link_writes_frames_with_incrementing_seq(pty_link):
    events = queue.Queue()
    link, _ = _link(pty_link.link, events)
    link.start()
    try:
        assert events.get(timeout=5)[0] is True
        assert link.send(p.SetPulseWidth(100)) == 0
        assert link.send(p.Arm(True)) == 1
        frames = pty_link.read_frames()
        assert frames == [p.Packet(0, p.SetPulseWidth(100)), p.Packet(1, p.Arm(True))]
    finally:
        link.stop()


def test_port_vanishing_is_reported_and_link_reconnects(pty_link):
    events = queue.Queue()
    link, packets = _link(pty_link.link, events)
    link.start()
    try:
        assert events.get(timeout=5)[0] is True
        pty_link.close()
        up, why = events.get(timeout=5)
        assert up is False and str(pty_link.link) in why
        assert link.send(p.SetPulseWidth(5)) is None
        pty_link.make()
        deadline_events = [events.get(timeout=5) for _ in range(1)]
        while deadline_events[-1][0] is not True:
            deadline_events.append(events.get(timeout=5))
        os.write(pty_link.master, p.encode_frame(p.Ack(3, 0), 9))
        assert packets.get(timeout=2).message == p.Ack(3, 0)
        assert link.stats().connects == 2
    finally:
        link.stop()


def test_missing_port_reports_error_naming_it(tmp_path):
    events = queue.Queue()
    link, _ = _link(tmp_path / 'nothing-here', events)
    link.start()
    try:
        up, why = events.get(timeout=5)
        assert up is False and 'nothing-here' in why
    finally:
        link.stop()


class _BrokenPort:
    """A port whose flush fails the way a vanished pty does (termios.error)."""

    def write(self, data):
        return len(data)

    def flush(self):
        import termios
        raise termios.error(5, 'Input/output error')

    def reset_input_buffer(self):
        pass

    def close(self):
        pass


def test_termios_error_on_write_closes_the_port_instead_of_raising():
    events = queue.Queue()
    link = SerialLink('fake', 921600, lambda p: None, lambda up, why: events.put((up, why)),
                      opener=lambda port, baud: _BrokenPort())
    assert link._try_open()
    assert link.send(p.SetPulseWidth(10)) is None
    assert link.connected is False and link.tx_errors == 1
    events.get(timeout=1)
    up, why = events.get(timeout=1)
    assert up is False and 'write failed' in why
