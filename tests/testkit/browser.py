"""A real headless Chromium for the workbench tests: Debian's ``chromium`` driven by Selenium
through Debian's ``chromedriver`` (no browser or driver is ever downloaded), with the flags
this machine's closed network needs. Tests that need it skip with a clear message where the
browser is not installed (``make test`` installs it with apt-get as root)."""

from __future__ import annotations

import io
import os
import shutil
import tempfile
from pathlib import Path

import numpy as np
import pytest

from tests.testkit.timing import loaded_limit
from tests.testkit.waiting import wait_until

CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
                  "--disable-background-networking", "--disable-component-update", "--disable-sync",
                  "--disable-dev-shm-usage")
DESKTOP = (1280, 800)
PHONE = (390, 844)


def browser_paths() -> tuple[str, str]:
    """(chromium, chromedriver), or skip the test saying what is missing."""
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver = shutil.which("chromedriver")
    if not (chromium and driver):
        pytest.skip("Debian's chromium and chromium-driver are not installed (`make test` installs them "
                    "with apt-get when it runs as root): the workbench's browser tests are skipped")
    return chromium, driver


class Browser:
    """One headless Chromium; ``driver`` is the Selenium WebDriver."""

    def __init__(self) -> None:
        chromium, driver_path = browser_paths()
        webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed (the test extra)")
        from selenium.webdriver.chrome.service import Service

        os.environ.setdefault("SE_OFFLINE", "true")  # Selenium Manager must never download a driver
        self.profile = tempfile.mkdtemp(prefix="terrex-chromium-")
        options = webdriver.ChromeOptions()
        options.binary_location = chromium
        for flag in CHROMIUM_FLAGS:
            options.add_argument(flag)
        options.add_argument(f"--user-data-dir={self.profile}")
        options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        self.driver = webdriver.Chrome(options=options, service=Service(driver_path))
        self.driver.set_script_timeout(30)
        self.size(*DESKTOP)

    def size(self, width: int, height: int) -> None:
        """Emulate a viewport of width × height CSS pixels at device pixel ratio 1."""
        self.driver.execute_cdp_cmd("Emulation.setDeviceMetricsOverride", {
            "width": width, "height": height, "deviceScaleFactor": 1, "mobile": width < 600})

    def js(self, script: str, *args):
        return self.driver.execute_script(script, *args)

    def wait(self, condition, timeout_s: float = 30.0, what: str = "condition"):
        """Poll ``condition()`` until it is truthy; returns its value. ``timeout_s`` is the idle
        machine's hang guard, scaled by the load per core (tests.testkit.timing). The polls
        begin every 20 ms and slow to one every 0.5 s: each is a WebDriver request and a script
        in the page, 8-9 ms of CPU across the test, chromedriver and Chromium (200 polls, load
        32 on 2 cores), so polling every 50 ms, a minute's wait for a training job cost ~4 CPU-s;
        a state that must not be missed between polls is recorded by the page itself (the train
        job test's MutationObserver)."""
        return wait_until(condition, loaded_limit(timeout_s), what, interval_s=0.02, max_interval_s=0.5)

    def screenshot(self) -> np.ndarray:
        """The viewport as an RGB array [height, width, 3]."""
        from PIL import Image

        return np.asarray(Image.open(io.BytesIO(self.driver.get_screenshot_as_png())).convert("RGB"))

    def save(self, folder: str | None, name: str) -> None:
        """Save a screenshot as ``folder/name`` (nothing when no folder is given)."""
        if folder:
            Path(folder).mkdir(parents=True, exist_ok=True)
            self.driver.save_screenshot(str(Path(folder) / name))

    def script_errors(self) -> list[str]:
        """The page's script errors since the last call (failed requests, which the tests
        provoke and the page reports, are not counted)."""
        return [e["message"] for e in self.driver.get_log("browser")
                if e["level"] == "SEVERE" and e.get("source") != "network"]

    def quit(self) -> None:
        self.driver.quit()
        shutil.rmtree(self.profile, ignore_errors=True)
