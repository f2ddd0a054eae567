"""The slider-crank (1-RRPR linkage) of the coursework's Exercise 2.

Revolute joints at A (angle q₁ between AC and AB) and at B and C, a prismatic
joint of length q₃ = BC between B and C. A and C are l₁ apart, AB = l₂. With
A at the origin, C = (l₁, 0) and B = l₂ (cos q₁, sin q₁), the loop closes when

    φ(q) = q₃² − (l₁² + l₂² − 2 l₁ l₂ cos q₁) = 0,     q = (q₁, q₃)

The prismatic joint is the actuator (force f, speed q̇₃), q₁ the output:

- velocity: q̇₃ = (l₁ l₂ sin q₁ / q₃) q̇₁, so an actuator speed limit v
  gives the crank speed |q̇₁| = v q₃ / (l₁ l₂ |sin q₁|);
- torque (virtual work, τ₁ δq₁ = f δq₃): τ₁ = f l₁ l₂ sin q₁ / q₃;
- singular where sin q₁ = 0 (B on the line AC): q̇₃ = 0 for any q̇₁, the
  actuator transmits no torque and the q̇₁ needed is unbounded.

The closed forms live here; :func:`constraint` is also the input of the
generic closed-chain tools of :mod:`rbx.kinematics`, see :func:`solve_position`.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..core.internal import params_dataclass
from ..kinematics import dependent_velocity, independent_force, project_onto_constraint


@params_dataclass
class Params:
    """Slider-crank geometry.

    Attributes:
        l1: distance A–C (fixed frame) [m].
        l2: crank length A–B [m].
    """

    l1: float = 1.0
    l2: float = 0.5


def constraint(params: Params, q):
    """φ(q) = q₃² − (l₁² + l₂² − 2 l₁ l₂ cos q₁), shape ``(1,)`` [m²], q = (q₁ [rad], q₃ [m])."""
    q = jnp.asarray(q)
    l1, l2 = params.l1, params.l2
    return jnp.atleast_1d(q[1] ** 2 - (l1**2 + l2**2 - 2 * l1 * l2 * jnp.cos(q[0])))


def inverse_position(params: Params, q1, *, branch=1):
    """Actuator length for a crank angle: q₃ = ±√(l₁² + l₂² − 2 l₁ l₂ cos q₁) [m].

    Evaluated as √((l₁ − l₂)² + 4 l₁ l₂ sin²(q₁/2)) (no cancellation near q₁ = 0).
    ``branch=+1`` is the physical (q₃ ≥ 0) root, ``-1`` the mirrored one. Where
    q₃ = 0 (l₁ = l₂, q₁ = 0) q₃ = 2l|sin(q₁/2)| has a kink; its derivative is
    returned as 0 there (not NaN).
    """
    q1 = jnp.asarray(q1)
    l1, l2 = params.l1, params.l2
    s = jnp.sin(0.5 * q1)
    q3_sq = (l1 - l2) ** 2 + 4 * l1 * l2 * s * s
    zero = q3_sq <= 0
    return branch * jnp.where(zero, 0.0, jnp.sqrt(jnp.where(zero, 1.0, q3_sq)))


def forward_position(params: Params, q3, *, branch=1):
    """Crank angle(s) for an actuator length: q₁ = ±acos((l₁² + l₂² − q₃²)/(2 l₁ l₂)).

    Returns:
        (q₁ [rad] on the chosen ``branch`` (+1: B above AC, −1: below), valid):
        valid is False where |l₁ − l₂| ≤ |q₃| ≤ l₁ + l₂ fails (q₁ then the clipped
        value, 0 or π). At the reach boundaries |q₃| = l₁ ± l₂ the derivative
        dq₁/dq₃ is unbounded; it is returned as 0 there and outside (that of the
        clipped value), never inf or NaN.
    """
    q3 = jnp.asarray(q3)
    l1, l2 = params.l1, params.l2
    c = (l1**2 + l2**2 - q3**2) / (2 * l1 * l2)
    valid = jnp.abs(c) <= 1.0
    inside = jnp.abs(c) < 1.0
    q1_in = jnp.arccos(jnp.where(inside, c, 0.0))
    q1_edge = jnp.where(c >= 1.0, 0.0, jnp.pi).astype(q1_in.dtype)
    return branch * jnp.where(inside, q1_in, q1_edge), valid


def points(params: Params, q1):
    """Joint positions A, B, C in the plane, shape ``(3, 2)`` [m] (A at the origin, C on +x)."""
    q1 = jnp.asarray(q1)
    A = jnp.zeros(2, q1.dtype)
    B = params.l2 * jnp.stack([jnp.cos(q1), jnp.sin(q1)])
    C = jnp.stack([jnp.asarray(params.l1, q1.dtype), jnp.zeros((), q1.dtype)])
    return jnp.stack([A, B, C])


POINT_NAMES = ("A (crank pivot)", "B (crank pin)", "C (actuator pivot)")
"""Names of :func:`points`, in order."""


def _safe_q3(params, q1):
    q3 = inverse_position(params, q1)
    return jnp.where(q3 > 0, q3, jnp.ones_like(q3)), q3 > 0


def velocity_ratio(params: Params, q1):
    """dq₃/dq₁ = l₁ l₂ sin q₁ / q₃ [m/rad] (0 where q₃ = 0, l₁ = l₂ and q₁ = 0)."""
    q1 = jnp.asarray(q1)
    q3, ok = _safe_q3(params, q1)
    return jnp.where(ok, params.l1 * params.l2 * jnp.sin(q1) / q3, 0.0)


def crank_speed(params: Params, q1, q3_dot, *, margin=1e-9):
    """q̇₁ = q̇₃ q₃ / (l₁ l₂ sin q₁) [rad/s] for an actuator speed q̇₃ [m/s].

    Where singular (|sin q₁| ≤ margin) the crank speed is unbounded: +inf for
    q̇₃ ≥ 0, −inf for q̇₃ < 0 (never NaN; derivative 0 there).
    """
    k = velocity_ratio(params, q1)
    sing = is_singular(params, q1, margin=margin)
    q3_dot = jnp.asarray(q3_dot, k.dtype)
    unbounded = jnp.where(q3_dot >= 0, jnp.inf, -jnp.inf).astype(k.dtype)
    return jnp.where(sing, unbounded, q3_dot / jnp.where(sing, 1.0, k))


def max_crank_speed(params: Params, q1, actuator_speed_limit, *, margin=1e-9):
    """Crank speed reached at the actuator speed limit v: |q̇₁| = v q₃/(l₁ l₂ |sin q₁|) [rad/s].

    +inf where singular (|sin q₁| ≤ margin).
    """
    return jnp.abs(crank_speed(params, q1, jnp.abs(actuator_speed_limit), margin=margin))


def joint_torque(params: Params, q1, force):
    """Crank torque from an actuator force f [N] by virtual work: τ₁ = f l₁ l₂ sin q₁ / q₃ [N·m]."""
    return jnp.asarray(force) * velocity_ratio(params, q1)


def is_singular(params: Params, q1, *, margin=1e-9):
    """Whether |sin q₁| ≤ margin (B on the line AC: no torque transmitted, q̇₁ unbounded)."""
    del params
    return jnp.abs(jnp.sin(jnp.asarray(q1))) <= margin


def solve_position(params: Params, q_guess, *, free=(1,), tol=1e-12, max_iters=50):
    """Project q = (q₁, q₃) onto φ = 0 by Newton's method (generic closed-chain helper).

    ``free=(1,)`` solves for q₃ given q₁ (inverse position), ``free=(0,)`` for
    q₁ given q₃ (forward; the branch is the one the guess is nearest).
    Returns a :class:`rbx.kinematics.ProjectionResult`.
    """
    return project_onto_constraint(
        lambda q: constraint(params, q), q_guess, free=free, tol=tol, max_iters=max_iters
    )


def velocity_ratio_autodiff(params: Params, q):
    """dq₃/dq₁ = −(∂φ/∂q₃)⁻¹ ∂φ/∂q₁ from the constraint by autodiff, at q = (q₁, q₃) on φ = 0.

    +inf where ∂φ/∂q₃ = 2q₃ = 0 (see :func:`rbx.kinematics.dependent_velocity`).
    """
    return dependent_velocity(lambda q_: constraint(params, q_), q, independent=(0,))[0, 0]


def joint_torque_autodiff(params: Params, q, force):
    """τ₁ = (dq₃/dq₁) f from the constraint by autodiff (virtual work), at q on φ = 0."""
    return independent_force(
        lambda q_: constraint(params, q_), q, jnp.atleast_1d(force), independent=(0,)
    )[0]


__all__ = [
    "Params",
    "constraint",
    "forward_position",
    "inverse_position",
    "points",
    "velocity_ratio",
    "crank_speed",
    "max_crank_speed",
    "joint_torque",
    "is_singular",
    "solve_position",
    "velocity_ratio_autodiff",
    "joint_torque_autodiff",
]
