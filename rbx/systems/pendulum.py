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
import numpy as np

from ..actuation import coulomb_friction, viscous_friction
from ..core import _trig, param
from ..core.internal import System, params_dataclass
from ..identification import Parameterization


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

    mass: float = param(1.0, gt=0, doc="m [kg]")
    length: float = param(1.0, gt=0, doc="pivot to centre of mass l [m]")
    damping: float = param(0.0, ge=0, doc="viscous b [N·m·s/rad]")
    coulomb_friction: float = param(0.0, ge=0, doc="Coulomb F_c [N·m]")
    gravity: float = param(9.81, ge=0, doc="g [m/s²]")
    inertia: float | None = param(None, gt=0, doc="J about the pivot [kg·m²]; none: m l²")
    coulomb_velocity_scale: float = param(
        0.0, ge=0, doc="0: exact sign(θ̇); > 0: tanh(θ̇/scale) [rad/s]"
    )
    torque_offset: float = param(0.0, doc="constant torque offset τ_0 [N·m] (Q_nc gets −τ_0)")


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
    return params.mass * params.gravity * params.length * jnp.sum(1.0 - _trig.cos(q))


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


# ------------------------------------------------------ facts the experiments read


def points(params: Params, q):
    """Pivot and centre of mass in the swing plane, (0, 0) and l (sin θ, −cos θ), shape
    ``(2, 2)`` [m] (gravity along −y); q has shape ``(1,)``."""
    q = jnp.asarray(q)
    bob = params.length * jnp.stack([_trig.sin(q[0]), -_trig.cos(q[0])])
    return jnp.stack([jnp.zeros_like(bob), bob])


POINT_NAMES = ("pivot", "centre of mass")
"""Names of :func:`points`, in order."""


def with_damping(params: Params, b) -> Params:
    """The same pendulum with viscous damping b [N·m·s/rad]."""
    return params.replace(damping=b)


def hanging_configuration(params: Params):
    """The stable equilibrium θ = 0 (hanging straight down), shape ``(1,)`` [rad]."""
    del params
    return np.zeros(1)


def check_params(params: Params) -> None:
    """Nothing beyond each field's bounds (a pendulum with J, m, l > 0 is well posed)."""
    del params


def atan_friction_system(scale: float) -> System:
    """The pendulum with the Coulomb term F_c atan(k θ̇) instead of F_c σ(θ̇),
    Q_nc = −b θ̇ − F_c atan(k θ̇) − τ_0 (k = ``scale`` [s/rad] > 0; as some published
    pendulum models write it)."""
    if not scale > 0:
        raise ValueError(f"scale = {scale!r}: need k > 0 [s/rad]")
    k = float(scale)

    def gf(p, q, qd):
        del q
        return -p.damping * qd - p.coulomb_friction * jnp.arctan(k * qd) - p.torque_offset

    return system.replace(generalized_force=gf, name="pendulum_atan")


# ------------------------------------------------------ identification


def base_parameters(params) -> dict:
    """The base parameters of ``params``: {J, ml = m·l, b, Fc, tau0} (SI units)."""
    return {
        "J": float(inertia(params)),
        "ml": float(params.mass * params.length),
        "b": float(params.damping),
        "Fc": float(params.coulomb_friction),
        "tau0": float(params.torque_offset),
    }


def parameterization(
    base,
    *,
    initial: dict | None = None,
    names: tuple[str, ...] = ("J", "ml", "b", "Fc", "tau0"),
) -> Parameterization:
    """Base parameters of this pendulum, linear in τ̂.

        τ̂ = J q̈ + (m l) g sin q + b q̇ + F_c tanh(q̇/v_s) + τ_0

    θ ⊂ (J [kg·m²], ml = m·l [kg·m], b [N·m·s/rad], Fc [N·m], tau0 [N·m]);
    entries not in ``names`` keep the base values. ``m`` and ``l`` cannot be
    separated (only m·l enters); use :func:`rbx.identification.field_parameterization` with
    ``("inertia", "mass", "length")`` to see the rank deficiency.

    Args:
        base: ``pendulum.Params`` (its ``length``, ``gravity`` and
            ``coulomb_velocity_scale`` are kept).
        initial: θ₀ by name (default from ``base``).
        names: which base parameters to identify.
    """
    allowed = ("J", "ml", "b", "Fc", "tau0")
    for n in names:
        if n not in allowed:
            raise ValueError(f"unknown pendulum parameter {n!r}; allowed: {allowed}")
    defaults = base_parameters(base)
    defaults.update(initial or {})
    pos = {"J": True, "ml": True, "b": True, "Fc": True, "tau0": False}
    init = []
    for n in names:
        v = defaults[n]
        if pos[n] and not v > 0:
            v = {"J": 1.0, "ml": 1.0, "b": 1e-2, "Fc": 1e-2}[n]
        init.append(v)

    def to_params(theta):
        d = dict(zip(names, (theta[i] for i in range(len(names))), strict=False))
        ml = d.get("ml", base.mass * base.length)
        return base.replace(
            inertia=d.get("J", inertia(base)),
            mass=ml / base.length,
            damping=d.get("b", base.damping),
            coulomb_friction=d.get("Fc", base.coulomb_friction),
            torque_offset=d.get("tau0", base.torque_offset),
        )

    return Parameterization(tuple(names), to_params, tuple(init), tuple(pos[n] for n in names))
