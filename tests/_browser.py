"""Headless Chromium for the report and viewer tests: its installation, screenshots, the
DOM after scripts ran, console errors, and colour blobs in a screenshot.

The browser is Debian's ``chromium`` package. When it is missing and the suite runs as
root with ``apt-get``, the test session starts installing it at once, in the background
(:func:`start_install`, about a minute, overlapping the compile-bound tests), and the
browser tests wait for it (:func:`wait_for_chromium`); otherwise they are skipped,
saying why. ``RBX_TEST_NO_BROWSER_INSTALL=1`` turns the install off.
"""

import os
import shutil
import subprocess
import tempfile
import time

import numpy as np

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--hide-scrollbars",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--enable-logging=stderr",
    "--v=0",
)


_INSTALL_PID = "RBX_TEST_BROWSER_INSTALL_PID"


def find_chromium():
    """The path of a Chromium binary on PATH, or None."""
    for name in ("chromium", "chromium-browser", "google-chrome"):
        path = shutil.which(name)
        if path:
            return path
    return None


def start_install():
    """Start ``apt-get install chromium`` in the background when it is missing and can be
    installed here; its pid goes to the environment, which the test processes inherit."""
    if find_chromium() or os.environ.get("RBX_TEST_NO_BROWSER_INSTALL") == "1":
        return
    if os.geteuid() != 0 or not shutil.which("apt-get") or os.environ.get(_INSTALL_PID):
        return
    proc = subprocess.Popen(
        ["apt-get", "install", "-y", "-q", "chromium"],
        env={**os.environ, "DEBIAN_FRONTEND": "noninteractive"},
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    os.environ[_INSTALL_PID] = str(proc.pid)


def _running(pid: int) -> bool:
    try:
        with open(f"/proc/{pid}/stat") as f:
            return f.read().split(") ", 1)[1][0] != "Z"  # a finished, unreaped child
    except (OSError, IndexError):
        return False


def wait_for_chromium(timeout: float = 900.0):
    """Chromium's path once the background install (if any) is done, or None."""
    pid = int(os.environ.get(_INSTALL_PID, "0") or 0)
    deadline = time.monotonic() + timeout
    while pid and find_chromium() is None and _running(pid) and time.monotonic() < deadline:
        time.sleep(1.0)
    return find_chromium()


class Browser:
    """Headless Chromium: screenshots and the DOM after scripts ran, console on stderr."""

    def __init__(self, path):
        self.path = path

    def _run(self, url, *extra, size=(1000, 800), budget_ms=2000):
        with tempfile.TemporaryDirectory() as profile:
            cmd = [
                self.path,
                *CHROMIUM_FLAGS,
                f"--user-data-dir={profile}",
                f"--window-size={size[0]},{size[1]}",
                f"--virtual-time-budget={budget_ms}",
                *extra,
                url,
            ]
            out = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
        return out

    def screenshot(self, url, png, **kw):
        """RGB pixels ``(H, W, 3)`` in [0, 1] of the page at ``url``, and Chromium's stderr."""
        import matplotlib.image

        out = self._run(url, f"--screenshot={png}", **kw)
        assert os.path.exists(png), out.stderr[-2000:]
        return matplotlib.image.imread(png)[..., :3], out.stderr

    def dom(self, url, **kw):
        """The page's DOM once its scripts ran, and Chromium's stderr (console lines)."""
        out = self._run(url, "--dump-dom", **kw)
        return out.stdout, out.stderr


def console_errors(stderr: str) -> list[str]:
    """Console messages of level error from Chromium's log (``CONSOLE`` lines with
    'Uncaught' or 'ERROR:CONSOLE')."""
    lines = stderr.splitlines()
    return [ln for ln in lines if "CONSOLE" in ln and ("Uncaught" in ln or "ERROR" in ln)]


def colour_centroid(pixels, rgb, tol=0.08):
    """Mean (u, v) pixel position of the pixels within ``tol`` of colour ``rgb`` (in
    [0, 1]) and their count."""
    mask = np.all(np.abs(pixels - np.asarray(rgb)) < tol, axis=-1)
    v, u = np.nonzero(mask)
    if not len(u):
        return None, 0
    return np.array([u.mean(), v.mean()]), len(u)
