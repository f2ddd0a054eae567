"""The compliant contact law: Hunt–Crossley normal force and regularised Coulomb friction.

At a contact of penetration depth δ ≥ 0 (zero when apart), penetration rate δ̇ and
tangential slip velocity v_t of the two material points, the force on the body
pushed out along the unit normal n is

    λ_n = k δ₊^p (1 + c δ̇)₊                      (Hunt–Crossley; λ_n ≥ 0: never pulls)
    f_t = −μ λ_n v_t / √(‖v_t‖² + ε²)             (Coulomb, regularised: ‖f_t‖ < μ λ_n)
    f   = λ_n n + f_t

with ``(x)₊ = max(x, 0)``. The dissipation c δ̇ k δ^p vanishes with δ, so the force is
continuous at the onset and at separation; p = 3/2 is Hertz's sphere on a plane, p = 1 a
linear spring. The friction's regularisation ε is a slip speed [m/s]: a contact held by a
tangential load F_t < μ λ_n creeps at v_t = ε s/√(1 − s²), s = F_t/(μ λ_n), instead of
sticking exactly; ε ≪ the speeds of interest makes the creep negligible (the docs give the
figures).

Every function is written for one contact (batch with ``jax.vmap``), keeps the input dtype
and has finite derivatives everywhere: at δ = 0 (the power's derivative is masked on the
side apart), at zero slip (ε > 0) and at the clip of the damping term.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..core import Array


def penetration_power(depth: Array, exponent: float) -> Array:
    """δ₊^p, zero for δ ≤ 0, with finite first and second derivatives there."""
    inside = depth > 0
    safe = jnp.where(inside, depth, jnp.ones_like(depth))
    return jnp.where(inside, safe**exponent, jnp.zeros_like(depth))


def normal_force(depth, rate, stiffness, damping, exponent: float) -> Array:
    """λ_n = k δ₊^p (1 + c δ̇)₊ [N]: depth δ [m], rate δ̇ [m/s] (> 0 while pressing in),
    stiffness k [N/m^p], damping c [s/m], exponent p (static)."""
    return stiffness * penetration_power(depth, exponent) * jnp.maximum(1.0 + damping * rate, 0.0)


def friction_force(normal: Array, slip: Array, friction, slip_speed) -> Array:
    """f_t = −μ λ_n v_t / √(‖v_t‖² + ε²) [N], shape ``(3,)``: normal force λ_n [N], slip
    velocity v_t ``(3,)`` [m/s] (tangential), friction coefficient μ, slip speed ε [m/s]."""
    speed = jnp.sqrt(jnp.dot(slip, slip) + slip_speed * slip_speed)
    return -(friction * normal / speed) * slip


def elastic_energy(depth, stiffness, exponent: float) -> Array:
    """U = k δ₊^(p+1) / (p + 1) [J], the potential of the elastic part k δ^p of λ_n."""
    return stiffness * penetration_power(depth, exponent + 1.0) / (exponent + 1.0)
