# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The stimulator firmware's state machine (protocol v1), pure and time-injected.

The host's bytes go in through :meth:`VirtualStimulator.receive`; the device
clock moves only through :meth:`VirtualStimulator.advance_to`, which runs, in
time order, the watchdog, the pulses (every 1e6/frequency_hz us), the 100 Hz
SAMPLEs and the 2 Hz STATUS, and returns the wire bytes to send. Firmware rules
(docs/virtual_device.md):

* SET_PULSE_WIDTH applies from the next pulse, clamped to pw_limit_us, ignored
  unless armed; every valid one feeds the watchdog. No ACK.
* ARM 1/0: arming clears a latched fault; both set the command to 0 us.
* CONFIGURE only while disarmed (else ACK 2); out of range gives ACK 1:
  amplitude 1000-65000 uA, frequency 1-100 Hz, pw_limit 0-350 us, watchdog
  20-1000 ms.
* STOP: output 0 at once, disarm, latch fault ESTOP.
* Watchdog: armed and no valid SET_PULSE_WIDTH for watchdog_ms: output 0,
  disarm, latch fault WATCHDOG, exactly at the deadline.
* ACK after ARM, CONFIGURE and STOP, then a STATUS; a STATUS also after every
  state change and every 500 ms. Bad host frames are counted and skipped.

The physiology behind it (a :class:`VirtualRig`) sees only delivered pulses.
"""

from collections.abc import Callable
import math

from wrist_fes.errors import ConfigError
from wrist_fes.protocol.v1 import Ack, AckResult, Arm, Configure, encode_frame, Fault, Message
from wrist_fes.protocol.v1 import MsgType, PROTOCOL_VERSION, PW_HARD_LIMIT_US, Sample
from wrist_fes.protocol.v1 import SetPulseWidth, State, Status, Stop, StreamDecoder
from wrist_fes.sim.rig import VirtualRig

SAMPLE_PERIOD_US = 10000
STATUS_PERIOD_US = 500000
AMPLITUDE_RANGE_UA = (1000, 65000)
FREQUENCY_RANGE_HZ = (1, 100)
PW_LIMIT_RANGE_US = (0, PW_HARD_LIMIT_US)
WATCHDOG_RANGE_MS = (20, 1000)
DEFAULTS = Configure(amplitude_ua=25000, frequency_hz=50, pw_limit_us=PW_HARD_LIMIT_US,
                     watchdog_ms=100)
U32 = 1 << 32

EventSink = Callable[..., None]


def configure_problem(config: Configure) -> str | None:
    """Return why ``config`` is out of range (None if it is fine)."""
    for name, (low, high), unit in (('amplitude_ua', AMPLITUDE_RANGE_UA, 'uA'),
                                    ('frequency_hz', FREQUENCY_RANGE_HZ, 'Hz'),
                                    ('pw_limit_us', PW_LIMIT_RANGE_US, 'us'),
                                    ('watchdog_ms', WATCHDOG_RANGE_MS, 'ms')):
        value = getattr(config, name)
        if not low <= value <= high:
            return f'{name}={value} is out of range: allowed {low} to {high} {unit}'
    return None


class VirtualStimulator:
    """
    The virtual stimulator with the virtual person attached.

    :param subject: virtual subject name (S1, S2, F01 .. F20: :mod:`wrist_fes.sim.family`).
    :param seed: seed of the person and the IMU.
    :param on_event: called as ``on_event(kind, t_us, **fields)`` for 'pulse',
        'command', 'sample' and 'state' (see docs/virtual_device.md).
    :param start_us: the device clock at power-on (us); the wire carries it mod 2^32.
    :param rig: a ready rig instead of ``VirtualRig(subject, seed)``.
    """

    def __init__(self, subject: str = 'S1', seed: int = 0,
                 on_event: EventSink | None = None, *, start_us: int = 0,
                 rig: VirtualRig | None = None) -> None:
        if isinstance(start_us, bool) or not isinstance(start_us, int) or start_us < 0:
            raise ConfigError(f'start_us={start_us!r} is out of range: allowed an integer >= 0')
        self.rig = rig if rig is not None else VirtualRig(subject, seed)
        self._emit: EventSink = on_event or (lambda kind, t_us, **fields: None)
        self._decoder = StreamDecoder()
        self._unexpected = 0
        self._t = start_us
        self._rig_t = start_us
        self._seq = 0
        self._out = bytearray()
        self.config = DEFAULTS
        self._state = State.DISARMED
        self._fault = Fault.NONE
        self._command_pw = 0
        self._delivered_pw = 0
        self._held_pw = 0.0
        self._deadline: int | None = None
        self._period = self._pulse_period(self.config.frequency_hz)
        self._next_pulse = start_us
        self._next_sample = start_us + SAMPLE_PERIOD_US
        self._next_status = start_us

    # --- state --------------------------------------------------------------------
    @property
    def t_us(self) -> int:
        """Return the device clock (us since power-on plus ``start_us``, not wrapped)."""
        return self._t

    @property
    def state(self) -> State:
        """Return the output stage state."""
        return self._state

    @property
    def fault(self) -> Fault:
        """Return the latched fault."""
        return self._fault

    @property
    def delivered_pw_us(self) -> int:
        """Return the last delivered pulse width (us; 0 after a stop, disarm or watchdog)."""
        return self._delivered_pw

    @property
    def true_angle_deg(self) -> float:
        """Return the true flexion angle of the virtual person (deg); never on the wire."""
        return self.rig.true_angle_deg

    @property
    def host_frames_ok(self) -> int:
        """Return the number of host frames decoded and handled."""
        return self._decoder.ok - self._unexpected

    @property
    def host_frames_bad(self) -> int:
        """Return the number of host frames rejected (bad COBS, CRC, length, type, role)."""
        return self._decoder.bad + self._unexpected

    def status_message(self) -> Status:
        """Return the STATUS the device would send now."""
        c = self.config
        return Status(state=int(self._state), fault=int(self._fault), pw_limit_us=c.pw_limit_us,
                      amplitude_ua=c.amplitude_ua, frequency_hz=c.frequency_hz,
                      watchdog_ms=c.watchdog_ms, accel_fs_g=self.rig.scale.accel_fs_g,
                      gyro_fs_dps=self.rig.scale.gyro_fs_dps, protocol_version=PROTOCOL_VERSION)

    # --- host side ----------------------------------------------------------------
    def receive(self, data: bytes) -> None:
        """Handle the host's bytes at the current device time (replies go out next)."""
        for packet in self._decoder.feed(data):
            message = packet.message
            if isinstance(message, SetPulseWidth):
                self._on_set_pulse_width(message, packet.seq)
            elif isinstance(message, Arm):
                self._ack(packet.seq, self._on_arm(message.arm), 'ARM', int(message.arm))
            elif isinstance(message, Configure):
                self._ack(packet.seq, self._on_configure(message), 'CONFIGURE',
                          {name: getattr(message, name) for name in message.__dataclass_fields__})
            elif isinstance(message, Stop):
                self._output_off(Fault.ESTOP, 'stop')
                self._ack(packet.seq, AckResult.OK, 'STOP', None)
            else:
                self._unexpected += 1

    @property
    def next_event_us(self) -> int:
        """Return the device time (us) of the next pulse, sample, STATUS or watchdog deadline."""
        deadline = self._deadline if self._state == State.ARMED else None
        return int(min(self._next_pulse, self._next_sample, self._next_status,
                       deadline if deadline is not None else math.inf))

    def advance_to(self, t_us: int) -> bytes:
        """
        Run the device until ``t_us``; return the wire bytes produced, in time order.

        :param t_us: the new device time (us), not before the current one.
        :raises ConfigError: if ``t_us`` is before the current device time.
        """
        if t_us < self._t:
            raise ConfigError(f't_us={t_us} is before the device time {self._t} us: '
                              'the clock only moves forward')
        while True:
            deadline = self._deadline if self._state == State.ARMED else None
            nxt = min(self._next_pulse, self._next_sample, self._next_status,
                      deadline if deadline is not None else math.inf)
            if nxt > t_us:
                break
            self._run_person_to(int(nxt))
            if nxt == deadline:
                self._output_off(Fault.WATCHDOG, 'watchdog')
            if nxt == self._next_pulse:
                self._pulse()
            if nxt == self._next_sample:
                self._sample()
            if nxt == self._next_status:
                self._send(self.status_message())
                self._next_status += STATUS_PERIOD_US
        self._run_person_to(t_us)
        out = bytes(self._out)
        self._out.clear()
        return out

    def power_off(self, reason: str = 'shutdown') -> bytes:
        """Output 0 and disarm now (no fault latched); return the final STATUS bytes."""
        if self._state == State.ARMED or self._held_pw:
            self._command_pw = 0
            self._delivered_pw = 0
            self._held_pw = 0.0
            self._state = State.DISARMED
            self._emit('state', self._t, state='DISARMED', fault=self._fault.name, reason=reason)
            self._send(self.status_message())
        out = bytes(self._out)
        self._out.clear()
        return out

    # --- internals ----------------------------------------------------------------
    @staticmethod
    def _pulse_period(frequency_hz: int) -> int:
        return int(round(1e6 / frequency_hz))

    def _send(self, message: Message) -> None:
        self._out += encode_frame(message, self._seq)
        self._seq = (self._seq + 1) % 256

    def _ack(self, seq: int, result: AckResult, name: str, value) -> None:
        self._emit('command', self._t, msg=name, value=value, seq=seq, result=result.name)
        self._send(Ack(acked_seq=seq, result=int(result)))
        self._send(self.status_message())

    def _on_set_pulse_width(self, message: SetPulseWidth, seq: int) -> None:
        self._emit('command', self._t, msg=MsgType.SET_PULSE_WIDTH.name, value=message.pw_us,
                   seq=seq)
        if self._state != State.ARMED:
            return
        self._command_pw = min(int(message.pw_us), int(self.config.pw_limit_us))
        self._deadline = self._t + self.config.watchdog_ms * 1000

    def _on_arm(self, arm: bool) -> AckResult:
        if arm:
            was = (self._state, self._fault)
            self._fault = Fault.NONE
            self._state = State.ARMED
            self._command_pw = 0
            self._deadline = self._t + self.config.watchdog_ms * 1000
            if was != (State.ARMED, Fault.NONE):
                self._emit('state', self._t, state='ARMED', fault='NONE', reason='arm')
        elif self._state == State.ARMED:
            self._output_off(None, 'disarm')
        return AckResult.OK

    def _on_configure(self, config: Configure) -> AckResult:
        if self._state == State.ARMED:
            return AckResult.WRONG_STATE
        if configure_problem(config) is not None:
            return AckResult.OUT_OF_RANGE
        if config.frequency_hz != self.config.frequency_hz:
            self._period = self._pulse_period(config.frequency_hz)
            self._next_pulse = self._t + self._period
        self.config = config
        return AckResult.OK

    def _output_off(self, fault: Fault | None, reason: str) -> None:
        """Output 0 at once and disarm; latch ``fault`` if given."""
        changed = self._state == State.ARMED or (fault is not None and fault != self._fault)
        self._command_pw = 0
        self._delivered_pw = 0
        self._held_pw = 0.0
        self._state = State.DISARMED
        self._deadline = None
        if fault is not None:
            self._fault = fault
        if changed:
            self._emit('state', self._t, state='DISARMED', fault=self._fault.name, reason=reason)
            if reason == 'watchdog':
                self._send(self.status_message())

    def _pulse(self) -> None:
        armed = self._state == State.ARMED
        self._delivered_pw = self._command_pw if armed else 0
        self._held_pw = float(self._delivered_pw)
        self._emit('pulse', self._t, pw_us=self._delivered_pw, armed=armed)
        self._next_pulse += self._period

    def _sample(self) -> None:
        self.rig.sample()
        raw = self.rig.raw_last
        assert raw is not None  # set by sample()
        ax, ay, az, gx, gy, gz = raw
        seq = self._seq
        self._send(Sample(t_us=self._t % U32, ax=ax, ay=ay, az=az, gx=gx, gy=gy, gz=gz,
                          pw_us=self._delivered_pw, state=int(self._state)))
        self._emit('sample', self._t, seq=seq, true_angle_deg=self.rig.true_angle_deg,
                   pw_us=self._delivered_pw, fitness=self.rig.wrist.fitness)
        self._next_sample += SAMPLE_PERIOD_US

    def _run_person_to(self, t_us: int) -> None:
        if t_us > self._rig_t:
            self.rig.advance_us(t_us - self._rig_t, self._held_pw,
                                frequency_hz=self.config.frequency_hz,
                                amplitude_ua=self.config.amplitude_ua)
            self._rig_t = t_us
        self._t = t_us
