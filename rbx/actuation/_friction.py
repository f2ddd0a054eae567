"""Friction laws as pure functions of the joint velocity, and systems with friction.

Each law returns the friction *torque opposing motion* τ_f(q̇) (same shape as
``qd``); a system's non-conservative generalized force is ``-τ_f``. They are
elementwise, so per-joint coefficients of shape ``(n,)`` broadcast.

Which Coulomb law is used where: simulation uses the exact ``sign(q̇)``
(``velocity_scale = 0``); gradient-based work (identification, output-error
fits) sets ``velocity_scale > 0`` to get a smooth σ(q̇) whose derivative
exists at q̇ = 0:

    tanh:  σ(q̇) = tanh(q̇ / v_s)
    atan:  σ(q̇) = (2/π) atan(q̇ / v_s)

both → sign(q̇) pointwise as v_s → 0 (for q̇ ≠ 0). The un-normalised form
used by the DFKI pendulum's own regression, F·atan(k q̇) with k = 100 s/rad,
is :func:`atan_friction`; it saturates at F·π/2, not F.
"""

from __future__ import annotations

import dataclasses
import math
from typing import NamedTuple

import jax.numpy as jnp

from ..core import Array, FrictionLaw, PyTree, with_generalized_force
from ..core.internal import System, params_dataclass

SMOOTHINGS = ("tanh", "atan")
"""Names of the smooth approximations of sign(q̇)."""


def smooth_sign(qd: Array, *, velocity_scale=0.0, smoothing: str = "tanh") -> Array:
    """σ(q̇): sign(q̇) if ``velocity_scale`` is 0, else tanh(q̇/v_s) or (2/π) atan(q̇/v_s).

    Args:
        qd: joint velocity [rad/s], any shape.
        velocity_scale: v_s ≥ 0 [rad/s]; may be a traced array.
        smoothing: "tanh" or "atan" (static).
    """
    if smoothing not in SMOOTHINGS:
        raise ValueError(f"smoothing must be one of {SMOOTHINGS}, got {smoothing!r}")
    qd = jnp.asarray(qd)
    vs = jnp.asarray(velocity_scale, dtype=jnp.result_type(qd))
    smooth = vs > 0
    safe = jnp.where(smooth, vs, jnp.ones_like(vs))
    x = qd / safe
    s = jnp.tanh(x) if smoothing == "tanh" else (2.0 / math.pi) * jnp.arctan(x)
    return jnp.where(smooth, s, jnp.sign(qd))


def viscous_friction(qd: Array, damping) -> Array:
    """Viscous friction τ_f = b q̇ [N·m]; ``damping`` b ≥ 0 [N·m·s/rad]."""
    return damping * qd


def coulomb_friction(qd: Array, coulomb, *, velocity_scale=0.0, smoothing: str = "tanh") -> Array:
    """Coulomb friction τ_f = F_c σ(q̇) [N·m].

    σ(q̇) = sign(q̇) exactly when ``velocity_scale`` is 0, else the smooth
    tanh(q̇ / velocity_scale) (or (2/π) atan(q̇ / velocity_scale) with
    ``smoothing="atan"``; velocity_scale in rad/s). ``velocity_scale`` may be
    a traced array; the exact branch has a zero derivative in q̇.
    """
    return coulomb * smooth_sign(qd, velocity_scale=velocity_scale, smoothing=smoothing)


def atan_friction(qd: Array, coefficient, *, gain=100.0) -> Array:
    """Un-normalised arctangent friction τ_f = F atan(k q̇) [N·m].

    The form of the DFKI pendulum's regression (F = Fc, k = 100 s/rad). It
    equals ``coulomb_friction(qd, F π/2, velocity_scale=1/k, smoothing="atan")``
    and tends to (π/2) F sign(q̇) as k → ∞.

    Args:
        qd: joint velocity [rad/s].
        coefficient: F [N·m].
        gain: k > 0 [s/rad].
    """
    return coefficient * jnp.arctan(gain * qd)


def stribeck_friction(
    qd: Array,
    coulomb,
    static,
    stribeck_velocity,
    damping=0.0,
    *,
    velocity_scale=0.0,
    smoothing: str = "tanh",
) -> Array:
    """Stribeck friction τ_f = [F_c + (F_s − F_c) exp(−(q̇/v_s)²)] σ(q̇) + b q̇ [N·m].

    Args:
        qd: joint velocity [rad/s].
        coulomb: kinetic (Coulomb) level F_c [N·m].
        static: breakaway level F_s ≥ F_c [N·m].
        stribeck_velocity: v_s > 0 [rad/s].
        damping: viscous b [N·m·s/rad].
        velocity_scale, smoothing: smoothing of σ, as in :func:`coulomb_friction`.
    """
    level = coulomb + (static - coulomb) * jnp.exp(-((qd / stribeck_velocity) ** 2))
    return (
        coulomb_friction(qd, level, velocity_scale=velocity_scale, smoothing=smoothing)
        + damping * qd
    )


# ---------------------------------------------------------------- per-joint friction


@params_dataclass
class FrictionParams:
    """Per-joint friction coefficients (scalars or shape ``(n,)``), SI units.

    Attributes:
        viscous: b [N·m·s/rad].
        coulomb: F_c [N·m].
        static: breakaway F_s [N·m]; ``None`` means F_s = F_c (no Stribeck peak).
        stribeck_velocity: v_s of the Stribeck peak [rad/s].
        velocity_scale: smoothing of σ [rad/s]; 0 is the exact sign.
    """

    viscous: float = 0.0
    coulomb: float = 0.0
    static: float | None = None
    stribeck_velocity: float = 0.1
    velocity_scale: float = 0.0


def joint_friction(fp: FrictionParams, qd: Array, *, smoothing: str = "tanh") -> Array:
    """Friction torque of :class:`FrictionParams`, τ_f = Stribeck(q̇) + b q̇ [N·m], shape of ``qd``.

    With ``fp.static`` None this is τ_f = F_c σ(q̇) + b q̇.
    """
    qd = jnp.asarray(qd)
    cast = lambda x: jnp.asarray(x, qd.dtype)
    static = fp.coulomb if fp.static is None else fp.static
    return stribeck_friction(
        qd,
        cast(fp.coulomb),
        cast(static),
        cast(fp.stribeck_velocity),
        cast(fp.viscous),
        velocity_scale=cast(fp.velocity_scale),
        smoothing=smoothing,
    )


class WithFriction(NamedTuple):
    """Params of a system from :func:`with_friction`.

    Attributes:
        base: the base system's params.
        friction: the friction law's params (a :class:`FrictionParams` for
            the default :func:`joint_friction`).
    """

    base: PyTree
    friction: PyTree


@dataclasses.dataclass(frozen=True)
class _FrictionForce:
    law: object

    def __call__(self, params, q, qd):
        return -jnp.asarray(self.law(params.friction, qd), qd.dtype).reshape(qd.shape)


def with_friction(system: System, friction: FrictionLaw = joint_friction) -> System:
    """The system with an extra friction torque on every joint.

        Q_nc'(q, q̇) = Q_nc(q, q̇) − τ_f(q̇)

    ``friction(fp, qd) -> τ_f`` is a pure function of the velocity (shape
    ``(n,)``) and its own params ``fp`` (default :func:`joint_friction` with
    a :class:`FrictionParams`; use ``functools.partial(joint_friction,
    smoothing="atan")`` or any law of this module). The new system's params
    are a :class:`WithFriction` ``(base, friction)``, e.g.
    ``WithFriction(base=planar_2r.Params(), friction=FrictionParams(coulomb=0.1))``;
    T and V are unchanged. Per-joint laws
    compose by broadcasting coefficients of shape ``(n,)``, or by a
    ``friction`` that stacks different laws. A system's own forward and inverse dynamics
    (a robot's recursive route) take the friction torque as an applied one, and a
    configuration manifold is kept (:func:`rbx.core.with_generalized_force`).
    """
    return with_generalized_force(system, _FrictionForce(friction), name=f"{system.name}+friction")
