"""The browser for the report and viewer tests (see tests/_browser.py)."""

import pytest
from _browser import Browser, wait_for_chromium


@pytest.fixture(scope="session")
def chromium():
    path = wait_for_chromium()
    if path is None:
        pytest.skip(
            "no Chromium: apt-get install chromium (the suite installs it when run as root)"
        )
    return Browser(path)
