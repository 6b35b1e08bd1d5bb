# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
Evaluate pysciencemode (the RehaStim2 library on PyPI) against our RehaStim2 emulator.

Run it with an interpreter that has pysciencemode installed (it is not a
dependency of wrist_fes), e.g.::

    python3 -m venv /tmp/psm && /tmp/psm/bin/pip install pysciencemode
    /tmp/psm/bin/python benchmarks/eval_pysciencemode.py --wrist-fes .venv/bin/wrist-fes

It starts ``wrist-fes virtual-device --device rehastim2`` and measures, on the
emulator's event log (device clock): whether the library talks to a pty, how
long each update blocks, its CPU use, whether its keep-alive keeps stimulation
going when the caller stops sending, whether a missing response ever times
out, and whether a device error reaches the caller. Prints a Markdown table.
"""

import argparse
import json
import os
from pathlib import Path
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time


def _events(path: Path) -> list:
    out = []
    for line in path.read_text().splitlines():
        try:
            out.append(json.loads(line))
        except json.JSONDecodeError:
            pass
    return out


def _charged_after(events: list, t_us: int) -> list:
    return [e for e in events if e['kind'] == 'pulse' and e['t_us'] > t_us
            and e.get('current_ma', 0) > 0]


def _percentile(values: list, q: float) -> float:
    values = sorted(values)
    return values[min(len(values) - 1, int(round(q / 100.0 * (len(values) - 1))))]


def _emulator(wrist_fes: str, link: Path, events: Path) -> subprocess.Popen:
    emulator = subprocess.Popen([wrist_fes, 'virtual-device', '--device', 'rehastim2', '--link',
                                 str(link), '--events', str(events), '--signal-error',
                                 'ELECTRODE'], stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT, text=True)
    assert emulator.stdout is not None
    while 'virtual device ready' not in emulator.stdout.readline():
        pass
    return emulator


def _silence(Rehastim2, Channel, Modes, Device, link: Path, events_path: Path) -> float:
    """Connect, stimulate at 200 us, then send nothing for 3 s; return how long current lasted."""
    stim = Rehastim2(str(link), show_log=False)
    channel = Channel(mode=Modes.SINGLE, no_channel=1, amplitude=25, pulse_width=200,
                      name='wrist', device_type=Device.Rehastim2)
    stim.init_channel(stimulation_interval=20, list_channels=[channel])
    for _ in range(25):
        stim.start_stimulation(upd_list_channels=[channel])
        time.sleep(0.02)
    time.sleep(0.1)
    last_update_us = max(e['t_us'] for e in _events(events_path) if e['kind'] == 'command')
    time.sleep(3.0)  # the caller sends nothing more (decided to stop, or hung)
    charged = _charged_after(_events(events_path), last_update_us)
    stim.disconnect()
    stim.close_port()
    return (charged[-1]['t_us'] - last_update_us) / 1e6 if charged else 0.0


def main(argv=None) -> int:
    """Run the evaluation; print the table."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[1])
    parser.add_argument('--wrist-fes', default=str(Path(__file__).resolve().parents[1]
                                                   / '.venv/bin/wrist-fes'))
    parser.add_argument('--updates', type=int, default=250)
    parser.add_argument('--silences', type=int, default=4)
    args = parser.parse_args(argv)
    from pysciencemode import Channel, Device, Modes, Rehastim2  # noqa: the thing evaluated

    tmp = Path(tempfile.mkdtemp(prefix='psm_eval_'))
    link, events_path = tmp / 'tty', tmp / 'events.jsonl'
    emulator = _emulator(args.wrist_fes, link, events_path)
    rows = []
    try:
        t0 = time.monotonic()
        stim = Rehastim2(str(link), show_log=False)
        rows.append(('connects to a pty (Init/InitAck)', f'yes, {time.monotonic() - t0:.2f} s'))
        channel = Channel(mode=Modes.SINGLE, no_channel=1, amplitude=25, pulse_width=0,
                          name='wrist', device_type=Device.Rehastim2)
        stim.init_channel(stimulation_interval=20, list_channels=[channel])
        durations, cpu0, wall0 = [], os.times(), time.monotonic()
        for k in range(args.updates):
            due = wall0 + 0.02 * (k + 1)
            channel.set_pulse_width(100 + k % 150)
            start = time.monotonic()
            stim.start_stimulation(upd_list_channels=[channel])
            durations.append((time.monotonic() - start) * 1000.0)
            time.sleep(max(0.0, due - time.monotonic()))
        cpu1, wall1 = os.times(), time.monotonic()
        cpu = (cpu1.user + cpu1.system - cpu0.user - cpu0.system) / (wall1 - wall0) * 100.0
        rows.append((f'update call blocks (ms), {args.updates} updates at 50 Hz: p50 / p99 / max',
                     f'{statistics.median(durations):.1f} / {_percentile(durations, 99):.1f} / '
                     f'{max(durations):.1f}'))
        rows.append(('CPU of the calling process while updating (% of one core)', f'{cpu:.0f}'))
        emulator.send_signal(signal.SIGSTOP)  # the device stops answering
        blocked = {}

        def update() -> None:
            start = time.monotonic()
            stim.start_stimulation(upd_list_channels=[channel])
            blocked['s'] = time.monotonic() - start
        caller = threading.Thread(target=update, daemon=True)
        caller.start()
        caller.join(1.0)
        still = caller.is_alive()
        emulator.send_signal(signal.SIGCONT)
        caller.join(2.0)
        rows.append(('update with no response for 1.0 s (description: at most 100 ms)',
                     'still blocked after 1.0 s, no timeout, no error' if still else
                     f'returned after {blocked.get("s", float("nan")):.2f} s'))
        emulator.send_signal(signal.SIGUSR2)  # electrode error: the device stops
        time.sleep(0.1)
        raised = ''
        try:
            for _ in range(25):
                stim.start_stimulation(upd_list_channels=[channel])
                time.sleep(0.02)
        except Exception as err:  # what the library raises, if anything
            raised = f'{type(err).__name__}: {err}'
        rows.append(('electrode error reported by the device, then 25 more updates',
                     raised or f'no exception; error_occured={stim.error_occured}'))
        stim.disconnect()
        stim.close_port()
        spans = []
        for k in range(args.silences):  # a fresh emulator each: a pty takes parity once
            emu = _emulator(args.wrist_fes, tmp / f'tty{k}', tmp / f'events{k}.jsonl')
            try:
                spans.append(_silence(Rehastim2, Channel, Modes, Device, tmp / f'tty{k}',
                                      tmp / f'events{k}.jsonl'))
            finally:
                emu.send_signal(signal.SIGINT)
                emu.wait(timeout=10)
        rows.append(("current delivered after the caller's last update, caller silent 3 s "
                     '(no host timeout; the keep-alive thread sends Watchdog every 0.8 s when '
                     'idle > 0.8 s), per repetition (s)', ', '.join(f'{x:.2f}' for x in spans)))
    finally:
        emulator.send_signal(signal.SIGCONT)
        emulator.send_signal(signal.SIGINT)
        emulator.wait(timeout=10)
    print('| pysciencemode 1.1.5 on the RehaStim2 emulator | measured |')
    print('|---|---|')
    for what, value in rows:
        print(f'| {what} | {value} |')
    return 0


if __name__ == '__main__':
    sys.exit(main())
