# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The console's browser rig, shared by test_console_browser.py and bench_console.py.

A headless Chromium from the distribution's packages (``/usr/bin/chromium`` and
its ``chromedriver``, installed by ``.ci/env``), driven by Selenium, against the
real graph on the virtual device: device, stim_bridge, angle_filter,
wiener_pid and the console node as separate processes. Host events (a key
press, a page closed) are placed on the device clock with the ARM round-trip
bounds of ``test_safety_graph.DeviceClock``, so a reaction is never
under-estimated.
"""

import math
from pathlib import Path
import re
import shutil
import sys
import tempfile
import time
from typing import Optional, Tuple

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))  # importlib mode: this folder
from test_safety_graph import DeviceClock, EventTail, S1, wait_until  # noqa: E402, F401, I100
from wrist_fes.nodes.operator import OperatorThread  # noqa: E402
from wrist_fes.sim import realtime  # noqa: E402
from wrist_fes.storage.subject import write_subject  # noqa: E402

CHROMIUM = Path('/usr/bin/chromium')
CHROMEDRIVER = Path('/usr/bin/chromedriver')
# The flags the closed network needs (no update, sync or background traffic).
CHROMIUM_FLAGS = ('--headless', '--no-sandbox', '--disable-gpu', '--disable-quic',
                  '--no-first-run', '--disable-background-networking',
                  '--disable-component-update', '--disable-sync', '--window-size=1280,1300')
URL_PATTERN = r'console: open (http://127\.0\.0\.1:(\d+)/\?token=([\w-]+))'
PULSE_US = 20_000


def chromium_missing() -> Optional[str]:
    """Return why the browser tests cannot run here, or None if they can."""
    for path in (CHROMIUM, CHROMEDRIVER):
        if not path.exists():
            return (f'{path} is missing: .ci/env installs it (apt-get install chromium '
                    'chromium-driver); it could not be installed on this machine')
    try:
        import selenium  # noqa: F401
    except ImportError:
        return 'selenium is not installed (requirements-dev.txt)'
    return None


class Browser:
    """One headless Chromium with a fresh profile, driven through chromedriver."""

    def __init__(self) -> None:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
        self.profile = tempfile.mkdtemp(prefix='wrist_fes_chromium_')
        options = webdriver.ChromeOptions()
        options.binary_location = str(CHROMIUM)
        for flag in (*CHROMIUM_FLAGS, f'--user-data-dir={self.profile}'):
            options.add_argument(flag)
        options.set_capability('goog:loggingPrefs', {'browser': 'ALL'})
        self.service = Service(str(CHROMEDRIVER))
        self.driver = webdriver.Chrome(service=self.service, options=options)
        self.driver.set_page_load_timeout(30)

    def stats(self) -> dict:
        """Return the page's window.consoleStats."""
        return self.driver.execute_script('return window.consoleStats || null;')

    def text(self, element_id: str) -> str:
        """Return the visible text of an element."""
        from selenium.webdriver.common.by import By
        return self.driver.find_element(By.ID, element_id).text

    def element(self, element_id: str):
        """Return an element by id."""
        from selenium.webdriver.common.by import By
        return self.driver.find_element(By.ID, element_id)

    def press(self, key: str) -> float:
        """Press a key on the page (Keys.SPACE, Keys.ESCAPE); return host time before it (s)."""
        from selenium.webdriver.common.action_chains import ActionChains
        chain = ActionChains(self.driver).send_keys(key)
        before = time.monotonic()
        chain.perform()
        return before

    def severe_logs(self) -> list:
        """Return the page's console messages of level SEVERE."""
        return [e for e in self.driver.get_log('browser') if e.get('level') == 'SEVERE']

    def browser_pids(self) -> list:
        """Return the process ids of chromedriver's Chromium (all its processes)."""
        import psutil
        driver = psutil.Process(self.service.process.pid)
        return [p.pid for p in driver.children(recursive=True)]

    def close(self) -> None:
        """End the browser and its driver; remove the profile."""
        try:
            self.driver.quit()
        finally:
            shutil.rmtree(self.profile, ignore_errors=True)


class ConsoleGraph:
    """The graph on the virtual device with the console node, and a test operator."""

    def __init__(self, procs, tmp_path: Path, console_args: Tuple[str, ...] = (),
                 controller: bool = True) -> None:
        self.procs = procs
        self.link = tmp_path / 'tty'
        self.subject = write_subject(tmp_path / 'subject.yaml', S1)
        self.angle_max_deg = float(S1['safety.angle_max_deg'])
        self.log = EventTail(tmp_path / 'events.jsonl')
        self.clock = DeviceClock()
        self.device = procs.start('vdev', ['wrist-fes', 'virtual-device', '--link',
                                           str(self.link), '--events', str(self.log.path)])
        self.device.wait_for('virtual device ready')
        params = ['--ros-args', '--params-file', str(self.subject)]
        self.bridge = procs.start('bridge', ['stim_bridge', *params, '-p',
                                             f'port:={self.link}'])
        self.filter = procs.start('filter', ['angle_filter', *params,
                                             '-p', 'calibration_s:=0.5'])
        self.controller = procs.start('wiener_pid', ['wiener_pid', *params]) \
            if controller else None
        self.console = procs.start('console', ['console', *params, '-p', 'port:=0',
                                               *console_args])
        match = self.console.wait_for(URL_PATTERN, 30)
        self.url, self.port, self.token = match.group(1), int(match.group(2)), match.group(3)
        self.base = f'http://127.0.0.1:{self.port}'
        self.bridge.wait_for('configure: ok', 30)
        self.op = OperatorThread('console_test_operator')
        self.node = self.op.node
        assert self.node.wait_for_bridge(30), 'stim/arm and stim/stop never appeared'
        assert self.node.wait_for_angle(30), 'no wrist/angle'
        if self.controller is not None:
            self.controller.wait_for('wiener_pid for', 30)
        for _ in range(3):
            self.calibrate_clock()

    def close(self) -> None:
        """Destroy the operator node (the processes end with the procs fixture)."""
        self.op.close()

    def calibrate_clock(self) -> None:
        """Narrow the device clock offset with one disarm round trip (stim/arm false)."""
        count = len(self.log.commands('ARM'))
        before = time.monotonic()
        self.node.arm(False)
        after = time.monotonic()
        wait_until(lambda: len(self.log.commands('ARM')) > count, 3, 'the ARM in the log')
        self.clock.add(int(self.log.commands('ARM')[count]['t_us']), before, after)

    def stimulating(self, since_us: int = 0) -> bool:
        """Return True if the last 0.5 s of pulses after ``since_us`` were all above 0 us."""
        t, pw = self.log.pulses()
        keep = t > since_us
        t, pw = t[keep], pw[keep]
        if t.size < 30 or not self.log.armed():
            return False
        return bool(np.all(pw[t >= t[-1] - 500_000] > 0))

    def true_angle_deg(self) -> float:
        """Return the device's newest true angle (deg)."""
        samples = self.log.update().get('sample', [])
        return float(samples[-1]['true_angle_deg']) if samples else math.nan

    def reaction_us(self, after_us: int, observe_us: int = 300_000) -> int:
        """
        Return the delay (us) from device time ``after_us`` to the first 0 us pulse.

        Asserts stimulation ran just before and stayed at 0 us for ``observe_us`` after.
        """
        def delay() -> Optional[int]:
            t, pw = self.log.pulses()
            return realtime.time_to_zero_us(t, pw, after_us)
        wait_until(lambda: delay() is not None, 10, f'0 us after device time {after_us} us')
        reaction = delay()
        self.log.wait_past(after_us + reaction + observe_us)
        t, pw = self.log.pulses()
        before = pw[(t < after_us) & (t >= after_us - 3 * PULSE_US)]
        assert before.size and np.all(before > 0), f'not stimulating before: {before}'
        later = pw[t >= after_us + reaction]
        assert np.all(later == 0), f'stimulation resumed after 0: {later[later > 0][:5]}'
        return reaction


def open_console(browser: Browser, graph: ConsoleGraph, timeout: float = 30.0) -> None:
    """Open the console's URL and wait until the page is connected and drawing."""
    browser.driver.get(graph.url)
    wait_until(lambda: (browser.stats() or {}).get('draws', 0) >= 3, timeout,
               'the page to connect and draw')


def arm_from_page(browser: Browser, timeout: float = 10.0) -> str:
    """Click ARM, check the confirm step shows what it will do, confirm; return that text."""
    browser.element('arm').click()
    wait_until(lambda: browser.element('confirm').is_displayed(), timeout, 'the confirm step')
    text = browser.text('confirm_text')
    browser.element('confirm_yes').click()
    return text


def type_reference(browser: Browser, value: str) -> None:
    """Type a reference into the number field and press Enter."""
    from selenium.webdriver.common.keys import Keys
    field = browser.element('ref_value')
    field.clear()
    field.send_keys(value)
    field.send_keys(Keys.ENTER)


def console_url_parts(text: str) -> re.Match:
    """Return the URL match of a console log."""
    match = re.search(URL_PATTERN, text)
    assert match, 'no console URL in the log'
    return match
