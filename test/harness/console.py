# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
The graph with the operator console, and the page's gestures in a browser.

:class:`ConsoleRig` is a :class:`harness.rig.GraphRig` (virtual device, stim_bridge,
angle_filter, optionally wiener_pid, an operator node here) plus the ``console``
process on any free port; it knows the console's URL and token. The helpers drive
the page as an operator does: open it, arm through the confirm step, type a
reference. Used by ``test/test_console_browser.py`` and ``benchmarks/bench_console.py``.
"""

from pathlib import Path

from harness.browser import Browser
from harness.rig import GraphRig, S1_STEADY
from harness.waiting import wait_until
import numpy as np

from wrist_fes.cli.graph import Graph, Member

URL_PATTERN = r'console: open (http://127\.0\.0\.1:(\d+)/\?token=([\w-]+))'


class ConsoleRig(GraphRig):
    """
    The graph on the virtual device with the console node.

    :param console_args: extra ``--ros-args`` of the console (e.g. ``-p rate_hz:=20.0``).
    Other options as :class:`harness.rig.GraphRig`.
    """

    def __init__(self, graph: Graph, workdir: Path, values: dict | None = S1_STEADY, *,
                 console_args: tuple[str, ...] = (), **options) -> None:
        super().__init__(graph, workdir, values, **options)
        try:
            subject = [] if self.subject is None else ['--params-file', str(self.subject)]
            self.runs = workdir / 'runs'  # bags recorded from the page
            self.graph.start('console', ['console', '--ros-args', *subject, '-p', 'port:=0',
                                         '-p', f'record_dir:={self.runs}', *console_args])
            match = self.graph.wait_for('console', URL_PATTERN, 30)
        except BaseException:
            self.close()
            raise
        self.url, self.port, self.token = match.group(1), int(match.group(2)), match.group(3)
        self.base = f'http://127.0.0.1:{self.port}'
        self.angle_max_deg = None if values is None else float(values['safety.angle_max_deg'])

    @property
    def console(self) -> Member:
        """Return the console process."""
        return self.graph.members['console']

    def stimulating(self, since_us: int = 0) -> bool:
        """Return True if the last 0.5 s of pulses after ``since_us`` were all above 0 us."""
        t, pw = self.log.pulses()
        keep = t > since_us
        t, pw = t[keep], pw[keep]
        if t.size < 30 or not self.log.armed():
            return False
        return bool(np.all(pw[t >= t[-1] - 500_000] > 0))

    def true_angle_deg(self) -> float:
        """Return the device's newest true angle (deg; nan before the first sample)."""
        self.log.update()
        return self.log.sample_deg[-1] if self.log.sample_deg else float('nan')

    def reaction_us(self, after_us: int, observe_us: int = 300_000) -> int:
        """
        Return the delay (us) from device time ``after_us`` to the first 0 us pulse.

        Asserts stimulation ran just before and stayed at 0 us for ``observe_us`` after.
        """
        wait_until(lambda: self.zero_delay(after_us) is not None, 10,
                   f'0 us after device time {after_us} us')
        reaction = self.zero_delay(after_us)
        assert reaction is not None
        self.log.wait_past(after_us + reaction + observe_us)
        before = self.pulses_before(after_us)
        assert before.size and np.all(before > 0), f'not stimulating before: {before}'
        t, pw = self.log.pulses()
        later = pw[t >= after_us + reaction]
        assert np.all(later == 0), f'stimulation resumed after 0: {later[later > 0][:5]}'
        return reaction


def open_console(browser: Browser, rig: ConsoleRig, timeout: float = 30.0) -> None:
    """Open the console's URL and wait until the page is connected and drawing."""
    browser.driver.get(rig.url)
    wait_until(lambda: browser.stats().get('draws', 0) >= 3, timeout,
               'the page to connect and draw')


def arm_from_page(browser: Browser, timeout: float = 10.0) -> str:
    """Click ARM, check the confirm step shows, confirm; return what it said it would do."""
    browser.element('arm').click()
    wait_until(lambda: browser.element('confirm').is_displayed(), timeout, 'the confirm step')
    text = browser.text('confirm_text')
    browser.element('confirm_yes').click()
    return text


def load_profile(browser: Browser, name: str) -> None:
    """Choose a ready profile in the panel's list and press Load."""
    from selenium.webdriver.support.ui import Select
    Select(browser.element('profile_select')).select_by_value(name)
    browser.element('profile_load').click()


def profile_view(browser: Browser) -> dict:
    """Return the profile panel's newest update ({} before the first)."""
    return browser.stats().get('profile') or {}


def type_reference(browser: Browser, value: str) -> None:
    """Type a reference into the number field and press Enter."""
    from selenium.webdriver.common.keys import Keys
    field = browser.element('ref_value')
    field.clear()
    field.send_keys(value)
    field.send_keys(Keys.ENTER)
