"""Config pieces shared by the kinematics experiments (RRP leg joint limits)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from rbx.run import ConfigError, option


@dataclasses.dataclass(frozen=True)
class LegLimits:
    """``[limits]``: joint limits of the RRP leg (revolute in degrees, prismatic in metres)."""

    q1_deg: tuple[float, float] = option((-90.0, 90.0), doc="joint 1 (about y) range [deg]")
    q2_deg: tuple[float, float] = option((-90.0, 90.0), doc="joint 2 (about x) range [deg]")
    q3: tuple[float, float] = option((0.2, 1.0), ge=0, doc="prismatic extension range [m]")

    def __post_init__(self):
        for key in ("q1_deg", "q2_deg", "q3"):
            lo, hi = getattr(self, key)
            if not hi > lo:
                raise ConfigError(f"limits.{key}: upper {hi} must exceed lower {lo}")
        if self.q2_deg[0] < -90 or self.q2_deg[1] > 90:
            raise ConfigError("limits.q2_deg: must lie within [-90, 90] (each point once)")
        if self.q1_deg[1] - self.q1_deg[0] > 360:
            raise ConfigError("limits.q1_deg: a range wider than 360 degrees repeats points")

    @property
    def lower(self):
        return np.array([math.radians(self.q1_deg[0]), math.radians(self.q2_deg[0]), self.q3[0]])

    @property
    def upper(self):
        return np.array([math.radians(self.q1_deg[1]), math.radians(self.q2_deg[1]), self.q3[1]])

    def shell_volume(self) -> float:
        """∫∫∫ r² cos q2 dr dq1 dq2 over the limits box [m³] (the leg's reachable volume)."""
        lo, hi = self.lower, self.upper
        return (hi[2] ** 3 - lo[2] ** 3) / 3 * (hi[0] - lo[0]) * (math.sin(hi[1]) - math.sin(lo[1]))
