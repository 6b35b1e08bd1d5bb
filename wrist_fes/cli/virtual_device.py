# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The virtual device process: the firmware model and the virtual person on a pty.

``wrist-fes virtual-device --subject S1`` (or a family member, ``--subject F07``:
:mod:`wrist_fes.sim.family`) opens a pseudo-terminal, points a stable symlink
(``--link``, default /tmp/wrist_fes/ttyVFES0) at its slave side,
prints ``virtual device ready: <link> -> <slave>`` and then runs
:class:`~wrist_fes.sim.device_model.VirtualStimulator` in real time (device
clock = microseconds since start, from time.monotonic). Options inject line
noise, SIGUSR1 simulates the port vanishing, SIGINT/SIGTERM end it with the
output at 0. The event log (``--events``) exposes the true angle and every
delivered pulse on the device clock (docs/virtual_device.md).

``--device rehastim2`` runs :class:`~wrist_fes.sim.rehastim2_device.Rehastim2Device`
instead: a RehaStim2 speaking ScienceMode2 at ``--link`` and the IMU-only
device streaming protocol v1 SAMPLE frames on a second pty (``--imu-link``,
announced as ``virtual IMU ready: <link> -> <slave>``). SIGUSR2 raises the
stimulation error chosen by ``--signal-error`` (docs/rehastim2.md).

``--device p24`` runs :class:`~wrist_fes.sim.p24_device.P24Device`: a P24 speaking
ScienceMode4 (mid level) at ``--link`` and the IMU-only device on its own pty, as for
the RehaStim2; SIGUSR2 raises the channel error chosen by ``--signal-error`` on the
wrist channel (docs/p24.md).
"""

import argparse
from collections.abc import Sequence
import math
from pathlib import Path
import select
import signal
import sys
import time

from wrist_fes.errors import ConfigError, WristFesError
from wrist_fes.protocol import sciencemode2 as sm2
from wrist_fes.protocol import sciencemode4 as sm4
from wrist_fes.scheduling import request_realtime
from wrist_fes.sim.device_model import VirtualStimulator
from wrist_fes.sim.family import NAMES, virtual_subject
from wrist_fes.sim.p24_device import ERROR_NAMES as P24_ERRORS, P24Device
from wrist_fes.sim.physiology import FATIGUE, with_fatigue
from wrist_fes.sim.pty_device import DEFAULT_LINK, DelayLine, EventLog, LineNoise, PtyPort, READY
from wrist_fes.sim.rehastim2_device import Rehastim2Device
from wrist_fes.sim.rig import VirtualRig

IMU_READY = 'virtual IMU ready: {link} -> {slave}'
LATE_WAKE_S = 0.01  # a loop wake-up later than this is reported (s)
LATE_LINES_PER_S = 5  # at most this many late-loop lines a second; the rest are counted
TICK_S = 0.01
DEVICES = ('protocol_v1', 'rehastim2', 'p24')
SIGNAL_ERRORS = {'rehastim2': [e.name for e in sm2.StimulationError], 'p24': sorted(P24_ERRORS)}
DEFAULT_ERROR = {'rehastim2': 'ELECTRODE', 'p24': 'ELECTRODE_ERROR'}
SeparateImuDevice = Rehastim2Device | P24Device
DEVICE_PRIORITY = 20  # above the nodes' (10): the device is hardware, not a host program


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Register the virtual device's options on ``parser``."""
    parser.add_argument('--subject', default='S1', choices=NAMES, metavar='NAME',
                        help='virtual subject: S1, S2 or a family member F01 .. F20 '
                        '(default S1)')
    parser.add_argument('--seed', type=int, default=0, help='seed of the person and the IMU')
    parser.add_argument('--fatigue', default='mild', choices=sorted(FATIGUE),
                        help="fatigue preset: mild (the subject's own) or session (a "
                             '10-minute session loses 30-50 %% of capacity)')
    parser.add_argument('--link', default=DEFAULT_LINK,
                        help=f'symlink to the pty slave (default {DEFAULT_LINK})')
    parser.add_argument('--events', default=None,
                        help='JSON-lines event log (pulses, samples with true angle, commands, '
                             'states)')
    parser.add_argument('--garbage-fraction', type=float, default=0.0,
                        help='fraction of outgoing bytes that are random garbage inserted '
                             'between frames (0 to <1)')
    parser.add_argument('--bitflip-rate', type=float, default=0.0,
                        help='probability that each outgoing bit is flipped (0 to 0.1)')
    parser.add_argument('--duration', type=float, default=None,
                        help='exit after this many seconds (default: run until SIGINT)')
    parser.add_argument('--realtime-priority', type=int, default=DEVICE_PRIORITY,
                        help='SCHED_FIFO priority of the device process: it stands for a '
                        'microcontroller, which a busy host cannot delay (0: normal; '
                        'default %(default)s; refused: falls back, said on stderr)')
    parser.add_argument('--reopen-delay', type=float, default=1.0,
                        help='seconds without a port after SIGUSR1 (default 1.0)')
    parser.add_argument('--clock-start-us', type=int, default=0,
                        help='device clock at start (us), e.g. near 2^32 to test the wrap')
    parser.add_argument('--device', choices=DEVICES, default='protocol_v1',
                        help='what to emulate: the protocol v1 board (default), a RehaStim2 '
                             '(ScienceMode2) or a P24 (ScienceMode4) with a separate IMU')
    parser.add_argument('--imu-link', default=None,
                        help='rehastim2, p24: symlink to the IMU pty (default: --link + '
                             '"_imu")')
    parser.add_argument('--channel', type=int, default=1,
                        help='rehastim2, p24: the channel whose electrodes are on the wrist '
                             '(1-8)')
    parser.add_argument('--no-init', action='store_true',
                        help='rehastim2: never send Init (a device that does not answer)')
    parser.add_argument('--signal-error', default=None,
                        choices=sorted({n for names in SIGNAL_ERRORS.values() for n in names}),
                        help='rehastim2: the stimulation error SIGUSR2 raises (default '
                             "ELECTRODE); p24: the wrist channel's error (default "
                             'ELECTRODE_ERROR)')
    parser.add_argument('--latency-ms', type=float, default=0.0,
                        help='transport delay of every byte the device sends, ms (0 to 1000)')
    parser.add_argument('--jitter-ms', type=float, default=0.0,
                        help='extra random delay per chunk sent, uniform 0 to this, ms (0 to '
                             '1000; seeded by --seed)')


def _check_args(args: argparse.Namespace) -> None:
    if not 0.0 <= args.garbage_fraction < 1.0:
        raise ConfigError(f'--garbage-fraction={args.garbage_fraction!r} is out of range: '
                          'allowed 0 to below 1')
    if not 0.0 <= args.bitflip_rate <= 0.1:
        raise ConfigError(f'--bitflip-rate={args.bitflip_rate!r} is out of range: '
                          'allowed 0 to 0.1')
    if args.duration is not None and not args.duration > 0.0:
        raise ConfigError(f'--duration={args.duration!r} is out of range: allowed > 0 s')
    if not 0.0 <= args.reopen_delay <= 60.0:
        raise ConfigError(f'--reopen-delay={args.reopen_delay!r} is out of range: '
                          'allowed 0 to 60 s')
    for name in ('latency_ms', 'jitter_ms'):
        value = getattr(args, name)
        if not 0.0 <= value <= 1000.0:
            raise ConfigError(f'--{name.replace("_", "-")}={value!r} is out of range: '
                              'allowed 0 to 1000 ms')
    allowed = SIGNAL_ERRORS.get(args.device, [])
    if args.signal_error is not None and args.signal_error not in allowed:
        raise ConfigError(f'--signal-error={args.signal_error} does not apply to --device '
                          f'{args.device}: allowed ' + (', '.join(allowed) or 'none'))
    if args.clock_start_us < 0:
        raise ConfigError(f'--clock-start-us={args.clock_start_us!r} is out of range: '
                          'allowed >= 0 us')


class _Flags:
    """Signal flags set by the handlers."""

    def __init__(self) -> None:
        self.stop = False
        self.vanish = False
        self.error = False


def _install_signals(flags: _Flags) -> None:
    def on_stop(signum, frame):
        flags.stop = True

    def on_usr1(signum, frame):
        flags.vanish = True

    def on_usr2(signum, frame):
        flags.error = True

    signal.signal(signal.SIGINT, on_stop)
    signal.signal(signal.SIGTERM, on_stop)
    signal.signal(signal.SIGUSR1, on_usr1)
    signal.signal(signal.SIGUSR2, on_usr2)


def _announce(port: PtyPort) -> None:
    print(READY.format(link=port.link, slave=port.slave_name), flush=True)


def _raise_error(device: SeparateImuDevice, args: argparse.Namespace) -> None:
    name = args.signal_error or DEFAULT_ERROR[args.device]
    if isinstance(device, Rehastim2Device):
        device.inject_error(sm2.StimulationError[name])
        print(f'virtual device: stimulation error {name} (SIGUSR2)', file=sys.stderr, flush=True)
    else:
        device.inject_error(P24_ERRORS[name])
        print(f'virtual device: channel {device.channel} {name} (SIGUSR2)', file=sys.stderr,
              flush=True)


class _LateWakes:
    """Late loop wake-ups on stderr, at most LATE_LINES_PER_S lines a second, the rest counted."""

    def __init__(self) -> None:
        self.window_s = -math.inf
        self.printed = 0
        self.held = 0
        self.held_worst_s = 0.0

    def report(self, now_s: float, late_s: float) -> None:
        """Print one late wake-up (monotonic ``now_s``, lateness ``late_s``, s), or count it."""
        if now_s - self.window_s >= 1.0:
            self._flush()
            self.window_s, self.printed = now_s, 0
        if self.printed >= LATE_LINES_PER_S:
            self.held += 1
            self.held_worst_s = max(self.held_worst_s, late_s)
            return
        self.printed += 1
        print(f'virtual device: loop woke {late_s * 1e3:.1f} ms late at wall '
              f'time {time.time():.3f} s', file=sys.stderr, flush=True)

    def _flush(self) -> None:
        if self.held:
            print(f'virtual device: {self.held} more late loops in the second before, not '
                  f'printed, worst {self.held_worst_s * 1e3:.1f} ms', file=sys.stderr, flush=True)
        self.held, self.held_worst_s = 0, 0.0


def _loop(device: VirtualStimulator | SeparateImuDevice, port: PtyPort, noise: LineNoise,
          line: DelayLine, log: EventLog, flags: _Flags, args: argparse.Namespace,
          imu: tuple[PtyPort, LineNoise] | None = None) -> None:
    """Run ``device`` in real time; ``imu``: the pty and line noise of a separate IMU."""
    t0 = time.monotonic()
    # Tests map the device clock onto host time with this (wall clock, s).
    print(f'virtual device clock: t_us {args.clock_start_us} at wall time {time.time():.6f} s',
          flush=True)
    reopen_at: float | None = None
    wake_at: float | None = None  # when the loop meant to wake next (s, monotonic)
    late_wakes = _LateWakes()
    while not flags.stop:
        now = time.monotonic()
        if wake_at is not None and now - wake_at > LATE_WAKE_S:
            # The virtual device stands for a microcontroller: a late loop delays its
            # samples and the reading of commands, which the host would take for its
            # own stall. Say so, with the time, so a measurement can tell.
            late_wakes.report(now, now - wake_at)
        if args.duration is not None and now - t0 >= args.duration:
            break
        if flags.vanish:
            flags.vanish = False
            port.close()
            reopen_at = now + args.reopen_delay
            print(f'virtual device: port closed (SIGUSR1), reopening in {args.reopen_delay} s',
                  file=sys.stderr, flush=True)
        if flags.error and not isinstance(device, VirtualStimulator):
            flags.error = False
            _raise_error(device, args)
        if reopen_at is not None and now >= reopen_at:
            reopen_at = None
            port.publish()
            _announce(port)
        device_now = args.clock_start_us + int((now - t0) * 1e6)
        data = port.read()
        out = device.advance_to(device_now)
        if data:
            device.receive(data)
            out += device.advance_to(device_now)
        if line.active:
            line.push(noise.apply(out), now)
            port.write(line.pop_due(time.monotonic()))
        else:
            port.write(noise.apply(out))
        if imu is not None and not isinstance(device, VirtualStimulator):
            imu[0].write(imu[1].apply(device.take_imu()))
        log.maybe_flush(now)
        # Wake for the next host byte or the device's next due event (a SAMPLE is
        # written at its own time, not at the next coarse tick), at least every tick.
        due = t0 + (device.next_event_us - args.clock_start_us) * 1e-6
        release = line.next_due_s()
        if release is not None:
            due = min(due, release)
        wake_at = min(due, time.monotonic() + TICK_S)
        timeout = max(0.0, wake_at - time.monotonic())
        if port.master is not None:
            try:
                select.select([port.master], [], [], timeout)
            except (InterruptedError, OSError, ValueError):
                pass
        else:
            time.sleep(timeout)


def run(args: argparse.Namespace) -> int:
    """
    Run the virtual device until SIGINT/SIGTERM or ``--duration``; return 0.

    :raises ConfigError: for an option out of range.
    :raises LinkError: if the pty or the symlink cannot be made.
    """
    _check_args(args)
    print(f'virtual device: {request_realtime(args.realtime_priority)}', file=sys.stderr,
          flush=True)
    handle = None
    if args.events:
        try:
            handle = open(args.events, 'w', encoding='utf-8')
        except OSError as err:
            raise ConfigError(f'--events {args.events}: cannot open for writing: {err}') \
                from err
    log = EventLog(handle)
    flags = _Flags()
    _install_signals(flags)
    device: VirtualStimulator | SeparateImuDevice
    imu: tuple[PtyPort, LineNoise] | None = None
    noise = LineNoise(args.garbage_fraction, args.bitflip_rate, args.seed)
    rig = VirtualRig(args.subject, args.seed,
                     profile=with_fatigue(virtual_subject(args.subject).profile, args.fatigue))
    if args.device == 'rehastim2':
        device = Rehastim2Device(args.subject, args.seed, on_event=log,
                                 start_us=args.clock_start_us, channel=args.channel,
                                 send_init=not args.no_init, rig=rig)
    elif args.device == 'p24':
        device = P24Device(args.subject, args.seed, on_event=log, start_us=args.clock_start_us,
                           channel=args.channel, rig=rig)
    else:
        device = VirtualStimulator(args.subject, args.seed, on_event=log,
                                   start_us=args.clock_start_us, rig=rig)
    if not isinstance(device, VirtualStimulator):
        imu = (PtyPort(Path(args.imu_link or args.link + '_imu')),
               LineNoise(args.garbage_fraction, args.bitflip_rate, args.seed + 1))
        noise = LineNoise(args.garbage_fraction, args.bitflip_rate, args.seed,
                          sm2.STOP if args.device == 'rehastim2' else sm4.STOP)
    port = PtyPort(Path(args.link))
    try:
        if imu is not None:
            imu[0].publish()
            print(IMU_READY.format(link=imu[0].link, slave=imu[0].slave_name), flush=True)
        port.publish()
        _announce(port)
        _loop(device, port, noise,
              DelayLine(args.latency_ms * 1e-3, args.jitter_ms * 1e-3, args.seed), log, flags,
              args, imu)
    finally:
        port.write(device.power_off('shutdown'))
        log.maybe_flush(time.monotonic(), force=True)
        for pty in (port, imu[0] if imu is not None else None):
            if pty is not None:
                pty.remove_link()
                pty.close()
        if handle is not None:
            handle.close()
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Console script ``virtual_device``: parse the options and run."""
    parser = argparse.ArgumentParser(prog='virtual_device',
                                     description='simulated stimulator + wrist on a pty')
    add_arguments(parser)
    args = parser.parse_args(argv)
    try:
        return run(args)
    except WristFesError as err:
        print(f'virtual_device: error: {err}', file=sys.stderr)
        return 2


if __name__ == '__main__':
    sys.exit(main())
