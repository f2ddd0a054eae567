"""The free-flyer: a rigid body's pose on SE(3) in Pinocchio's layout.

Configuration and velocity (as ``pinocchio.JointModelFreeFlyer``, so a Pinocchio
user's arrays carry over unchanged):

    q = (p, Q) ∈ ℝ⁷:  p the body origin in the world [m], Q = (x, y, z, w) the unit
                      quaternion of its orientation R (world ← body);
    v = (ν, ω) ∈ ℝ⁶:  ν the velocity of the body origin and ω the angular velocity,
                      both in the body frame [m/s, rad/s].

rbx's twists put the rotation first, ξ = (ω, ν); :func:`to_twist` permutes. MuJoCo's
``freejoint`` stores qpos = (p, w, x, y, z) and qvel = (world linear velocity of the
origin, body angular velocity); Pinocchio's ν is Rᵀ times MuJoCo's linear part.

The group operations, with T(q) = (R, p) and exp, log those of SE(3)
(:func:`rbx.kinematics.exp_se3`, :func:`rbx.kinematics.log_se3`):

    q ⊕ v = T(q) exp(v)               (``free_flyer_integrate``; the quaternion is the
                                       product Q ⊗ exp(ω/2), sign kept nearest Q),
    q₁ ⊖ q₀ = log(T(q₀)⁻¹ T(q₁))      (``free_flyer_difference``; rotation of angle ≤ π),
    δ̇ = J_r(δ)⁻¹ v = J_l(−δ)⁻¹ v       (``free_flyer_chart_rate``).

All three are exact (Taylor series where a closed form divides by θ) with finite
values and derivatives at θ = 0 and θ = π.
"""

from __future__ import annotations

import functools

import jax.numpy as jnp

from ..core import ConfigurationSpace, eager_jit
from ._lie import (
    _g_inverse_coefficient,
    _mm,
    _rodrigues_coefficients,
    hat,
    left_jacobian_inverse_se3,
    quat_log,
)


def to_twist(v):
    """(ν, ω) in Pinocchio's order → rbx's twist (ω, ν), ``(6,)``; a wrench (f, n) → (n, f)."""
    return jnp.concatenate([v[3:6], v[:3]])


def from_twist(xi):
    """rbx's twist (ω, ν) → (ν, ω) in Pinocchio's order, ``(6,)``."""
    return jnp.concatenate([xi[3:6], xi[:3]])


def _quat_wxyz(q):
    return jnp.concatenate([q[6:7], q[3:6]])


@eager_jit
def free_flyer_rotation(q):
    """R (world ← body) of a free-flyer configuration q ``(7,)`` (quaternion normalised)."""
    x, y, z, w = q[3], q[4], q[5], q[6]
    s = 2.0 / (x * x + y * y + z * z + w * w)
    return jnp.stack(
        [
            jnp.stack([1 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)]),
            jnp.stack([s * (x * y + w * z), 1 - s * (x * x + z * z), s * (y * z - w * x)]),
            jnp.stack([s * (x * z - w * y), s * (y * z + w * x), 1 - s * (x * x + y * y)]),
        ]
    )


def _quat_exp(omega):
    """The unit quaternion (x, y, z, w) of the rotation vector ω: (sin(θ/2) ω̂, cos(θ/2))."""
    x = jnp.dot(omega, omega)
    small = x < 1e-2
    t2 = jnp.where(small, jnp.ones_like(x), x)
    t = jnp.sqrt(t2)
    k = jnp.where(small, 0.5 * (1 - x / 24 * (1 - x / 80 * (1 - x / 168))), jnp.sin(0.5 * t) / t)
    c = jnp.where(small, 1 - x / 8 * (1 - x / 48 * (1 - x / 120)), jnp.cos(0.5 * t))
    return jnp.concatenate([k * omega, c[None]])


def _quat_product_xyzw(a, b):
    av, aw, bv, bw = a[:3], a[3], b[:3], b[3]
    return jnp.concatenate([aw * bv + bw * av + jnp.cross(av, bv), (aw * bw - av @ bv)[None]])


@eager_jit
def free_flyer_integrate(q, v):
    """q ⊕ v = T(q) exp(v) (module docstring), ``(7,), (6,) -> (7,)``."""
    q, v = jnp.asarray(q), jnp.asarray(v)
    nu, omega = v[:3], v[3:6]
    _, B, C = _rodrigues_coefficients(jnp.dot(omega, omega))
    W = hat(omega)
    G = jnp.eye(3, dtype=v.dtype) + B * W + C * _mm(W, W)
    p = q[:3] + free_flyer_rotation(q) @ (G @ nu)
    Q0 = q[3:7] / jnp.linalg.norm(q[3:7])
    Q = _quat_product_xyzw(Q0, _quat_exp(omega))
    Q = jnp.where(Q @ Q0 < 0, -Q, Q)
    return jnp.concatenate([p, Q])


@eager_jit
def free_flyer_difference(q0, q1):
    """q₁ ⊖ q₀ = log(T(q₀)⁻¹ T(q₁)) in Pinocchio's order (ν, ω), ``(7,), (7,) -> (6,)``."""
    q0, q1 = jnp.asarray(q0), jnp.asarray(q1)
    a = q0[3:7] / jnp.linalg.norm(q0[3:7])
    b = q1[3:7] / jnp.linalg.norm(q1[3:7])
    rel = _quat_product_xyzw(a * jnp.asarray([-1, -1, -1, 1], a.dtype), b)
    rel = jnp.where(rel[3] < 0, -rel, rel)
    omega = quat_log(jnp.concatenate([rel[3:], rel[:3]]))
    p = free_flyer_rotation(q0).T @ (q1[:3] - q0[:3])
    W = hat(omega)
    G_inv = jnp.eye(3, dtype=p.dtype) - 0.5 * W + _g_inverse_coefficient(omega @ omega) * _mm(W, W)
    return jnp.concatenate([G_inv @ p, omega])


@eager_jit
def free_flyer_chart_rate(delta, v):
    """δ̇ = J_r(δ)⁻¹ v = J_l(−δ)⁻¹ v, both in Pinocchio's order (ν, ω), ``(6,)``: the rate of
    δ when q(t) = q₀ ⊕ δ(t) moves with body velocity v."""
    J = left_jacobian_inverse_se3(-to_twist(delta))
    return from_twist(J @ to_twist(v))


@functools.cache
def free_flyer_space(n_joints: int = 0) -> ConfigurationSpace:
    """The configuration space SE(3) × ℝ^{n_joints} of a floating-base robot:
    q = (p, Q, q_joints) ``(7 + n,)``, v = (ν, ω, q̇_joints) ``(6 + n,)``; the joints flat."""
    n = int(n_joints)

    def integrate(q, d):
        return jnp.concatenate([free_flyer_integrate(q[:7], d[:6]), q[7:] + d[6:]])

    def difference(q0, q1):
        return jnp.concatenate([free_flyer_difference(q0[:7], q1[:7]), q1[7:] - q0[7:]])

    def chart_rate(d, v):
        return jnp.concatenate([free_flyer_chart_rate(d[:6], v[:6]), v[6:]])

    def neutral(dtype=None):
        return jnp.zeros(7 + n, dtype).at[6].set(1.0)

    return ConfigurationSpace(
        n_q=7 + n,
        n_v=6 + n,
        integrate=integrate,
        difference=difference,
        chart_rate=chart_rate,
        neutral=neutral,
        name=f"SE(3) × R^{n}",
    )
