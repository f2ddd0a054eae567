"""Friction laws as pure functions of the joint velocity.

Each returns the friction *torque opposing motion* τ_f(q̇) (same shape as
``qd``); a system's non-conservative generalized force is ``-τ_f``. They are
elementwise, so per-joint coefficients broadcast.

Which Coulomb law is used where: simulation uses the exact ``sign(q̇)``
(``velocity_scale = 0``); gradient-based work (identification, output-error
fits) sets ``velocity_scale > 0`` to get the smooth ``tanh(q̇/v_s)``, whose
derivative exists at q̇ = 0.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

Array = jax.Array


def viscous_friction(qd: Array, damping) -> Array:
    """Viscous friction τ_f = b q̇ [N·m]; ``damping`` b ≥ 0 [N·m·s/rad]."""
    return damping * qd


def coulomb_friction(qd: Array, coulomb, *, velocity_scale=0.0) -> Array:
    """Coulomb friction τ_f = F_c σ(q̇) [N·m].

    σ(q̇) = sign(q̇) exactly when ``velocity_scale`` is 0, else the smooth
    tanh(q̇ / velocity_scale) (velocity_scale in rad/s). ``velocity_scale``
    may be a traced array; the exact branch has a zero derivative in q̇.
    """
    vs = jnp.asarray(velocity_scale, dtype=jnp.result_type(qd))
    smooth = vs > 0
    safe = jnp.where(smooth, vs, jnp.ones_like(vs))
    sigma = jnp.where(smooth, jnp.tanh(qd / safe), jnp.sign(qd))
    return coulomb * sigma


def stribeck_friction(
    qd: Array, coulomb, static, stribeck_velocity, damping=0.0, *, velocity_scale=0.0
) -> Array:
    """Stribeck friction τ_f = [F_c + (F_s − F_c) exp(−(q̇/v_s)²)] σ(q̇) + b q̇ [N·m].

    Args:
        qd: joint velocity [rad/s].
        coulomb: kinetic (Coulomb) level F_c [N·m].
        static: breakaway level F_s ≥ F_c [N·m].
        stribeck_velocity: v_s > 0 [rad/s].
        damping: viscous b [N·m·s/rad].
        velocity_scale: smoothing of σ, as in :func:`coulomb_friction`.
    """
    level = coulomb + (static - coulomb) * jnp.exp(-((qd / stribeck_velocity) ** 2))
    return coulomb_friction(qd, level, velocity_scale=velocity_scale) + damping * qd
