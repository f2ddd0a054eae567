"""The ``[system]`` table shared by experiments: which system, which params."""

from __future__ import annotations

import dataclasses

from rbx.run import ConfigError, from_dict, option
from rbx.systems import pendulum, planar_2r


@dataclasses.dataclass(frozen=True)
class PendulumParams:
    mass: float = option(1.0, gt=0, doc="m [kg]")
    length: float = option(1.0, gt=0, doc="pivot to centre of mass l [m]")
    damping: float = option(0.0, ge=0, doc="viscous b [N·m·s/rad]")
    coulomb_friction: float = option(0.0, ge=0, doc="Coulomb F_c [N·m]")
    gravity: float = option(9.81, ge=0, doc="g [m/s²]")
    inertia: float | None = option(None, gt=0, doc="J about the pivot [kg·m²]; none: m l²")
    coulomb_velocity_scale: float = option(0.0, ge=0, doc="0: exact sign; >0: tanh scale [rad/s]")
    torque_offset: float = option(0.0, doc="constant torque offset τ_0 [N·m] (Q_nc gets −τ_0)")

    def build(self):
        return pendulum.Params(**dataclasses.asdict(self))


@dataclasses.dataclass(frozen=True)
class Planar2RParams:
    l1: float = option(1.0, gt=0, doc="link 1 length [m]")
    l2: float = option(1.0, gt=0, doc="link 2 length [m] (kinematics)")
    m2: float = option(1.0, gt=0, doc="mass of body 2 [kg]")
    mx1: float = option(0.5, doc="first moment of body 1 [kg·m]")
    mx2: float = option(0.5, doc="first moment of body 2 [kg·m]")
    zz1: float = option(1.0 / 3.0, gt=0, doc="inertia of body 1 about joint 1 [kg·m²]")
    zz2: float = option(1.0 / 3.0, gt=0, doc="inertia of body 2 about joint 2 [kg·m²]")
    gravity: float = option(9.81, ge=0, doc="g [m/s²]")
    damping: tuple[float, float] = option((0.0, 0.0), ge=0, doc="per-joint viscous b")
    coulomb_friction: tuple[float, float] = option((0.0, 0.0), ge=0, doc="per-joint Coulomb F_c")
    coulomb_velocity_scale: float = option(0.0, ge=0, doc="0: exact sign; >0: tanh scale")

    def __post_init__(self):
        if self.zz2 * (self.zz1 + self.m2 * self.l1**2) <= (self.mx2 * self.l1) ** 2:
            raise ConfigError(
                "system.params: zz2 (zz1 + m2 l1²) must exceed (mx2 l1)² for a positive "
                "definite mass matrix"
            )

    def build(self):
        d = dataclasses.asdict(self)
        return planar_2r.Params(**d)


SYSTEMS = {
    "pendulum": (pendulum, PendulumParams),
    "planar_2r": (planar_2r, Planar2RParams),
}


@dataclasses.dataclass(frozen=True)
class SystemConfig:
    """``[system]``: ``kind`` and a ``[system.params]`` table for that kind."""

    kind: str = option("pendulum", choices=tuple(SYSTEMS), doc="which system")
    params: dict = option({}, doc="parameters of that system (see its Params)")

    def __post_init__(self):
        _, cls = SYSTEMS[self.kind]
        parsed = from_dict(cls, self.params, prefix="system.params.")
        object.__setattr__(self, "params", dataclasses.asdict(parsed))

    @property
    def module(self):
        return SYSTEMS[self.kind][0]

    @property
    def system(self):
        return self.module.system

    def build_params(self):
        _, cls = SYSTEMS[self.kind]
        return cls(**self.params).build()
