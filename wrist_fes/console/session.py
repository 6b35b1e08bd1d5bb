# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The console's state model and its policies, pure and time injected.

Times are host monotonic seconds passed in by the caller (tests use a fake
clock). Nothing here talks to ROS or a socket:

* :func:`check_reference`: a reference (deg) is sent only if it is a finite
  number in [0, ``safety.angle_max_deg``]; otherwise the reason is returned.
* :class:`ArmConfirm`: arming takes two steps, a request that returns what
  arming will do and a one-time code, then a confirmation with that code
  within ``CONFIRM_WINDOW_S``.
* :func:`arm_retrying`: arm, retrying for a few s only the bridge's refusal for want
  of a live writer (a controller started a moment ago is not matched yet), never
  any other refusal and never after a STOP.
* :class:`ArmWatch`: if the page session that armed the stimulator has had no
  open connection (or no sign of life) for more than ``timeout_s`` while the
  stimulator is armed, :meth:`ArmWatch.tick` asks for a stop.
* :class:`SampleLog`: the plotted series with sequence numbers.
* :class:`StatusBoard`: the latest ``diagnostics`` status per name, with age.
"""

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass, field
import math
import secrets

CONFIRM_WINDOW_S = 15.0  # an arm confirmation code is valid this long, s
ARMED_GRACE_S = 0.5  # a stim/armed false this soon after arming may predate it, s
STALE_S = 3.0  # a diagnostics status older than this is shown as stale, s
WINDOW_S = 30.0  # the plot's time window, s
ARM_RETRY_S = 3.0  # a no-live-writer arm refusal is retried this long, s
ARM_RETRY_PERIOD_S = 0.1  # between those tries, s


@dataclass(frozen=True)
class ReferenceDecision:
    """Whether a reference may be sent: the value (deg) or the reason it is refused."""

    ok: bool
    value_deg: float = math.nan
    reason: str = ''


def check_reference(value: object, angle_max_deg: float | None) -> ReferenceDecision:
    """
    Check a wrist reference from the page against [0, angle_max_deg] (deg).

    :param value: the number typed or sent (a float, an int or a numeric string).
    :param angle_max_deg: the subject's ``safety.angle_max_deg`` (None: not known yet).
    """
    if angle_max_deg is None or not math.isfinite(angle_max_deg):
        return ReferenceDecision(False, reason='the subject limit safety.angle_max_deg is not '
                                               'known yet (no subject file, no controller)')
    if isinstance(value, bool):
        return ReferenceDecision(False, reason=f'reference {value!r} is not a number')
    try:
        number = float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return ReferenceDecision(False, reason=f'reference {value!r} is not a number')
    if not math.isfinite(number):
        return ReferenceDecision(False, reason=f'reference {number!r} is not finite')
    if not 0.0 <= number <= angle_max_deg:
        return ReferenceDecision(False, reason=f'reference {number:g} deg is out of range: '
                                               f'allowed 0 to {angle_max_deg:g} deg '
                                               '(safety.angle_max_deg)')
    return ReferenceDecision(True, number)


def preset_steps(angle_max_deg: float | None, steps: tuple[float, ...] = (0.0, 10.0, 20.0,
                                                                          30.0, 40.0, 50.0)
                 ) -> list[float]:
    """Return the preset references (deg) that lie within [0, angle_max_deg]."""
    if angle_max_deg is None:
        return []
    return [s for s in steps if s <= angle_max_deg]


class ArmConfirm:
    """Two-step arming: a request gives a one-time code, the confirmation must return it."""

    def __init__(self, window_s: float = CONFIRM_WINDOW_S) -> None:
        self.window_s = window_s
        self._code: str | None = None
        self._session = ''
        self._t = -math.inf

    def request(self, session: str, now: float) -> str:
        """Return a new code for ``session`` (an earlier one is void)."""
        self._code, self._session, self._t = secrets.token_hex(8), session, now
        return self._code

    def confirm(self, session: str, code: object, now: float) -> tuple[bool, str]:
        """Consume the code; return (ok, reason if not)."""
        expected, self._code = self._code, None
        if expected is None:
            return False, 'no arm request to confirm (press ARM first)'
        if session != self._session:
            return False, 'the arm request came from another page'
        if not isinstance(code, str) or code != expected:
            return False, 'wrong confirmation code'
        if now - self._t > self.window_s:
            return False, (f'confirmation after {now - self._t:.1f} s: allowed within '
                           f'{self.window_s:g} s of the request')
        return True, ''


@dataclass(frozen=True)
class ArmOutcome:
    """The end of an arm attempt: the last answer, how many calls, whether a STOP ended it."""

    ok: bool
    message: str
    tries: int
    abandoned: bool = False


def arm_retrying(arm: Callable[[], tuple[bool, str]], retryable: str | None,
                 clock: Callable[[], float], sleep: Callable[[float], None],
                 cancelled: Callable[[], bool] = lambda: False,
                 timeout_s: float = ARM_RETRY_S, period_s: float = ARM_RETRY_PERIOD_S
                 ) -> ArmOutcome:
    """
    Call ``arm`` until it succeeds, retrying only a refusal that starts with ``retryable``.

    The bridge refuses to arm until a pulse-width command is younger than its
    ``command_timeout_s`` (its refusal starts with ``NO_WRITER``): a controller started
    a moment ago is not matched to it yet. That refusal is retried every ``period_s``
    until ``timeout_s`` (s, on ``clock``) has passed, then returned; any other answer
    is returned at once. ``cancelled()`` is asked before every call: True (a STOP came)
    ends the attempt unarmed. ``retryable`` None or '' retries nothing.
    """
    deadline = clock() + timeout_s
    tries = 0
    while True:
        if cancelled():
            return ArmOutcome(False, 'not armed: STOP was pressed while arming', tries, True)
        ok, text = arm()
        tries += 1
        if ok or not retryable or not text.startswith(retryable) or clock() >= deadline:
            return ArmOutcome(ok, text, tries)
        sleep(period_s)


@dataclass
class _Presence:
    open_connections: int = 0
    last_contact: float = -math.inf
    lost_at: float | None = None


class ArmWatch:
    """
    Stop stimulation when the page session that armed it is gone for over ``timeout_s``.

    A session is one page (its id survives a reload of the same tab). It is gone
    from the moment its last connection closed, or from its last sign of life (a
    message or a WebSocket pong) if it stays connected but silent.

    :param timeout_s: allowed absence, s (1 s by default).
    :param enabled: False turns the policy off (parameter ``stop_on_disconnect``).
    """

    def __init__(self, timeout_s: float = 1.0, enabled: bool = True) -> None:
        if not (timeout_s > 0.0 and math.isfinite(timeout_s)):
            raise ValueError(f'timeout_s={timeout_s!r}: allowed a finite value above 0 s')
        self.timeout_s = timeout_s
        self.enabled = enabled
        self.owner: str | None = None
        self._armed_at = -math.inf
        self._sessions: dict[str, _Presence] = {}

    def opened(self, session: str, now: float) -> None:
        """Record that a connection of ``session`` opened."""
        presence = self._sessions.setdefault(session, _Presence())
        presence.open_connections += 1
        presence.last_contact = now
        presence.lost_at = None

    def contact(self, session: str, now: float) -> None:
        """Record a message or pong from ``session``."""
        presence = self._sessions.get(session)
        if presence is not None:
            presence.last_contact = max(presence.last_contact, now)

    def closed(self, session: str, now: float) -> None:
        """Record that a connection of ``session`` closed."""
        presence = self._sessions.get(session)
        if presence is None:
            return
        presence.open_connections = max(0, presence.open_connections - 1)
        if presence.open_connections == 0:
            presence.lost_at = now

    def armed_by(self, session: str, now: float) -> None:
        """Record that the stimulator was armed on a request of ``session``."""
        self.owner = session
        self._armed_at = now

    def armed_changed(self, armed: bool, now: float) -> None:
        """stim/armed reported ``armed``; a disarm releases the owner."""
        if not armed and now - self._armed_at > ARMED_GRACE_S:
            self.owner = None

    def absence_s(self, session: str, now: float) -> float:
        """Return how long ``session`` has been gone (0 if present), s."""
        presence = self._sessions.get(session)
        if presence is None:
            return math.inf
        if presence.open_connections == 0:
            return now - (presence.lost_at if presence.lost_at is not None else -math.inf)
        return max(0.0, now - presence.last_contact)

    def tick(self, now: float) -> str | None:
        """Return the reason to stop stimulation now, or None; the owner is released."""
        if not self.enabled or self.owner is None:
            return None
        gone = self.absence_s(self.owner, now)
        if gone <= self.timeout_s:
            return None
        self.owner = None
        shown = (math.ceil(gone * 1000.0 - 1e-6) / 1000.0 if math.isfinite(gone)
                 else gone)  # never rounded down onto the limit
        return (f'the page that armed the stimulator lost its connection for {shown:.3f} s '
                f'(limit {self.timeout_s:g} s)')

    def forget_idle(self, now: float, keep_s: float = 60.0) -> None:
        """Drop sessions gone for more than ``keep_s`` that own nothing."""
        for session in [s for s, p in self._sessions.items()
                        if s != self.owner and p.open_connections == 0
                        and p.lost_at is not None and now - p.lost_at > keep_s]:
            del self._sessions[session]


class SampleLog:
    """
    One plotted series: (t, value) points with a running sequence number.

    :param horizon_s: points older than this (relative to the newest) are dropped, s.
    """

    def __init__(self, horizon_s: float = WINDOW_S) -> None:
        self.horizon_s = horizon_s
        self._points: deque = deque()
        self.seq = 0

    def append(self, t: float, value: float) -> None:
        """Add a point (t in s on the caller's clock)."""
        self.seq += 1
        self._points.append((self.seq, t, value))
        while self._points and t - self._points[0][1] > self.horizon_s:
            self._points.popleft()

    def after(self, seq: int) -> list[tuple[float, float]]:
        """Return the points with a sequence number above ``seq``, oldest first."""
        if seq >= self.seq:
            return []
        newer = self.seq - seq
        points = list(self._points)[-newer:] if newer < len(self._points) else list(
            self._points)
        return [(t, v) for _, t, v in points]

    def latest(self) -> tuple[float, float] | None:
        """Return the newest point or None."""
        return (self._points[-1][1], self._points[-1][2]) if self._points else None


@dataclass(frozen=True)
class NodeStatus:
    """One ``diagnostics`` status: level name, message, key/values, receive time (s)."""

    name: str
    level: str
    message: str
    values: dict = field(default_factory=dict)
    received: float = 0.0


class StatusBoard:
    """The latest diagnostics status per status name."""

    def __init__(self, stale_s: float = STALE_S) -> None:
        self.stale_s = stale_s
        self._latest: dict[str, NodeStatus] = {}

    def update(self, status: NodeStatus) -> None:
        """Keep ``status`` as the latest of its name."""
        self._latest[status.name] = status

    def get(self, prefix: str) -> NodeStatus | None:
        """Return the newest status whose name starts with ``prefix``."""
        found = [s for n, s in self._latest.items() if n.startswith(prefix)]
        return max(found, key=lambda s: s.received) if found else None

    def rows(self, now: float) -> list[dict]:
        """Return every status as a dict for the page, stale ones marked."""
        rows = []
        for name in sorted(self._latest):
            s = self._latest[name]
            age = now - s.received
            rows.append({'name': name, 'level': 'STALE' if age > self.stale_s else s.level,
                         'message': s.message if age <= self.stale_s
                         else f'no status for {age:.0f} s (last: {s.message})',
                         'age_s': round(age, 1)})
        return rows


def link_summary(board: StatusBoard, armed: bool | None, now: float,
                 stale_s: float = STALE_S) -> dict:
    """
    Return the state at a glance: link up/down, armed/disarmed/fault and its cause, IMU rate.

    From the bridge's ``stim_bridge: link`` status, ``stim/armed`` and the angle
    filter's ``imu_rate_hz``.
    """
    found = board.get('stim_bridge')
    filt = board.get('angle_filter')
    fresh = found is not None and now - found.received <= stale_s
    bridge = found if found is not None and fresh else NodeStatus('stim_bridge', 'STALE', '')
    link = bridge.values.get('link', 'unknown')
    fault = bridge.values.get('fault', 'NONE')
    if fault not in ('NONE', '', 'unknown'):
        state = 'fault'
    elif armed is None:
        state = 'unknown'
    else:
        state = 'armed' if armed else 'disarmed'
    cause = ''
    if fresh and state == 'fault':
        cause = f'{fault}: {bridge.values.get("last_reason", "") or bridge.message}'
    elif fresh and bridge.level != 'OK':
        cause = bridge.values.get('last_reason', '') or bridge.message
    rate = None
    for source, key in ((filt, 'imu_rate_hz'), (bridge, 'sample_rate_hz')):
        if source is not None and now - source.received <= stale_s and key in source.values:
            try:
                rate = float(source.values[key])
                break
            except ValueError:
                continue
    return {'link': link, 'state': state, 'cause': cause, 'imu_rate_hz': rate}
