"""Closed kinematic chains given by holonomic constraints φ(q) = 0.

A mechanism with coordinates q ``(n,)`` and m independent constraints
φ(q) ``(m,)`` has n − m degrees of freedom. From φ alone (its Jacobian
J = ∂φ/∂q by autodiff) this module gives

- :func:`project_onto_constraint`: Newton projection of a guess onto φ = 0, moving only the
  chosen coordinates (the minimum-norm step Δq_F = −J_Fᵀ(J_F J_Fᵀ)⁻¹ φ);
- :func:`dependent_velocity`: q̇_d = −J_d⁻¹ J_i q̇_i, the velocity map from
  the independent coordinates i to the dependent ones d;
- :func:`independent_force`: τ_i = (∂q_d/∂q_i)ᵀ f_d, the generalised force
  on the independent coordinates produced by forces on the dependent ones
  (virtual work: τ_iᵀ δq_i = f_dᵀ δq_d).

Singular configurations (J_d singular) give unbounded velocity maps; use
:func:`constraint_singularity` to detect them.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from ._rotations import _safe_norm


def constraint_jacobian(constraint, q):
    """J = ∂φ/∂q by forward-mode autodiff, shape ``(m, n)``; ``constraint(q) -> (m,)``."""
    return jax.jacfwd(constraint)(jnp.asarray(q))


class ProjectionResult(NamedTuple):
    """Result of :func:`project_onto_constraint`.

    Attributes:
        q: projected coordinates ``(n,)``.
        residual: ‖φ(q)‖.
        iterations: Newton iterations used (int32).
        converged: residual ≤ tol (bool).
    """

    q: jax.Array
    residual: jax.Array
    iterations: jax.Array
    converged: jax.Array


def project_onto_constraint(
    constraint, q0, *, free=None, tol=1e-12, max_iters=50, regularization=1e-14
):
    """Newton projection of q0 onto the constraint manifold φ(q) = 0.

        q_F ← q_F − J_Fᵀ (J_F J_Fᵀ + ε I)⁻¹ φ(q)

    iterated until ‖φ‖ ≤ tol or ``max_iters``; coordinates not in ``free`` stay fixed.

    Args:
        constraint: ``φ(q) -> (m,)``.
        q0: initial guess ``(n,)`` (its fixed coordinates are kept).
        free: static tuple of indices that may move (default all).
        tol: tolerance on ‖φ‖; max_iters: iteration cap; regularization: ε.

    Returns:
        :class:`ProjectionResult`.
    """
    q0 = jnp.asarray(q0)
    n = q0.shape[0]
    idx = jnp.asarray(tuple(range(n)) if free is None else tuple(free))

    def cond(s):
        q, res, it = s
        return (res > tol) & (it < max_iters)

    def body(s):
        q, _, it = s
        phi = jnp.atleast_1d(constraint(q))
        J = jnp.atleast_2d(constraint_jacobian(constraint, q))[:, idx]
        A = J @ J.T + regularization * jnp.eye(J.shape[0], dtype=q.dtype)
        dq = J.T @ jnp.linalg.solve(A, phi)
        q = q.at[idx].add(-dq)
        res = _safe_norm(jnp.atleast_1d(constraint(q)))
        return q, res, it + 1

    res0 = _safe_norm(jnp.atleast_1d(constraint(q0)))
    q, res, it = jax.lax.while_loop(cond, body, (q0, res0, jnp.asarray(0, jnp.int32)))
    return ProjectionResult(q, res, it, res <= tol)


def _split(constraint, q, independent):
    q = jnp.asarray(q)
    n = q.shape[0]
    ind = tuple(independent)
    dep = tuple(i for i in range(n) if i not in ind)
    J = jnp.atleast_2d(constraint_jacobian(constraint, q))
    if J.shape[0] != len(dep):
        raise ValueError(f"{J.shape[0]} constraints but {len(dep)} dependent coordinates")
    return J[:, jnp.asarray(dep)], J[:, jnp.asarray(ind)]


def dependent_velocity(constraint, q, *, independent):
    """∂q_d/∂q_i = −J_d⁻¹ J_i, shape ``(n − k, k)``, so that q̇_d = (∂q_d/∂q_i) q̇_i.

    Where J_d is singular (det J_d = 0, see :func:`constraint_singularity`) the
    dependent velocities are not determined by the independent ones and the map
    is unbounded: every entry is then +inf (never NaN), with derivative 0.

    Args:
        constraint: ``φ(q) -> (m,)`` with m = n − k.
        q: a configuration on the constraint ``(n,)``.
        independent: static tuple of the k independent coordinate indices.
    """
    Jd, Ji = _split(constraint, q, independent)
    singular = jnp.linalg.det(Jd) == 0
    eye = jnp.eye(Jd.shape[0], dtype=Jd.dtype)
    G = -jnp.linalg.solve(jnp.where(singular, eye, Jd), Ji)
    return jnp.where(singular, jnp.inf, G)


def independent_force(constraint, q, f_dependent, *, independent):
    """τ_i = (∂q_d/∂q_i)ᵀ f_d ``(k,)``: the force on the independent coordinates that balances
    (by virtual work) the forces f_d ``(n − k,)`` acting on the dependent ones.

    Where J_d is singular the map is unbounded (see :func:`dependent_velocity`): +inf.
    """
    Jd, Ji = _split(constraint, q, independent)
    singular = jnp.linalg.det(Jd) == 0
    eye = jnp.eye(Jd.shape[0], dtype=Jd.dtype)
    G = -jnp.linalg.solve(jnp.where(singular, eye, Jd), Ji)
    tau = G.T @ jnp.atleast_1d(jnp.asarray(f_dependent, G.dtype))
    return jnp.where(singular, jnp.inf, tau)


def constraint_singularity(constraint, q, *, independent):
    """|det J_d| (J_d = ∂φ/∂q_d): zero where the dependent coordinates are not determined."""
    Jd, _ = _split(constraint, q, independent)
    return jnp.abs(jnp.linalg.det(Jd))
