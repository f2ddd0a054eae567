"""Headless Chromium for the report and viewer tests: screenshots, the DOM after scripts
ran, console errors, and colour blobs in a screenshot."""

import os
import subprocess
import tempfile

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
