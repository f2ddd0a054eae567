"""Spatial algebra in array form, in world coordinates, for the traced robot walks.

Conventions (those of every recursion in :mod:`rbx.robots`): a twist V = (ω, v) with
v the velocity of the point at the world origin, a wrench F = (n, f) with n the
moment about the world origin, a spatial inertia about the world origin

    𝕀 = [[I_O, [h]×], [[h]×ᵀ, m 𝟙]]   (h = m c the first moment, I_O about the origin),

so 𝕀 (ω, v) = (I_O ω + h × v, m v − h × ω), and

    motion cross product   (ω, v) × (ω', v')  = (ω × ω', ω × v' + v × ω'),
    force cross product    (ω, v) ×* (n, f)   = (ω × n + v × f, ω × f).

Every function takes one body's arrays (batch with ``jax.vmap``) and keeps the dtype.
:func:`child_frame` is the step of the tree walk of :mod:`rbx.robots._topology`;
the fenced scalar path (:mod:`rbx.robots._kinematics`, :mod:`rbx.robots._recursive`)
writes the same algebra out as folded scalars.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np


def skew(a):
    """[a]× of vectors ``(..., 3)`` → ``(..., 3, 3)``: [a]× b = a × b (NumPy in, NumPy out)."""
    xp = np if isinstance(a, np.ndarray) else jnp
    z = xp.zeros_like(a[..., 0])
    return xp.stack(
        [
            xp.stack([z, -a[..., 2], a[..., 1]], -1),
            xp.stack([a[..., 2], z, -a[..., 0]], -1),
            xp.stack([-a[..., 1], a[..., 0], z], -1),
        ],
        -2,
    )


def motion_cross(V, W):
    """V × W of two twists ``(6,)`` (module docstring)."""
    w, v, w2, v2 = V[:3], V[3:], W[:3], W[3:]
    return jnp.concatenate([jnp.cross(w, w2), jnp.cross(w, v2) + jnp.cross(v, w2)])


def force_cross(V, F):
    """V ×* F of a twist and a wrench ``(6,)`` (module docstring)."""
    w, v, n, f = V[:3], V[3:], F[:3], F[3:]
    return jnp.concatenate([jnp.cross(w, n) + jnp.cross(v, f), jnp.cross(w, f)])


def world_inertia(m, h, I, R, p):
    """The 6×6 spatial inertia about the world origin of a body at pose (R, p).

    With (m, h, I_O) about the body origin in body axes and h_w = R h:
    I_Oʷ = R I_O Rᵀ + m (|p|² 𝟙 − p pᵀ) + 2 (p·h_w) 𝟙 − p h_wᵀ − h_w pᵀ, first moment
    m p + h_w (the parallel-axis transport).

    Args:
        m: mass [kg]; h: first moment ``(3,)`` [kg·m]; I: ``(3, 3)`` [kg·m²];
        R: ``(3, 3)``; p: ``(3,)`` [m].

    Returns:
        𝕀, shape ``(6, 6)``.
    """
    hw = R @ h
    eye = jnp.eye(3, dtype=R.dtype)
    Iw = R @ I @ R.T + (m * (p @ p) + 2.0 * (p @ hw)) * eye
    Iw = Iw - m * jnp.outer(p, p) - jnp.outer(p, hw) - jnp.outer(hw, p)
    X = skew(m * p + hw)
    return jnp.block([[Iw, X], [X.T, m * eye]])


def axis_rotation(axis, cos, sin):
    """exp([a] θ) = 𝟙 + sin θ [a] + (1 − cos θ) [a]² for a unit axis a ``(3,)``, ``(3, 3)``
    (a NumPy axis stays a constant of the graph, in the dtype of ``cos``)."""
    if isinstance(axis, np.ndarray):
        dt = jnp.result_type(cos)
        K = skew(np.asarray(axis, np.float64))
        eye, K, K2 = (jnp.asarray(x, dt) for x in (np.eye(3), K, K @ K))
    else:
        K = skew(axis)
        eye, K2 = jnp.eye(3, dtype=K.dtype), K @ K
    return eye + sin * K + (1.0 - cos) * K2


def child_frame(R_parent, p_parent, R0, p0, axis, theta, revolute, cos=None, sin=None):
    """World pose and joint axis of a body from its parent's (the tree walk's step).

        R = R_p R⁰ exp([a] θ), p = p_p + R_p p⁰                 (revolute)
        R = R_p R⁰,            p = p_p + R_p p⁰ + θ R_p R⁰ a     (prismatic)

    Args:
        R_parent ``(3, 3)``, p_parent ``(3,)``: the parent body's world pose.
        R0 ``(3, 3)``, p0 ``(3,)``, axis ``(3,)``: the joint's constant placement and
            unit axis (body frame).
        theta: the joint value [rad or m].
        revolute: a Python bool (the branch is taken at trace time) or an array
            (1 revolute, 0 prismatic: both motions blended, for a loop over bodies).
        cos, sin: cos θ and sin θ when already computed.

    Returns:
        (R ``(3, 3)``, p ``(3,)``, world axis a_w = R_p R⁰ a ``(3,)``).
    """
    dt = R_parent.dtype
    Ro = R_parent @ jnp.asarray(R0, dt)
    po = p_parent + R_parent @ jnp.asarray(p0, dt)
    aw = Ro @ jnp.asarray(axis, dt)
    if isinstance(revolute, bool | np.bool_):
        if not revolute:
            return Ro, po + theta * aw, aw
        c = jnp.cos(theta) if cos is None else cos
        s = jnp.sin(theta) if sin is None else sin
        return Ro @ axis_rotation(axis, c, s), po, aw
    c = jnp.cos(theta) if cos is None else cos
    s = jnp.sin(theta) if sin is None else sin
    K = skew(axis)
    R = Ro @ (jnp.eye(3, dtype=K.dtype) + revolute * (s * K + (1.0 - c) * (K @ K)))
    return R, po + (1.0 - revolute) * theta * aw, aw


def screw(p, aw, revolute):
    """World screw axis S = (a_w, p × a_w) (revolute) or (0, a_w) (prismatic), ``(6,)``;
    ``revolute`` a Python bool or a 0/1 array as in :func:`child_frame`."""
    if isinstance(revolute, bool | np.bool_):
        if revolute:
            return jnp.concatenate([aw, jnp.cross(p, aw)])
        return jnp.concatenate([jnp.zeros_like(aw), aw])
    return jnp.concatenate([revolute * aw, revolute * jnp.cross(p, aw) + (1.0 - revolute) * aw])


def to_body(R, p, V):
    """A twist (or spatial acceleration) at the world origin in the body frame (R, p):
    (Rᵀ ω, Rᵀ (v + ω × p)), ``(6,)``."""
    w, v = V[:3], V[3:]
    return jnp.concatenate([R.T @ w, R.T @ (v + jnp.cross(w, p))])


def body_jacobian(J, R, p):
    """J_b = Ad_{T⁻¹} J_s of a frame at T = (R, p): every column (ω, v) of the space
    Jacobian becomes (Rᵀ ω, Rᵀ (v + ω × p)) (:func:`to_body` column by column);
    ``J`` ``(..., 6, n)``, ``R`` ``(..., 3, 3)``, ``p`` ``(..., 3)`` [m]."""
    w, v = J[..., :3, :], J[..., 3:, :]
    v = v + jnp.cross(w, p[..., :, None], axisa=-2, axisb=-2, axisc=-2)
    Rt = jnp.swapaxes(R, -1, -2)
    return jnp.concatenate([Rt @ w, Rt @ v], axis=-2)


def from_body(R, p, V):
    """A body twist (ω, ν) (ν the velocity of the body origin, body axes) of a body at
    (R, p) as a world twist at the world origin: (R ω, R ν + p × R ω), ``(6,)``; the inverse
    of :func:`to_body`."""
    w = R @ V[:3]
    return jnp.concatenate([w, R @ V[3:] + jnp.cross(p, w)])


def free_flyer_columns(R, p):
    """X with V_world = X v for a floating base at (R, p) and v = (ν, ω) in Pinocchio's order
    (base frame), ``(6, 6)``: X = [[0, R], [R, [p]× R]] (:func:`from_body` of (ω, ν))."""
    Z = jnp.zeros_like(R)
    return jnp.block([[Z, R], [R, skew(p) @ R]])


def wrench_to_world(R, p, F):
    """A wrench (n, f) in the body frame (R, p) in world coordinates, moment about the
    world origin: (R n + p × R f, R f); ``F`` ``(6,)`` or ``(6, k)`` (k wrenches)."""
    n, f = R @ F[:3], R @ F[3:]
    return jnp.concatenate([n + jnp.cross(p, f, axis=0), f])
