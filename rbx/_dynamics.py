"""Equations of motion derived from a System's energies by autodiff.

For a Lagrangian L(q, q̇) = T(q, q̇) − V(q) with T = ½ q̇ᵀ M(q) q̇:

    M(q) q̈ + C(q, q̇) q̇ + G(q) = τ + Q_nc(q, q̇)

Every function here takes one example (``q``, ``qd`` of shape ``(n,)``);
batch with ``jax.vmap``. All are differentiable in ``params`` and the state
and keep the input dtype.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from ._linalg import cholesky_solve
from ._system import PyTree, System

Array = jax.Array


def kinetic_energy(system: System, params: PyTree, q: Array, qd: Array) -> Array:
    """Kinetic energy T(q, q̇) [J]. ``q``, ``qd``: shape ``(n,)``."""
    return system.kinetic_energy(params, q, qd)


def potential_energy(system: System, params: PyTree, q: Array) -> Array:
    """Potential energy V(q) [J]. ``q``: shape ``(n,)``."""
    return system.potential_energy(params, q)


def total_energy(system: System, params: PyTree, q: Array, qd: Array) -> Array:
    """Mechanical energy E = T(q, q̇) + V(q) [J]."""
    return system.kinetic_energy(params, q, qd) + system.potential_energy(params, q)


def generalized_force(system: System, params: PyTree, q: Array, qd: Array) -> Array:
    """Non-conservative generalized force Q_nc(q, q̇), shape ``(n,)`` (zero if none)."""
    if system.generalized_force is None:
        return jnp.zeros_like(qd)
    return jnp.asarray(system.generalized_force(params, q, qd), dtype=qd.dtype).reshape(qd.shape)


def mass_matrix(system: System, params: PyTree, q: Array) -> Array:
    """Mass (inertia) matrix M(q) = ∂²T/∂q̇², shape ``(n, n)``.

    T is quadratic in q̇, so the Hessian is taken at q̇ = 0.
    """
    qd0 = jnp.zeros_like(q)
    return jax.hessian(system.kinetic_energy, argnums=2)(params, q, qd0)


def coriolis_matrix(system: System, params: PyTree, q: Array, qd: Array) -> Array:
    """Coriolis/centrifugal matrix in Christoffel form, shape ``(n, n)``.

        C_ij = Σ_k Γ_ijk q̇_k,   Γ_ijk = ½ (∂M_ij/∂q_k + ∂M_ik/∂q_j − ∂M_jk/∂q_i)

    With this choice Ṁ − 2C is skew-symmetric.
    """
    dM = jax.jacfwd(mass_matrix, argnums=2)(system, params, q)  # dM[i, j, k] = ∂M_ij/∂q_k
    return 0.5 * (
        jnp.einsum("ijk,k->ij", dM, qd)
        + jnp.einsum("ikj,k->ij", dM, qd)
        - jnp.einsum("jki,k->ij", dM, qd)
    )


def gravity_vector(system: System, params: PyTree, q: Array) -> Array:
    """Gravity (potential) force G(q) = ∂V/∂q, shape ``(n,)``."""
    return jax.grad(system.potential_energy, argnums=1)(params, q)


def bias_force(system: System, params: PyTree, q: Array, qd: Array) -> Array:
    """Bias force h = C(q, q̇) q̇ + G(q), shape ``(n,)``, without building C.

        h = (∂²T/∂q̇∂q) q̇ − ∂T/∂q + ∂V/∂q

    (one Jacobian-vector product of ∂T/∂q̇ along q̇).
    """
    T = system.kinetic_energy

    def p(q_):
        return jax.grad(T, argnums=2)(params, q_, qd)

    _, dp_dq_qd = jax.jvp(p, (q,), (qd,))
    dT_dq = jax.grad(T, argnums=1)(params, q, qd)
    return dp_dq_qd - dT_dq + gravity_vector(system, params, q)


def forward_dynamics(system: System, params: PyTree, q: Array, qd: Array, tau: Array) -> Array:
    """Joint accelerations q̈ from M q̈ = τ + Q_nc − C q̇ − G, shape ``(n,)``.

    Solved by Cholesky (no explicit inverse).

    Args:
        q, qd: state, shape ``(n,)``.
        tau: applied generalized force, shape ``(n,)`` (a scalar broadcasts).
    """
    tau = jnp.broadcast_to(jnp.asarray(tau, dtype=qd.dtype), qd.shape)
    M = mass_matrix(system, params, q)
    rhs = tau + generalized_force(system, params, q, qd) - bias_force(system, params, q, qd)
    return cholesky_solve(M, rhs)


def inverse_dynamics(system: System, params: PyTree, q: Array, qd: Array, qdd: Array) -> Array:
    """Generalized force τ = M q̈ + C q̇ + G − Q_nc that produces ``qdd``, shape ``(n,)``."""
    M = mass_matrix(system, params, q)
    return M @ qdd + bias_force(system, params, q, qd) - generalized_force(system, params, q, qd)
