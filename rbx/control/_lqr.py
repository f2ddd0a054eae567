"""Linearisation by autodiff and the continuous-time LQR (pure JAX Riccati solve)."""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core import Array, PyTree
from ..core.internal import System, forward_dynamics, inverse_dynamics


@functools.partial(jax.jit, static_argnames=("system",))
def linearize(
    system: System, params: PyTree, q_eq: Array, qd_eq=None, tau_eq=None
) -> tuple[Array, Array]:
    """State-space Jacobians of ẋ = f(x, τ), x = (q, q̇), at (x_eq, τ_eq).

        f(x, τ) = (q̇, FD(q, q̇, τ)),   A = ∂f/∂x,   B = ∂f/∂τ

    by ``jax.jacfwd`` (no hand-written derivative).

    Args:
        system, params: the system.
        q_eq: configuration, shape ``(n,)``.
        qd_eq: velocity, shape ``(n,)`` (default zero).
        tau_eq: input, shape ``(n,)`` (default the holding torque
            ID(q_eq, q̇_eq, 0), which makes (x_eq, τ_eq) an equilibrium when
            q̇_eq = 0).

    Returns:
        A of shape ``(2n, 2n)`` [1/s, 1/s²], B of shape ``(2n, n)``.
    """
    q_eq = jnp.atleast_1d(jnp.asarray(q_eq))
    n = q_eq.shape[0]
    qd_eq = jnp.zeros_like(q_eq) if qd_eq is None else jnp.asarray(qd_eq, q_eq.dtype)
    if tau_eq is None:
        tau_eq = inverse_dynamics(system, params, q_eq, qd_eq, jnp.zeros_like(q_eq))
    tau_eq = jnp.asarray(tau_eq, q_eq.dtype).reshape(n)

    def f(x, u):
        q, qd = x[:n], x[n:]
        return jnp.concatenate([qd, forward_dynamics(system, params, q, qd, u)])

    x_eq = jnp.concatenate([q_eq, qd_eq])
    A = jax.jacfwd(f, argnums=0)(x_eq, tau_eq)
    B = jax.jacfwd(f, argnums=1)(x_eq, tau_eq)
    return A, B


def _lyapunov(A: Array, C: Array) -> Array:
    """Solve Aᵀ X + X A = −C (small n, by the Kronecker form)."""
    n = A.shape[0]
    eye = jnp.eye(n, dtype=A.dtype)
    K = jnp.kron(eye, A.T) + jnp.kron(A.T, eye)
    x = jnp.linalg.solve(K, -C.T.reshape(-1))  # column-major vec
    X = x.reshape(n, n).T
    return 0.5 * (X + X.T)


@functools.partial(jax.jit, static_argnames=("sign_iterations", "newton_steps"))
def _care(A, B, Q, R, sign_iterations, newton_steps):
    m = A.shape[0]
    dtype = A.dtype
    S = B @ jnp.linalg.solve(R, B.T)
    H = jnp.block([[A, -S], [-Q, -A.T]])

    def body(_, Z):
        Zi = jnp.linalg.inv(Z)
        _, logdet = jnp.linalg.slogdet(Z)
        c = jnp.exp(logdet / (2 * m))
        return 0.5 * (Z / c + c * Zi)

    W = jax.lax.fori_loop(0, sign_iterations, body, H)
    eye = jnp.eye(m, dtype=dtype)
    lhs = jnp.concatenate([W[:m, m:], W[m:, m:] + eye], axis=0)
    rhs = -jnp.concatenate([W[:m, :m] + eye, W[m:, :m]], axis=0)
    X = jnp.linalg.lstsq(lhs, rhs)[0]
    X = 0.5 * (X + X.T)
    for _ in range(newton_steps):
        K = jnp.linalg.solve(R, B.T @ X)
        Ac = A - B @ K
        X = _lyapunov(Ac, Q + K.T @ R @ K)
    return X, _care_ok(A, B, Q, R, X)


def _care_ok(A, B, Q, R, X):
    """(X finite, relative CARE residual ≤ √ε, A − B R⁻¹BᵀX Hurwitz): the last by a
    Lyapunov certificate, Acᵀ P + P Ac = −I with P ≻ 0 (no eigenvalue solver)."""
    dtype = X.dtype
    K = jnp.linalg.solve(R, B.T @ X)
    res = A.T @ X + X @ A - X @ B @ K + Q
    size = jnp.linalg.norm(Q) + 2 * jnp.linalg.norm(A) * jnp.linalg.norm(X)
    size = size + jnp.linalg.norm(B @ K) * jnp.linalg.norm(X)
    small = jnp.linalg.norm(res) <= jnp.sqrt(jnp.finfo(dtype).eps) * size
    P = _lyapunov(A - B @ K, jnp.eye(A.shape[0], dtype=dtype))
    hurwitz = jnp.all(jnp.isfinite(jnp.linalg.cholesky(P)))
    return jnp.all(jnp.isfinite(X)) & small & hurwitz


def _traced(*xs) -> bool:
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(xs))


def solve_continuous_are(
    A: Array, B: Array, Q: Array, R: Array, *, sign_iterations: int = 60, newton_steps: int = 3
) -> Array:
    """Stabilising solution X of the continuous algebraic Riccati equation.

        Aᵀ X + X A − X B R⁻¹ Bᵀ X + Q = 0

    Pure JAX: the matrix-sign function of the Hamiltonian
    H = [[A, −B R⁻¹ Bᵀ], [−Q, −Aᵀ]] (scaled Newton iteration
    Z ← ½ (Z/c + c Z⁻¹), c = |det Z|^{1/2n}) gives the stable invariant
    subspace [I; X] from (W + I) [I; X] = 0, W = sign(H); a few
    Newton–Kleinman steps (Lyapunov solves) then polish X. A stabilising
    solution exists when (A, B) is stabilisable, (Q^{1/2}, A) detectable
    (no eigenvalue of H on the imaginary axis) and R ≻ 0.

    The result is checked: X finite, the residual ‖AᵀX + XA − XBR⁻¹BᵀX + Q‖_F at
    most √ε times the norms of its terms, and A − BR⁻¹BᵀX Hurwitz (by the
    Lyapunov certificate Acᵀ P + P Ac = −I, P ≻ 0). With concrete inputs a
    failed check raises ValueError; under ``jit`` / ``vmap`` it cannot, and
    :attr:`LQR.converged` of :func:`lqr_design` carries it.

    Args:
        A: shape ``(m, m)``; B: shape ``(m, k)``; Q: ``(m, m)`` ⪰ 0; R: ``(k, k)`` ≻ 0.
        sign_iterations, newton_steps: iteration counts (static).

    Returns:
        X, shape ``(m, m)``, symmetric positive semidefinite.
    """
    A, B, Q, R = (jnp.asarray(x) for x in (A, B, Q, R))
    dtype = jnp.result_type(A, B, Q, R)
    A, B, Q, R = (x.astype(dtype) for x in (A, B, Q, R))
    X, ok = _care(A, B, Q, R, int(sign_iterations), int(newton_steps))
    if not _traced(X) and not bool(ok):
        raise ValueError(
            "solve_continuous_are: no stabilising solution found for these (A, B, Q, R) "
            f"(X finite: {bool(jnp.all(jnp.isfinite(X)))}); it needs (A, B) stabilisable, "
            "(Q^1/2, A) detectable (no eigenvalue of the Hamiltonian on the imaginary axis) "
            "and R positive definite"
        )
    return X


class LQR(NamedTuple):
    """An LQR design about an equilibrium.

    Attributes:
        K: gain, τ = τ_eq − K (x − x_eq), shape ``(n, 2n)``.
        P: Riccati solution (cost-to-go xᵀ P x), shape ``(2n, 2n)``.
        A, B: the linearisation, shapes ``(2n, 2n)``, ``(2n, n)``.
        q_eq: equilibrium configuration, shape ``(n,)``.
        tau_eq: equilibrium input, shape ``(n,)``.
        converged: P is a stabilising Riccati solution: finite, relative residual
            ≤ √ε, A − BK Hurwitz (see :func:`solve_continuous_are`).
    """

    K: Array
    P: Array
    A: Array
    B: Array
    q_eq: Array
    tau_eq: Array
    converged: Array


def lqr_gain(A: Array, B: Array, Q: Array, R: Array) -> tuple[Array, Array]:
    """Continuous LQR: K = R⁻¹ Bᵀ X with X from :func:`solve_continuous_are` (which
    raises for concrete inputs without a stabilising solution); returns (K, X)."""
    X = solve_continuous_are(A, B, Q, R)
    return jnp.linalg.solve(jnp.asarray(R, X.dtype), jnp.asarray(B, X.dtype).T @ X), X


@functools.partial(jax.jit, static_argnames=("system",))
def lqr_design(system: System, params: PyTree, *, q_eq, Q, R) -> LQR:
    """Linearise about (q_eq, q̇ = 0) with :func:`linearize` and solve the LQR.

    Minimises ∫ (x̃ᵀ Q x̃ + τ̃ᵀ R τ̃) dt for x̃ = (q − q_eq, q̇), τ̃ = τ − τ_eq.
    ``LQR.converged`` is False when the Riccati solve found no stabilising
    solution (see :func:`solve_continuous_are`; e.g. an uncontrollable unstable mode).

    Args:
        system, params: the system (design-time params).
        q_eq: equilibrium configuration, shape ``(n,)`` (e.g. the upright π).
        Q: state weight, shape ``(2n, 2n)`` or ``(2n,)`` (diagonal).
        R: input weight, shape ``(n, n)`` or ``(n,)`` (diagonal).
    """
    q_eq = jnp.atleast_1d(jnp.asarray(q_eq))
    n = q_eq.shape[0]
    tau_eq = inverse_dynamics(system, params, q_eq, jnp.zeros_like(q_eq), jnp.zeros_like(q_eq))
    A, B = linearize(system, params, q_eq, tau_eq=tau_eq)
    Q = jnp.asarray(Q, A.dtype)
    R = jnp.asarray(R, A.dtype)
    Q = jnp.diag(Q) if Q.ndim < 2 else Q
    R = jnp.diag(jnp.broadcast_to(R, (n,))) if R.ndim < 2 else R
    P, ok = _care(A, B, Q, R, 60, 3)
    K = jnp.linalg.solve(R, B.T @ P)
    return LQR(K, P, A, B, q_eq, tau_eq, ok)
