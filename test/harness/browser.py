# Copyright 2026 The wrist_fes authors
# SPDX-License-Identifier: Apache-2.0
"""
A headless Chromium from the distribution's packages, driven by Selenium.

``/usr/bin/chromium`` and its ``/usr/bin/chromedriver`` (Debian's ``chromium`` and
``chromium-driver``, installed by ``.ci/env``); Selenium is given the driver's path,
so no browser or driver is ever downloaded. Each :class:`Browser` has a fresh profile
and the flags a closed network needs.
"""

from pathlib import Path
import shutil
import tempfile
import time

CHROMIUM = Path('/usr/bin/chromium')
CHROMEDRIVER = Path('/usr/bin/chromedriver')
CHROMIUM_FLAGS = ('--headless', '--no-sandbox', '--disable-gpu', '--disable-quic',
                  '--no-first-run', '--disable-background-networking',
                  '--disable-component-update', '--disable-sync', '--window-size=1280,1300')


def chromium_missing() -> str | None:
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
        try:
            self.driver = webdriver.Chrome(service=self.service, options=options)
        except BaseException:
            shutil.rmtree(self.profile, ignore_errors=True)
            raise
        self.driver.set_page_load_timeout(30)

    def stats(self) -> dict:
        """Return the console page's ``window.consoleStats`` ({} before the page runs)."""
        return self.driver.execute_script('return window.consoleStats || {};')

    def element(self, element_id: str):
        """Return an element by id."""
        from selenium.webdriver.common.by import By
        return self.driver.find_element(By.ID, element_id)

    def text(self, element_id: str) -> str:
        """Return the visible text of an element."""
        return self.element(element_id).text

    def press(self, key: str) -> float:
        """Press a key on the page (Keys.SPACE, Keys.ESCAPE); return the host time before it."""
        from selenium.webdriver.common.action_chains import ActionChains
        chain = ActionChains(self.driver).send_keys(key)
        before = time.monotonic()
        chain.perform()
        return before

    def severe_logs(self) -> list:
        """Return the page's console messages of level SEVERE."""
        return [e for e in self.driver.get_log('browser') if e.get('level') == 'SEVERE']

    def browser_pids(self) -> list[int]:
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
