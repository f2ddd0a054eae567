"""Headless Chromium for the report and viewer tests.

The browser is Debian's ``chromium`` package: when ``/usr/bin/chromium`` is missing and
the tests run as root with ``apt-get``, the first browser test installs it (about a
minute); otherwise those tests are skipped, saying why. ``RBX_TEST_NO_BROWSER_INSTALL=1``
turns the install off.
"""

import os
import shutil
import subprocess

import pytest
from _browser import Browser


def _find_chromium():
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


@pytest.fixture(scope="session")
def chromium():
    path = _find_chromium()
    if path is None and os.environ.get("RBX_TEST_NO_BROWSER_INSTALL") != "1":
        if os.geteuid() == 0 and shutil.which("apt-get"):
            env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
            subprocess.run(
                ["apt-get", "install", "-y", "-q", "chromium"],
                env=env,
                capture_output=True,
                timeout=900,
            )
            path = _find_chromium()
    if path is None:
        pytest.skip("no Chromium (apt-get install chromium, or run the tests as root)")
    return Browser(path)
