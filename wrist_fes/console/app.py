# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
What the console does with each page message, and what it sends the page, pure.

:class:`ConsoleApp` holds the state model (series, statuses, armed, subject)
and the policies of :mod:`wrist_fes.console.session` and
:mod:`wrist_fes.console.profile_panel`, and acts only through a :class:`Backend`
(the node: stim/stop, stim/arm, wrist/reference, identification/start, the
reference_profile node's ``profile`` parameter and services). Every method takes
the host monotonic time ``now`` (s); it is thread safe (one lock, never held while
the backend works). The arm retry waits on the injected ``clock`` and ``sleep``.

Page -> console messages (JSON objects, ``type`` first): ``stop``,
``arm_request``, ``arm_confirm`` {code}, ``disarm``, ``reference`` {value},
``identification_start``, ``record`` {on}, ``profile_load`` {name},
``profile_start``, ``profile_pause``, ``profile_stop``. Each gets a ``reply`` {id,
ok, message}. A STOP also stops a profile. The console never publishes
``stim/pulse_width``: there is no message for it.
"""

from collections.abc import Callable
from dataclasses import dataclass
import math
import threading
import time
from typing import Protocol

from wrist_fes.console.fit_view import fit_view
from wrist_fes.console.profile_panel import ProfilePanel, ready_profile, READY_PROFILES
from wrist_fes.console.session import arm_retrying, ArmConfirm, ArmWatch, check_reference
from wrist_fes.console.session import link_summary, NodeStatus, preset_steps, SampleLog
from wrist_fes.console.session import StatusBoard, WINDOW_S

SERIES = ('angle', 'reference', 'pw')
MAX_POINTS_PER_UPDATE = 4000  # per series: a new page gets the whole 30 s window at once


class Backend(Protocol):
    """The console's effects on the graph (implemented by the node)."""

    def stop(self) -> tuple[bool, str]:
        """Call stim/stop; return (success, message)."""

    def arm(self, on: bool) -> tuple[bool, str]:
        """Call stim/arm; return (success, message)."""

    def reference(self, angle_deg: float) -> None:
        """Publish the angle to hold, in deg, on the wrist/reference topic."""

    def start_identification(self) -> tuple[bool, str]:
        """Call identification/start; return (success, message)."""

    def record(self, on: bool) -> tuple[bool, str]:
        """Start or stop the console's own recorder; return (success, message)."""

    def load_profile(self, text: str) -> tuple[bool, str]:
        """Set reference_profile's ``profile`` parameter (JSON); return (accepted, reason)."""

    def profile(self, action: str) -> tuple[bool, str]:
        """Call reference_profile/start, /pause or /stop; return (success, message)."""


@dataclass(frozen=True)
class Reply:
    """The answer to one page message."""

    ok: bool
    message: str
    extra: tuple = ()

    def to_json(self, request_id: object) -> dict:
        """Return the reply message for the page."""
        return {'type': 'reply', 'id': request_id, 'ok': self.ok, 'message': self.message,
                **dict(self.extra)}


class ConsoleApp:
    """
    The console's logic between the page and the graph.

    :param backend: the node's effects.
    :param stop_on_disconnect: the lost-connection stop policy on (default) or off.
    :param disconnect_timeout_s: allowed absence of the arming page, s.
    :param no_writer: the start of the bridge's no-live-writer arm refusal, the one
        refusal an arm retries (for a few s); None: no retry.
    :param clock: monotonic time (s) and ``sleep`` (s) for the arm retry.
    """

    def __init__(self, backend: Backend, stop_on_disconnect: bool = True,
                 disconnect_timeout_s: float = 1.0,
                 draw_fit: Callable[[str, str], dict] = fit_view,
                 no_writer: str | None = None, clock: Callable[[], float] = time.monotonic,
                 sleep: Callable[[float], None] = time.sleep) -> None:
        self.backend = backend
        self.no_writer = no_writer
        self.clock = clock
        self.sleep = sleep
        self._stops = 0  # STOPs so far: an arm under way is abandoned when it changes
        self.profiles = ProfilePanel()
        self._ready = [p.to_page() for p in READY_PROFILES]  # what the page lists
        self._draw_fit = draw_fit
        self._fit: tuple[tuple[str, str], dict] | None = None
        self._lock = threading.Lock()
        self.series = {name: SampleLog(WINDOW_S) for name in SERIES}
        self.board = StatusBoard()
        self.confirm = ArmConfirm()
        self.watch = ArmWatch(disconnect_timeout_s, stop_on_disconnect)
        self.armed: bool | None = None
        self.subject: dict = {}
        self.angle_max_deg: float | None = None
        self.angle_stamp = math.nan
        self.log: list[str] = []
        self.stops_by_policy = 0
        self.own_recording: str | None = None

    # ------------------------------------------------------------------ graph -> state

    def add_sample(self, series: str, t: float, value: float) -> None:
        """Add a plotted point (t: wall time s, value in deg or us)."""
        with self._lock:
            self.series[series].append(t, value)

    def set_angle_stamp(self, stamp_s: float) -> None:
        """Record the IMU stamp (s) of the newest angle, for the display latency."""
        with self._lock:
            self.angle_stamp = stamp_s

    def set_armed(self, armed: bool, now: float) -> None:
        """Record stim/armed."""
        with self._lock:
            self.armed = armed
            self.watch.armed_changed(armed, now)

    def set_status(self, status: NodeStatus) -> None:
        """Record one diagnostics status."""
        with self._lock:
            self.board.update(status)
            if status.name.startswith('reference_profile'):
                self.profiles.set_status(str(status.values.get('state', '')), status.received)

    def set_profile_progress(self, values: dict[str, float], now: float) -> None:
        """Record reference_profile/progress (labelled values; ValueError if malformed)."""
        with self._lock:
            self.profiles.set_progress(values, now)

    def set_profile_info(self, text: str, now: float) -> None:
        """Record reference_profile/profile (JSON; ValueError if malformed)."""
        with self._lock:
            self.profiles.set_profile(text, now)

    def set_subject(self, subject: dict, angle_max_deg: float | None) -> None:
        """Record the subject in use (id, model, gains) and its angle limit (deg)."""
        with self._lock:
            self.subject = dict(subject)
            self.angle_max_deg = angle_max_deg

    def set_own_recording(self, path: str | None) -> None:
        """Record where the console's own recorder writes (None: not recording)."""
        with self._lock:
            self.own_recording = path

    def note(self, text: str) -> None:
        """Add a line to the page's event list (newest last, 50 kept)."""
        with self._lock:
            self.log = (self.log + [text])[-50:]

    # ------------------------------------------------------------------ connections

    def opened(self, session: str, now: float) -> None:
        """Record that a page connection of ``session`` opened."""
        with self._lock:
            self.watch.opened(session, now)

    def contact(self, session: str, now: float) -> None:
        """Record a sign of life (message or pong) from ``session``."""
        with self._lock:
            self.watch.contact(session, now)

    def closed(self, session: str, now: float) -> None:
        """Record that a page connection of ``session`` closed."""
        with self._lock:
            self.watch.closed(session, now)

    def tick(self, now: float) -> str | None:
        """Apply the lost-connection policy; return the stop reason if it stopped."""
        with self._lock:
            reason = self.watch.tick(now)
            self.watch.forget_idle(now)
        if reason is None:
            return None
        ok, text = self._stop_everything(now)
        self.stops_by_policy += 1
        self.note(f'STOP ({reason}): {text}')
        return reason

    # ------------------------------------------------------------------ page -> graph

    def handle(self, session: str, message: dict, now: float) -> Reply:
        """Act on one page message; return the reply."""
        kind = str(message.get('type'))
        handler = {
            'stop': self._stop, 'arm_request': self._arm_request,
            'arm_confirm': self._arm_confirm, 'disarm': self._disarm,
            'reference': self._reference, 'identification_start': self._identification,
            'record': self._record, 'profile_load': self._profile_load,
            'profile_start': self._profile_action, 'profile_pause': self._profile_action,
            'profile_stop': self._profile_action,
        }.get(kind)
        if handler is None:
            return Reply(False, f'unknown message type {kind!r}')
        return handler(session, message, now)

    def _stop(self, session: str, message: dict, now: float) -> Reply:
        ok, text = self._stop_everything(now)
        self.note(f'STOP from the page: {text}')
        return Reply(ok, text)

    def _stop_everything(self, now: float) -> tuple[bool, str]:
        """Call stim/stop first, then stop a profile if the reference_profile node runs."""
        with self._lock:
            self._stops += 1
        ok, text = self.backend.stop()
        with self._lock:
            profile_node = self.profiles.present(now)
        if profile_node:
            done, said = self.backend.profile('stop')
            text += f'; profile: {said}' if done else f'; profile NOT stopped: {said}'
        return ok, text

    def arm_description(self) -> str:
        """Say what arming does, with the subject's limits."""
        with self._lock:
            subject = dict(self.subject)
            limit = self.angle_max_deg
        pw = subject.get('stimulation.pw_max_us', '?')
        amp = subject.get('stimulation.amplitude_ma', '?')
        who = subject.get('subject.id', 'unknown subject')
        bound = f'{limit:g}' if limit is not None else '?'
        return (f'Arm the stimulator for {who}: the controller may then deliver up to {pw} us '
                f'at {amp} mA to follow wrist/reference (0 to {bound} deg). STOP (Space, '
                'Escape) ends it at any time.')

    def _arm_request(self, session: str, message: dict, now: float) -> Reply:
        with self._lock:
            code = self.confirm.request(session, now)
        return Reply(True, self.arm_description(), (('code', code),))

    def _arm_confirm(self, session: str, message: dict, now: float) -> Reply:
        with self._lock:
            ok, why = self.confirm.confirm(session, message.get('code'), now)
        if not ok:
            return Reply(False, f'not armed: {why}')
        with self._lock:
            stops = self._stops
        started = self.clock()
        outcome = arm_retrying(lambda: self.backend.arm(True), self.no_writer, self.clock,
                               self.sleep, cancelled=lambda: self._stops != stops)
        ok, text = outcome.ok, outcome.message
        if ok and self._stops != stops:  # a STOP came while the arm call was under way
            _, said = self.backend.stop()
            ok, text = False, f'not armed: STOP was pressed while arming; stopped again: {said}'
        elif outcome.tries > 1:
            text += (f' (after {outcome.tries} tries: the bridge waited for a live writer)' if ok
                     else f' (retried for {outcome.tries} tries)')
        if ok:
            with self._lock:  # now, plus the time the retries took
                self.watch.armed_by(session, now + max(0.0, self.clock() - started))
        self.note(f'arm: {text}')
        return Reply(ok, text)

    def _disarm(self, session: str, message: dict, now: float) -> Reply:
        ok, text = self.backend.arm(False)
        self.note(f'disarm: {text}')
        return Reply(ok, text)

    def _reference(self, session: str, message: dict, now: float) -> Reply:
        with self._lock:
            decision = check_reference(message.get('value'), self.angle_max_deg)
            blocked = self.profiles.reference_block(now)
        if blocked:
            return Reply(False, f'not sent: {blocked}')
        if not decision.ok:
            return Reply(False, f'not sent: {decision.reason}')
        self.backend.reference(decision.value_deg)
        self.note(f'reference {decision.value_deg:g} deg sent')
        return Reply(True, f'wrist/reference {decision.value_deg:g} deg sent')

    def _identification(self, session: str, message: dict, now: float) -> Reply:
        ok, text = self.backend.start_identification()
        self.note(f'identification/start: {text}')
        return Reply(ok, text)

    def _record(self, session: str, message: dict, now: float) -> Reply:
        on = message.get('on')
        if not isinstance(on, bool):
            return Reply(False, f'record: on={on!r} is not true or false')
        ok, text = self.backend.record(on)
        self.note(f'record {"on" if on else "off"}: {text}')
        return Reply(ok, text)

    def _profile_load(self, session: str, message: dict, now: float) -> Reply:
        ready, why = ready_profile(message.get('name'))
        if ready is None:
            return Reply(False, f'not loaded: {why}')
        with self._lock:
            why = self.profiles.actions(now, self.armed)['load']
        if why:
            return Reply(False, f'not loaded: {why}')
        ok, reason = self.backend.load_profile(ready.text())
        text = (f'loaded {ready.name}: {ready.title}' if ok
                else f'not loaded: reference_profile refused it: {reason}')
        self.note(f'profile {text}')
        return Reply(ok, text)

    def _profile_action(self, session: str, message: dict, now: float) -> Reply:
        action = str(message['type']).removeprefix('profile_')
        with self._lock:
            why = self.profiles.actions(now, self.armed)[action]
        if why:
            return Reply(False, f'not sent: {why}')
        ok, text = self.backend.profile(action)
        self.note(f'reference_profile/{action}: {text}')
        return Reply(ok, text)

    # ------------------------------------------------------------------ console -> page

    def config(self) -> dict:
        """Return the page's configuration: limit, presets, window (s)."""
        with self._lock:
            limit = self.angle_max_deg
        return {'angle_max_deg': limit, 'presets': preset_steps(limit), 'window_s': WINDOW_S,
                'stop_on_disconnect': self.watch.enabled,
                'disconnect_timeout_s': self.watch.timeout_s,
                'profiles': self._ready}

    def update(self, cursor: dict[str, int], now: float, wall: float) -> dict:
        """
        Return the next update for a page and advance its ``cursor`` (seq per series).

        :param now: host monotonic time (s), for ages.
        :param wall: host wall time (s), the series' clock.
        """
        with self._lock:
            series = {}
            for name, log in self.series.items():
                points = log.after(cursor.get(name, 0))
                if len(points) > MAX_POINTS_PER_UPDATE:
                    points = points[-MAX_POINTS_PER_UPDATE:]
                series[name] = [[round(t, 4), round(v, 3)] for t, v in points]
                cursor[name] = log.seq
            return {
                'type': 'update', 't': round(wall, 4), 'series': series,
                'angle_stamp': None if math.isnan(self.angle_stamp) else self.angle_stamp,
                'summary': link_summary(self.board, self.armed, now),
                'armed': self.armed, 'nodes': self.board.rows(now),
                'subject': self.subject, 'angle_max_deg': self.angle_max_deg,
                'presets': preset_steps(self.angle_max_deg),
                'identification': self._identification_view(now),
                'recording': self._recording_view(now),
                'profile': self.profiles.view(now, self.armed),
                'owner_present': self._owner_view(now), 'log': self.log[-8:],
            }

    def _owner_view(self, now: float) -> dict:
        owner = self.watch.owner
        return {'armed_by_page': owner is not None,
                'policy': self.watch.enabled, 'timeout_s': self.watch.timeout_s}

    def _identification_view(self, now: float) -> dict | None:
        status = self.board.get('identification')
        if status is None:
            return None
        view = dict(status.values)
        view.update({'level': status.level, 'message': status.message,
                     'age_s': round(now - status.received, 1)})
        key = (view.get('result_yaml', ''), view.get('fit_report', ''))
        if key[0]:
            if self._fit is None or self._fit[0] != key:
                self._fit = (key, self._draw_fit(*key))  # once per finished fit
            view['fit'] = self._fit[1]
        return view

    def _recording_view(self, now: float) -> dict:
        own = {'console_recording': self.own_recording}
        status = self.board.get('recorder')
        if status is None or now - status.received > self.board.stale_s:
            return {'on': False, 'message': 'no recorder on the graph (or no status for '
                                            f'{self.board.stale_s:g} s)', **own}
        return {'on': status.level == 'OK', 'message': status.message, **status.values, **own}
