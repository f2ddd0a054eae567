"""Plot helpers shared by the experiments (matplotlib on the non-interactive Agg backend)."""

from __future__ import annotations

import math

import matplotlib
import numpy as np

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

PI = math.pi

__all__ = ["PI", "break_wraps", "pi_ticks", "plt", "trajectory_color"]

trajectory_color = "#1f3b73"


def pi_ticks(ax, lo: float, hi: float, *, axis: str = "x"):
    """Ticks at multiples of π (or π/2 on ranges up to 3π) labelled symbolically."""
    step = PI if hi - lo > 3 * PI else PI / 2
    ticks = np.arange(math.ceil(lo / step - 1e-9), math.floor(hi / step + 1e-9) + 1) * step

    def label(v):
        k = round(2 * v / PI)
        if k == 0:
            return "0"
        if k % 2 == 0:
            m = k // 2
            return {1: "π", -1: "−π"}.get(m, f"{m}π".replace("-", "−"))
        return {1: "π/2", -1: "−π/2"}.get(k, f"{k}π/2".replace("-", "−"))

    (ax.set_xticks if axis == "x" else ax.set_yticks)(ticks, [label(v) for v in ticks])


def break_wraps(x, y):
    """Insert NaN where a wrapped angle jumps by more than π (so lines do not streak)."""
    jumps = np.nonzero(np.abs(np.diff(x)) > PI)[0]
    return np.insert(x, jumps + 1, np.nan), np.insert(y, jumps + 1, np.nan)
