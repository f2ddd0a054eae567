"""Simple (or physical) pendulum; θ = 0 hangs straight down.

    T = ½ J θ̇²,   V = m g l (1 − cos θ),   Q_nc = −b θ̇ − F_c σ(θ̇) − τ_0

with J the inertia about the pivot (default the point mass, J = m l²) and l
the distance from the pivot to the centre of mass, so that m·l is the first
moment. The equation of motion is J θ̈ + b θ̇ + F_c σ(θ̇) + τ_0 + m g l sin θ = τ
(τ_0 an optional constant torque offset, default 0).

Example::

    from rbx.systems import pendulum
    p = pendulum.Params(mass=1.0, length=0.5, damping=0.1)
    qdd = rbx.forward_dynamics(pendulum.system, p, q, qd, tau)
"""

from __future__ import annotations

import jax.numpy as jnp

from .. import _math
from .._friction import coulomb_friction, viscous_friction
from .._system import System, params_dataclass


@params_dataclass
class Params:
    """Pendulum parameters (SI units).

    Attributes:
        mass: m [kg].
        length: l, pivot to centre of mass [m].
        damping: viscous coefficient b [N·m·s/rad].
        coulomb_friction: Coulomb level F_c [N·m].
        gravity: g [m/s²].
        inertia: J about the pivot [kg·m²]; ``None`` means m l².
        coulomb_velocity_scale: 0 for exact sign(θ̇) (simulation); > 0 for
            the smooth tanh(θ̇/scale) [rad/s] (gradient-based fits).
        torque_offset: constant torque bias τ_0 of the actuator/sensor [N·m];
            it enters Q_nc as −τ_0 (so τ = J θ̈ + … + τ_0).
    """

    mass: float = 1.0
    length: float = 1.0
    damping: float = 0.0
    coulomb_friction: float = 0.0
    gravity: float = 9.81
    inertia: float | None = None
    coulomb_velocity_scale: float = 0.0
    torque_offset: float = 0.0


def inertia(params: Params):
    """Inertia about the pivot J [kg·m²] (m l² when ``params.inertia`` is None)."""
    if params.inertia is None:
        return params.mass * params.length**2
    return params.inertia


def kinetic_energy(params: Params, q, qd):
    """T = ½ J θ̇² [J]."""
    return 0.5 * inertia(params) * jnp.sum(qd**2)


def potential_energy(params: Params, q):
    """V = m g l (1 − cos θ) [J], zero when hanging."""
    return params.mass * params.gravity * params.length * jnp.sum(1.0 - _math.cos(q))


def generalized_force(params: Params, q, qd):
    """Q_nc = −b θ̇ − F_c σ(θ̇) − τ_0 [N·m]."""
    del q
    return (
        -viscous_friction(qd, params.damping)
        - coulomb_friction(
            qd, params.coulomb_friction, velocity_scale=params.coulomb_velocity_scale
        )
        - params.torque_offset
    )


system = System(
    kinetic_energy=kinetic_energy,
    potential_energy=potential_energy,
    generalized_force=generalized_force,
    n_q=1,
    coordinate_names=("theta",),
    name="pendulum",
)
