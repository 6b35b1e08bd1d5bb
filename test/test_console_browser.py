# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The operator console in a real browser, against the real graph on the virtual device.

Headless Chromium (Debian's package, installed by ``.ci/env``) driven by Selenium;
every reaction is judged from the virtual device's event log on the device clock
(see ``harness.console``). Set ``WRIST_FES_UPDATE_SCREENSHOTS=1`` to copy the
screenshots these tests take into ``docs/console/`` (shown in docs/console.md).
"""

import http.server
import json
import os
from pathlib import Path
import shutil
import socket
import threading
import time
import urllib.error
import urllib.request

from harness.browser import Browser, chromium_missing
from harness.console import (arm_from_page, ConsoleRig, load_profile, open_console,
                             profile_view, type_reference)
from harness.rig import S1_STEADY, TRACKING_CONTROL
from harness.waiting import wait_until
import numpy as np
import pytest
from std_msgs.msg import Float64

pytestmark = [pytest.mark.ros, pytest.mark.skipif(chromium_missing() is not None,
                                                  reason=chromium_missing() or '')]
REPO = Path(__file__).resolve().parents[1]
SHOTS = REPO / 'docs' / 'console'
STOP_BOUND_US = 150_000  # issue: 0 us at the device within 150 ms of the key press
PAGE_LOST_BOUND_US = 1_000_000 + 150_000  # 1 s allowed absence, then the same 150 ms
REFERENCE_DEG = 30.0
PROFILE_LIMIT_DEG = 35.0  # reference_profile's own limit here: it clamps the sine (18 to 42)
SINE_FROM_S = 7.0  # profile time after the lead-in (3 s) and the sine's first period (4 s)
FOLLOW_WINDOW_S = 8.0  # two periods of the 0.25 Hz sine


def _shot(browser: Browser, tmp_path: Path, name: str) -> None:
    path = tmp_path / f'{name}.png'
    browser.driver.save_screenshot(str(path))
    if os.environ.get('WRIST_FES_UPDATE_SCREENSHOTS') == '1':
        SHOTS.mkdir(parents=True, exist_ok=True)
        shutil.copyfile(path, SHOTS / f'{name}.png')


@pytest.fixture
def console_graph(procs, tmp_path):
    """Yield a ConsoleRig; its operator node is closed afterwards."""
    graph = ConsoleRig(procs, tmp_path)
    try:
        yield graph
    finally:
        graph.close()


@pytest.fixture
def browser():
    """Yield a headless Chromium; it is ended afterwards."""
    made = Browser()
    try:
        yield made
    finally:
        made.close()


def _stimulate_from_page(browser: Browser, graph: ConsoleRig, timeout: float = 90.0) -> int:
    """
    Arm from the page, type the reference, wait for steady stimulation; return the arm time.

    A loaded machine can stall the loop until a guard or the device watchdog trips
    (which is correct); then this arms and types again, as an operator would.
    """
    deadline = time.monotonic() + timeout
    attempts = 0
    while time.monotonic() < deadline:
        attempts += 1
        count = len(graph.log.commands('ARM'))
        replies = len(browser.stats().get('replies', []))
        text = arm_from_page(browser)
        assert 'up to' in text and 'STOP' in text, f'the confirm step does not say what: {text!r}'

        def refused() -> list:
            return [r for r in browser.stats().get('replies', [])[replies:] if not r['ok']]
        wait_until(lambda: len(graph.log.commands('ARM')) > count or refused(), 10,
                   'an ARM from the page or the reason it was refused')
        if len(graph.log.commands('ARM')) <= count:  # e.g. the bridge was reconfiguring
            time.sleep(0.5)  # an operator's pace
            continue
        arm_us = int(graph.log.commands('ARM')[-1]['t_us'])
        type_reference(browser, f'{REFERENCE_DEG:g}')
        attempt_end = min(deadline, time.monotonic() + 20.0)
        while time.monotonic() < attempt_end and graph.log.armed():
            if graph.stimulating(arm_us) and abs(graph.true_angle_deg() - REFERENCE_DEG) < 5.0:
                return arm_us
            time.sleep(0.05)
        browser.element('disarm').click()
        time.sleep(0.5)  # an operator's pace, not a tight loop of arm requests
    raise AssertionError(f'no steady stimulation near {REFERENCE_DEG} deg within {timeout} s '
                         f'({attempts} attempts)')


def test_page_loads_plots_at_20_hz_and_shows_the_state(console_graph, browser, tmp_path):
    graph = console_graph
    open_console(browser, graph)
    first = browser.stats()
    start = time.monotonic()
    wait_until(lambda: time.monotonic() - start > 3.0, 5, '3 s of page updates')
    last = browser.stats()
    elapsed = time.monotonic() - start
    update_hz = (last['updates'] - first['updates']) / elapsed
    draw_hz = (last['draws'] - first['draws']) / elapsed
    assert update_hz >= 20.0, f'{update_hz:.1f} updates/s (needed >= 20)'
    assert draw_hz >= 20.0, f'{draw_hz:.1f} draws/s (needed >= 20)'
    wait_until(lambda: browser.text('link') == 'link up', 10, 'link up on the page')
    assert browser.text('state') == 'DISARMED'
    assert browser.text('imu_rate').endswith('Hz')
    limit = browser.driver.execute_script('return document.getElementById("ref_value").max')
    assert float(limit) == pytest.approx(graph.angle_max_deg)
    nodes = browser.text('nodes')
    assert 'stim_bridge' in nodes and 'angle_filter' in nodes and 'wiener_pid' in nodes
    assert 'subject.id' in browser.text('subject')
    writers = [i.node_name for i in graph.node.get_publishers_info_by_topic('stim/pulse_width')]
    assert writers == ['wiener_pid'], f'stim/pulse_width publishers: {writers}'
    references = {i.node_name for i in graph.node.get_publishers_info_by_topic('wrist/reference')}
    assert 'console' in references
    assert browser.severe_logs() == []
    _shot(browser, tmp_path, 'console_idle')
    # Recording on and off from the page: the console's own recorder writes a bag.
    browser.element('record').click()
    wait_until(lambda: browser.text('recording').startswith('ON:'), 20, 'recording ON')
    assert str(graph.runs / 'console_') in browser.text('recording')
    assert browser.text('record') == 'Stop recording'
    browser.element('record').click()
    wait_until(lambda: 'recording stopped (exit 0)' in browser.text('record_msg'), 20,
               'the recorder stopped')
    bags = sorted(graph.runs.glob('console_*'))
    assert len(bags) == 1 and (bags[0] / 'metadata.yaml').is_file(), bags
    wait_until(lambda: browser.text('record') == 'Start recording', 5, 'the button back')


def test_typed_reference_moves_the_wrist_and_space_stops_within_150_ms(
        console_graph, browser, tmp_path):
    from selenium.webdriver.common.keys import Keys
    graph = console_graph
    open_console(browser, graph)
    _stimulate_from_page(browser, graph)
    wait_until(lambda: browser.text('state') == 'ARMED', 5, 'ARMED on the page')
    held = time.monotonic()
    wait_until(lambda: time.monotonic() - held > 4.0 or not graph.stimulating(), 6,
               'a few seconds of the hold on the plot')
    _shot(browser, tmp_path, 'console_tracking')
    # A bad value is refused with the reason and never sent.
    seen = []
    graph.node.create_subscription(Float64, 'wrist/reference', lambda m: seen.append(m.data),
                                   10)
    type_reference(browser, '99')
    wait_until(lambda: 'not sent' in browser.text('ref_msg'), 5, 'the refusal on the page')
    assert 'safety.angle_max_deg' in browser.text('ref_msg')
    if not graph.stimulating():  # a stall under load may have tripped a guard meanwhile
        _stimulate_from_page(browser, graph)
    pressed = browser.press(Keys.SPACE)
    graph.log.update()
    reaction = graph.reaction_us(graph.clock.earliest(pressed))
    assert reaction <= STOP_BOUND_US, f'0 us {reaction / 1000:.1f} ms after the key press'
    assert all(v <= graph.angle_max_deg for v in seen), f'a reference above the limit: {seen}'
    wait_until(lambda: 'ESTOP' in browser.text('cause') or browser.text('state') == 'FAULT',
               5, 'the stop shown on the page')
    _shot(browser, tmp_path, 'console_stopped')


def test_closing_the_page_while_stimulating_stops_it(console_graph, browser, tmp_path):
    graph = console_graph
    open_console(browser, graph)
    _stimulate_from_page(browser, graph)
    closed = time.monotonic()
    browser.driver.close()  # the only window: the page and its WebSocket go away
    reaction = graph.reaction_us(graph.clock.earliest(closed))
    assert reaction <= PAGE_LOST_BOUND_US, f'0 us {reaction / 1000:.0f} ms after the close'
    # The absence counts from the page's last sign of life (a pong), which may come a little
    # before the close; the console must have waited out more than the allowed 1 s of it.
    gone = graph.console.wait_for(r'lost its connection for ([\d.]+) s \(limit 1 s\)', 5)
    assert float(gone.group(1)) > 1.0, gone.group(0)


def _http(url: str, headers: dict, method: str = 'GET', body: bytes = b'') -> int:
    request = urllib.request.Request(url, data=body or None, headers=headers, method=method)
    try:
        with urllib.request.urlopen(request, timeout=5) as response:
            return response.status
    except urllib.error.HTTPError as err:
        return err.code


def _websocket_status(port: int, target: str, origin: str | None) -> int:
    lines = [f'GET {target} HTTP/1.1', f'Host: 127.0.0.1:{port}', 'Upgrade: websocket',
             'Connection: Upgrade', 'Sec-WebSocket-Key: dGhlIHNhbXBsZSBub25jZQ==',
             'Sec-WebSocket-Version: 13']
    if origin is not None:
        lines.append(f'Origin: {origin}')
    with socket.create_connection(('127.0.0.1', port), timeout=5) as sock:
        sock.sendall(('\r\n'.join(lines) + '\r\n\r\n').encode())
        return int(sock.recv(1024).split(b' ')[1])


class _ForeignPage(http.server.BaseHTTPRequestHandler):
    """Another web page (another port = another origin) that tries to arm the stimulator."""

    script = ''

    def do_GET(self) -> None:  # noqa: N802 - the base class's name
        body = f'<html><body><script>{self.script}</script></body></html>'.encode()
        self.send_response(200)
        self.send_header('Content-Type', 'text/html')
        self.send_header('Content-Length', str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, format, *args) -> None:  # noqa: A002 - the base's name
        pass


def test_requests_without_token_or_from_a_foreign_origin_are_refused(
        console_graph, browser, tmp_path):
    graph = console_graph
    own = f'http://127.0.0.1:{graph.port}'
    token = f'token={graph.token}'
    assert _http(f'{graph.base}/', {}) == 401
    assert _http(f'{graph.base}/api/state', {}) == 401
    assert _http(f'{graph.base}/?token=wrong-token-000000000', {}) == 403
    assert _http(f'{graph.base}/?{token}', {}) == 200
    assert _http(f'{graph.base}/?{token}', {'Origin': 'http://evil.example'}) == 403
    assert _http(f'{graph.base}/api/stop', {}, 'POST', b'{}') == 401
    assert _http(f'{graph.base}/api/arm_request?{token}', {'Origin': 'http://evil.example'},
                 'POST', b'{}') == 403
    assert _http(f'{graph.base}/?{token}', {'Host': 'rebound.example:80'}) == 403
    assert _websocket_status(graph.port, f'/ws?{token}', own) == 101
    assert _websocket_status(graph.port, f'/ws?{token}', 'http://127.0.0.1:1') == 403
    assert _websocket_status(graph.port, f'/ws?{token}', None) == 403
    assert _websocket_status(graph.port, '/ws', own) == 401
    # In the browser: the page without the token, then a foreign page that knows the token.
    browser.driver.get(f'{graph.base}/')
    assert 'no token' in browser.driver.find_element('tag name', 'body').text
    _ForeignPage.script = f"""
      window.result = {{ws: 'pending', post: 'pending'}};
      const ws = new WebSocket('ws://127.0.0.1:{graph.port}/ws?{token}');
      ws.onopen = () => {{ window.result.ws = 'open';
                          ws.send(JSON.stringify({{type: 'arm_request', id: 1}})); }};
      ws.onerror = () => {{ window.result.ws = 'refused'; }};
      fetch('http://127.0.0.1:{graph.port}/api/arm_request?{token}',
            {{method: 'POST', body: '{{}}', mode: 'no-cors'}})
        .then(() => {{ window.result.post = 'sent'; }})
        .catch(() => {{ window.result.post = 'failed'; }});
    """
    foreign = http.server.ThreadingHTTPServer(('127.0.0.1', 0), _ForeignPage)
    threading.Thread(target=foreign.serve_forever, daemon=True).start()
    try:
        browser.driver.get(f'http://127.0.0.1:{foreign.server_address[1]}/')
        wait_until(lambda: 'pending' not in json.dumps(
            browser.driver.execute_script('return window.result')), 10, 'the foreign page')
        result = browser.driver.execute_script('return window.result')
    finally:
        foreign.shutdown()
        foreign.server_close()
    assert result['ws'] == 'refused', result
    text = graph.console.output()
    assert 'refused GET /ws: 403 foreign Origin' in text
    assert 'refused POST /api/arm_request: 403 foreign Origin' in text
    assert not graph.log.armed() and not [
        e for e in graph.log.commands('ARM') if e['value'] == 1], 'something armed the device'


def test_identification_started_from_the_page_shows_progress_result_and_figure(
        procs, browser, tmp_path):
    graph = ConsoleRig(procs, tmp_path, controller=False)
    try:
        args = ['identification', '--ros-args', '--params-file', str(graph.subject),
                '-p', 'autostart:=false', '-p', 'trials:=2',
                '-p', 'rest_s:=1.0', '-p', 'peak_us:=250.0', '-p', 'step_us:=5.0',
                '-p', 'baseline_s:=0.5', '-p', 'min_free_mb:=1', '-p', 'subject_id:=K9',
                '-p', f'output_dir:={tmp_path / "identification"}',
                '-p', 'exit_when_done:=false', '-p', 'excitation_trials:=0']
        open_console(browser, graph)
        for _ in range(3):  # a stall under load can trip a watchdog mid-ramp
            ident = procs.start('identification', args)
            ident.wait_for('call identification/start to begin', 30)
            wait_until(lambda: 'waiting for identification/start'
                       in browser.text('ident_phase'), 10, 'the waiting session on the page')
            browser.driver.execute_script('document.getElementById("ident_msg").textContent = ""')
            browser.element('ident_start').click()
            wait_until(lambda: 'session started' in browser.text('ident_msg'), 10,
                       'the start reply')
            wait_until(lambda: browser.text('ident_trial') == '2 of 2'
                       or 'ABORTED' in ident.output(), 30, 'trial 2 of 2')
            if 'ABORTED' not in ident.output():
                _shot(browser, tmp_path, 'console_identification')
                wait_until(lambda: '% best fit' in browser.text('ident_result')
                           or 'ABORTED' in ident.output(), 90, 'the fit result')
            if 'ABORTED' not in ident.output():
                break
            ident.wait_exit(20)
        assert 'ABORTED' not in ident.output(), f'3 sessions aborted:\n{ident.output()[-2000:]}'
        wait_until(lambda: browser.element('fit_box').is_displayed()
                   and '(kept)' in browser.text('fit_table'), 20, 'the fit figure and table')
        assert 'K9' in browser.text('fit_title')
        painted = browser.driver.execute_script(
            'const c = document.getElementById("fit_plot");'
            'const d = c.getContext("2d").getImageData(0, 0, c.width, c.height).data;'
            'let n = 0; for (let i = 0; i < d.length; i += 4)'
            ' if (d[i] === 124 && d[i + 1] === 58 && d[i + 2] === 237) n++; return n;')
        assert painted > 100, f'the static curve was not drawn ({painted} curve pixels)'
        browser.driver.execute_script('document.getElementById("fit_box").scrollIntoView()')
        _shot(browser, tmp_path, 'console_identification_done')
        # A second start is refused with the node's reason, shown on the page.
        browser.driver.execute_script('window.scrollTo(0, 0)')
        browser.element('ident_start').click()
        wait_until(lambda: 'no new session' in browser.text('ident_msg'), 10, 'the refusal')
    finally:
        graph.close()


def _arm_for_profile(browser: Browser, graph: ConsoleRig, timeout: float = 60.0) -> int:
    """Arm through the confirm step, again after a refusal as an operator would; return its us."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        def arms() -> list:
            return [e for e in graph.log.commands('ARM') if e['value'] == 1]
        count = len(arms())
        replies = len(browser.stats().get('replies', []))
        arm_from_page(browser)
        wait_until(lambda: len(arms()) > count or any(
            not r['ok'] for r in browser.stats().get('replies', [])[replies:]), 10,
            'an ARM from the page or the reason it was refused')
        if len(arms()) > count:
            return int(arms()[-1]['t_us'])
        time.sleep(0.5)  # an operator's pace
    raise AssertionError(f'the page could not arm within {timeout} s')


def _click_when_enabled(browser: Browser, element_id: str, timeout: float = 10.0) -> None:
    _wait_enabled(browser, element_id, timeout)
    browser.element(element_id).click()


def _wait_enabled(browser: Browser, element_id: str, timeout: float = 10.0) -> None:
    wait_until(lambda: browser.element(element_id).is_enabled(), timeout,
               f'{element_id} enabled')


def _start_profile(browser: Browser, graph: ConsoleRig, timeout: float = 60.0) -> None:
    """Arm and start the loaded profile; after a trip (the node pauses it) arm and resume."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if not graph.log.armed():
            _arm_for_profile(browser, graph)
        _click_when_enabled(browser, 'profile_start')
        wait_until(lambda: profile_view(browser).get('state') in ('running', 'paused'), 10,
                   'the profile running (or paused by a trip)')
        wait_until(lambda: profile_view(browser).get('state') == 'running'
                   or not graph.log.armed(), 10, 'running, or a trip')
        time.sleep(0.5)  # a trip right after the start shows here as paused and disarmed
        if profile_view(browser).get('state') == 'running' and graph.log.armed():
            return
    raise AssertionError(f'the profile did not run within {timeout} s')


def _follow_window(browser: Browser, graph: ConsoleRig, timeout: float = 90.0) -> float:
    """
    Wait for FOLLOW_WINDOW_S of the sine played without a trip; return the window's start.

    A stall under load can trip a guard or the device watchdog: the node then pauses the
    profile itself; this re-arms and resumes from the page, as an operator would.
    """
    deadline = time.monotonic() + timeout
    start = None
    while time.monotonic() < deadline:
        view = profile_view(browser)
        if view.get('state') == 'paused' and not graph.log.armed():
            _arm_for_profile(browser, graph)
            _click_when_enabled(browser, 'profile_start')
            start = None
        elif view.get('state') == 'running' and view.get('elapsed_s', 0.0) >= SINE_FROM_S:
            start = time.monotonic() if start is None else start
            if time.monotonic() - start >= FOLLOW_WINDOW_S:
                return start
        assert view.get('state') in ('running', 'paused'), f'the profile ended: {view}'
        time.sleep(0.1)
    raise AssertionError(f'no {FOLLOW_WINDOW_S} s of the sine without a trip in {timeout} s')


def _tracking_error_deg(angles: list, references: list) -> tuple[float, float]:
    """Return the RMS of angle - reference (deg) at the best lag in 0 to 1 s, and that lag (s)."""
    t_ref = np.array([t for t, _ in references])
    v_ref = np.array([v for _, v in references])
    t_ang = np.array([t for t, _ in angles])
    v_ang = np.array([v for _, v in angles])
    best = min((float(np.sqrt(np.mean((v_ang - np.interp(t_ang - lag, t_ref, v_ref)) ** 2))),
                lag) for lag in np.arange(0.0, 1.001, 0.05))
    return best


def test_a_profile_from_the_page_plays_follows_pauses_and_stop_ends_it(procs, browser,
                                                                       tmp_path):
    from selenium.webdriver.common.keys import Keys
    # The tuned plain PID alone (no session feedforward) follows the 0.25 Hz sine on this
    # graph with a lag of about 0.4 s (RMS about 1 deg at that lag).
    graph = ConsoleRig(procs, tmp_path, {**S1_STEADY, **TRACKING_CONTROL}, controller=False)
    try:
        graph.start('wiener_pid', extra=('-p', 'session.enabled:=false'))
        wait_until(lambda: graph.node.count_publishers('stim/pulse_width') == 1, 30,
                   'wiener_pid on stim/pulse_width')
        open_console(browser, graph)
        # Without the reference_profile node: the panel says so, its buttons are disabled.
        wait_until(lambda: 'not running' in browser.text('profile_status'), 10,
                   'the panel saying reference_profile is not running')
        for name in ('profile_load', 'profile_start', 'profile_pause', 'profile_stop'):
            assert not browser.element(name).is_enabled(), f'{name} enabled without the node'
        refs: list[tuple[float, float]] = []
        graph.node.create_subscription(Float64, 'wrist/reference', lambda m: refs.append(
            (time.monotonic(), m.data)), 100)
        node = procs.start('reference_profile', [
            'reference_profile', '--ros-args', '--params-file', str(graph.subject),
            '-p', f'safety.angle_max_deg:={PROFILE_LIMIT_DEG}'])
        node.wait_for('reference_profile: angle_max', 30)
        wait_until(lambda: profile_view(browser).get('present'), 10, 'the node on the page')
        assert 'no profile loaded' in browser.element('profile_start').get_attribute('title')
        # Load the sine: the node clamps it to its 35 deg and says so; the page shows it.
        _wait_enabled(browser, 'profile_load')
        load_profile(browser, 'sine')
        wait_until(lambda: 'clamped to [0, safety.angle_max_deg=35]'
                   in browser.text('profile_warning'), 10, "the node's clamp warning")
        assert 'loaded sine' in browser.text('profile_msg')

        assert browser.text('profile_loaded').startswith('sine (37 s, peak 35')
        assert 'arm first' in browser.element('profile_start').get_attribute('title')
        _start_profile(browser, graph)
        # The typed reference is off while the profile plays, and the console refuses it too.
        wait_until(lambda: not browser.element('ref_value').is_enabled(), 5, 'field disabled')
        assert 'would fight' in browser.text('ref_block')
        status = _http(f'{graph.base}/api/reference?token={graph.token}', {}, 'POST',
                       b'{"value": 20}')
        assert status == 409, f'a typed reference during the profile: HTTP {status}'
        # Progress advances; the wrist follows the sine (wrist/angle against wrist/reference).
        first = profile_view(browser)['elapsed_s']
        start = _follow_window(browser, graph)
        end = time.monotonic()
        view = profile_view(browser)
        assert view['elapsed_s'] > first + FOLLOW_WINDOW_S - 1.0, (first, view)
        assert f"of {view['duration_s']:.1f} s" in browser.text('profile_time')
        angles = [(t, a) for t, a in graph.node.angles_since(start) if t <= end]
        window = [(t, v) for t, v in refs if start - 1.5 <= t <= end]
        assert len(angles) > 100 * FOLLOW_WINDOW_S * 0.8, f'{len(angles)} angles'
        swing = max(v for _, v in window) - min(v for _, v in window)
        assert swing > 15.0, f'the reference swung {swing:.1f} deg'
        rms, lag = _tracking_error_deg(angles, window)
        reached = max(a for _, a in angles) - min(a for _, a in angles)
        assert rms < 3.0, f'wrist - reference RMS {rms:.2f} deg (best lag {lag:.2f} s)'
        assert reached > 0.7 * swing, f'the wrist swung {reached:.1f} of {swing:.1f} deg'
        _shot(browser, tmp_path, 'console_profile')
        # Pause: the profile's time and the reference hold; Start reads Resume.
        browser.element('profile_pause').click()
        wait_until(lambda: profile_view(browser).get('state') == 'paused', 5, 'paused')
        assert browser.text('profile_start') == 'Resume'
        held_at = profile_view(browser)['elapsed_s']
        paused = time.monotonic()
        time.sleep(1.5)
        assert profile_view(browser)['elapsed_s'] == held_at
        held = {round(v, 6) for t, v in refs if t > paused + 0.2}
        assert len(held) == 1, f'the reference moved while paused: {sorted(held)[:5]}'
        assert not browser.element('ref_value').is_enabled(), 'paused still blocks the field'
        # STOP (Space): 0 us at the device, the profile stopped, 0 deg, the field free again.
        pressed = browser.press(Keys.SPACE)
        graph.log.update()
        reaction = graph.reaction_us(graph.clock.earliest(pressed))
        assert reaction <= STOP_BOUND_US, f'0 us {reaction / 1000:.1f} ms after the key press'
        wait_until(lambda: profile_view(browser).get('state') == 'stopped', 5,
                   'the profile stopped')
        node.wait_for(r'stopped at [\d.]+ s: reference 0 deg', 5)
        graph.console.wait_for(r'reference_profile/stop from the console: stopped at', 5)
        wait_until(lambda: refs and refs[-1][1] == 0.0, 5, 'wrist/reference 0 deg')
        wait_until(lambda: browser.element('ref_value').is_enabled(), 5, 'the field back')
        assert browser.text('ref_block') == ''
        assert browser.severe_logs() == []
        _shot(browser, tmp_path, 'console_profile_stopped')
    finally:
        graph.close()
