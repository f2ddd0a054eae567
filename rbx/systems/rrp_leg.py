"""The RRP leg of the coursework's Exercise 1: two revolute joints and one prismatic joint.

Joint 1 rotates about y, joint 2 about x, both through the origin; joint 3
slides along the (rotated) z axis; the foot frame coincides with the base at
q = 0 (M = I). With the product of exponentials
T(q) = exp([S₁]q₁) exp([S₂]q₂) exp([S₃]q₃) M the foot is at

    x = q₃ sin q₁ cos q₂,   y = −q₃ sin q₂,   z = q₃ cos q₁ cos q₂     [m]

so it lies on the sphere of radius |q₃|; with q₃ ∈ [q₃,min, q₃,max] the
workspace is the spherical shell between those radii (cut by the revolute
limits).

Inverse kinematics (quadrant-safe; the coursework's q₁ = atan(x/z) is not): r = ‖p‖, q₃ = ±r,
s₂ = −y/q₃, q₂ ∈ {asin s₂, π − asin s₂}, q₁ = atan2(x/(q₃c₂), z/(q₃c₂)):
up to four solutions. Singular where c₂ = 0 (p on the y axis: q₁ is free) and
at p = 0 (q₁, q₂ free). Joint limits are keyword arguments ``lower``/``upper``
(shape ``(3,)``, [rad, rad, m]); ``None`` means unlimited.
"""

from __future__ import annotations

import enum
import math

import jax
import jax.numpy as jnp

from ..kinematics import fk_space, jacobian_space

screws = jnp.array(
    [
        [0.0, 1.0, 0.0, 0.0, 0.0, 0.0],  # revolute about y through the origin
        [1.0, 0.0, 0.0, 0.0, 0.0, 0.0],  # revolute about x through the origin
        [0.0, 0.0, 0.0, 0.0, 0.0, 1.0],  # prismatic along z
    ]
)
"""Space-frame screw axes S_i, shape ``(3, 6)``, ordered (ω, v)."""

M_home = jnp.eye(4)
"""Home pose of the foot frame (q = 0), shape ``(4, 4)``."""

DEFAULT_LOWER = (-math.pi / 2, -math.pi / 2, 0.2)
"""Default joint limits used by the experiments: q₁, q₂ ∈ [−π/2, π/2] rad, q₃ ∈ [0.2, 1] m."""
DEFAULT_UPPER = (math.pi / 2, math.pi / 2, 1.0)


class TargetKind(enum.IntEnum):
    """Singularity class of an IK target (see :func:`classify_target`)."""

    REGULAR = 0
    Q1_FREE = 1  # c₂ = 0: p on the y axis, q₁ arbitrary
    ORIGIN = 2  # p = 0: q₃ = 0, q₁ and q₂ arbitrary


def fk(q):
    """Foot position (q₃ s₁ c₂, −q₃ s₂, q₃ c₁ c₂) [m], shape ``(3,)``, for q ``(3,)``."""
    q = jnp.asarray(q)
    s1, c1 = jnp.sin(q[0]), jnp.cos(q[0])
    s2, c2 = jnp.sin(q[1]), jnp.cos(q[1])
    return jnp.stack([q[2] * s1 * c2, -q[2] * s2, q[2] * c1 * c2])


def points(q):
    """Hip (the origin, where both revolute axes meet) and foot (:func:`fk`), shape
    ``(2, 3)`` [m]."""
    foot = fk(q)
    return jnp.stack([jnp.zeros_like(foot), foot])


POINT_NAMES = ("hip", "foot")
"""Names of :func:`points`, in order."""


def fk_pose(q):
    """Foot pose T(q) = exp([S₁]q₁) exp([S₂]q₂) exp([S₃]q₃) M, shape ``(4, 4)``."""
    q = jnp.asarray(q)
    return fk_space(screws.astype(q.dtype), M_home.astype(q.dtype), q)


def jacobian(q):
    """Position Jacobian ∂p/∂q, shape ``(3, 3)`` [m/rad, m/rad, 1]."""
    return jax.jacfwd(fk)(jnp.asarray(q))


def space_jacobian(q):
    """Space Jacobian J_s(q), shape ``(6, 3)``."""
    q = jnp.asarray(q)
    return jacobian_space(screws.astype(q.dtype), q)


def _limits(lower, upper, dtype):
    lo = jnp.full(3, -jnp.inf, dtype) if lower is None else jnp.asarray(lower, dtype)
    hi = jnp.full(3, jnp.inf, dtype) if upper is None else jnp.asarray(upper, dtype)
    return lo, hi


def sample_joints(key, n, *, lower=DEFAULT_LOWER, upper=DEFAULT_UPPER, dtype=None):
    """n joint vectors uniform in the limits box, shape ``(n, 3)`` (limits must be finite)."""
    dtype = dtype or jnp.result_type(float)
    lo, hi = _limits(lower, upper, dtype)
    return jax.random.uniform(key, (n, 3), dtype, minval=lo, maxval=hi)


def sample_workspace(key, n, *, lower=DEFAULT_LOWER, upper=DEFAULT_UPPER, dtype=None):
    """n reachable foot positions fk(q), q uniform in the limits, shape ``(n, 3)`` [m]."""
    return jax.vmap(fk)(sample_joints(key, n, lower=lower, upper=upper, dtype=dtype))


def classify_target(p, *, tol=None):
    """:class:`TargetKind` of a target p ``(3,)`` as int32: ORIGIN if ‖p‖ ≤ tol,
    Q1_FREE if √(x² + z²) ≤ tol (c₂ = 0), else REGULAR. Default tol: 100 ε ·max(1, ‖p‖)."""
    p = jnp.asarray(p)
    r = jnp.linalg.norm(p)
    if tol is None:
        tol = 100 * jnp.finfo(p.dtype).eps * jnp.maximum(1.0, r)
    rho = jnp.sqrt(p[0] ** 2 + p[2] ** 2)
    return jnp.where(
        r <= tol, TargetKind.ORIGIN, jnp.where(rho <= tol, TargetKind.Q1_FREE, TargetKind.REGULAR)
    ).astype(jnp.int32)


def _wrap_near(angle, centre):
    """angle + 2πk closest to centre."""
    two_pi = 2 * jnp.pi
    return centre + jnp.mod(angle - centre + jnp.pi, two_pi) - jnp.pi


def ik_analytic(p, *, lower=None, upper=None, tol=None, atol_limits=1e-12):
    """All inverse-kinematics solutions of the leg for a foot position p.

    Solutions, in order (q₃ = +r, q₂ = a), (+r, π − a), (−r, −a), (−r, π + a)
    with a = asin(−y/r) (computed as atan2(−y, √(x² + z²))), r = ‖p‖, and
    q₁ = atan2(x/(q₃c₂), z/(q₃c₂))
    (computed as atan2(σx, σz) with σ = sign(q₃c₂), which never divides).
    Revolute angles are wrapped to the 2π-window centred on the middle of
    their limits (to (−π, π] without limits). A solution is valid when it lies
    within ``[lower − atol_limits, upper + atol_limits]``.

    Singular cases (see :func:`classify_target`): with c₂ = 0 (p on the y
    axis) q₁ is free and is set to the value in its limits closest to 0; at
    p = 0, q₃ = 0 and q₁, q₂ are free (set closest to 0). The solutions are
    still exact there (fk(q) = p) and never NaN, and so are their derivatives
    (forward and reverse mode; the free angle's derivative is 0); duplicates are
    all marked valid.

    Args:
        p: foot position, shape ``(3,)`` [m].
        lower, upper: joint limits ``(3,)`` [rad, rad, m] or None.
        tol: singularity threshold [m] (see :func:`classify_target`).

    Returns:
        (solutions ``(4, 3)``, valid ``(4,)`` bool).
    """
    p = jnp.asarray(p)
    if not jnp.issubdtype(p.dtype, jnp.floating):
        p = p.astype(jnp.result_type(float))
    dtype = p.dtype
    lo, hi = _limits(lower, upper, dtype)
    x, y, z = p[0], p[1], p[2]
    kind = classify_target(p, tol=tol)
    origin = kind == TargetKind.ORIGIN
    regular = kind == TargetKind.REGULAR
    # safe norms and atan2 arguments ('double where'): at the origin and on the y axis the
    # non-selected branches would otherwise give NaN derivatives in reverse mode
    r2 = x * x + y * y + z * z
    r = jnp.where(r2 > 0, jnp.sqrt(jnp.where(r2 > 0, r2, 1.0)), 0.0)
    # a = asin(−y/r), evaluated as atan2(−y, ρ) with ρ = √(x² + z²) = r|c₂|: same value,
    # no clipping needed and full precision next to c₂ = 0 (where asin loses half the digits)
    rho2 = x * x + z * z
    rho = jnp.where(rho2 > 0, jnp.sqrt(jnp.where(rho2 > 0, rho2, 1.0)), 0.0)
    a = jnp.where(origin, jnp.zeros_like(r), jnp.arctan2(jnp.where(origin, 1.0, -y), rho))
    x_s, z_s = jnp.where(regular, x, 0.0), jnp.where(regular, z, 1.0)
    centre = jnp.where(jnp.isfinite(lo + hi), 0.5 * (lo + hi), jnp.zeros_like(lo))
    # q1 free / q2 free: the admissible value closest to 0
    q_free = jnp.clip(jnp.zeros_like(lo), lo, hi)

    sols = []
    for sign_r, q2 in ((1.0, a), (1.0, jnp.pi - a), (-1.0, -a), (-1.0, jnp.pi + a)):
        q3 = sign_r * r
        q2 = jnp.where(origin, q_free[1], q2)
        c2 = jnp.cos(q2)
        sigma = jnp.where(sign_r * c2 >= 0, 1.0, -1.0).astype(dtype)
        q1 = jnp.arctan2(sigma * x_s, sigma * z_s)
        q1 = jnp.where(regular, q1, q_free[0])
        q1 = _wrap_near(q1, centre[0])
        q2 = _wrap_near(q2, centre[1])
        sols.append(jnp.stack([q1, q2, q3]))
    sols = jnp.stack(sols)
    valid = jnp.all((sols >= lo - atol_limits) & (sols <= hi + atol_limits), axis=1)
    return sols, valid


__all__ = [
    "screws",
    "M_home",
    "DEFAULT_LOWER",
    "DEFAULT_UPPER",
    "TargetKind",
    "fk",
    "fk_pose",
    "jacobian",
    "space_jacobian",
    "sample_joints",
    "sample_workspace",
    "classify_target",
    "ik_analytic",
]
