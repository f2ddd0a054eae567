"""Time-varying LQR along a trajectory: the discrete Riccati recursion of the linearised map.

Along a nominal (x̄_k, ū_k), k = 0…N, of x_{k+1} = F(x_k, u_k) (e.g.
:func:`rbx.control.rk4_dynamics`, the zero-order-hold RK4 map of rbx's
forward dynamics) the deviations δx, δu obey δx_{k+1} ≈ A_k δx_k + B_k δu_k
with A_k = ∂F/∂x, B_k = ∂F/∂u by ``jax.jacfwd``. The cost
Σ δx_kᵀ Q δx_k + δu_kᵀ R δu_k + δx_Nᵀ Q_f δx_N is minimised by
δu_k = −K_k δx_k with, backwards from P_N = Q_f,

    K_k = (R + B_kᵀ P_{k+1} B_k)⁻¹ B_kᵀ P_{k+1} A_k
    P_k = Q + A_kᵀ P_{k+1} (A_k − B_k K_k).

This is the exact optimum of the sampled-data (zero-order-hold) problem the
controller solves at its update period h, not an approximation of the
continuous Riccati ODE (which it approaches as h → 0).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core import Array
from ._discrete import dynamics_state_space


class TVLQR(NamedTuple):
    """A time-varying LQR design along a nominal trajectory.

    Attributes:
        K: gains, shape ``(N, m, 2n)``: u_k = ū_k − K_k (x − x̄_k).
        P: cost-to-go matrices, shape ``(N+1, 2n, 2n)`` (P_N = Q_f).
        X: nominal states, shape ``(N+1, 2n)``.
        U: nominal inputs, shape ``(N, m)``.
    """

    K: Array
    P: Array
    X: Array
    U: Array


def _weights(W, size, dtype):
    W = jnp.asarray(W, dtype)
    return jnp.diag(jnp.broadcast_to(W, (size,))) if W.ndim < 2 else W


def _check_weight(name, W, size, definite):
    """Raise ValueError unless W (``(size, size)``, or a diagonal ``(size,)`` / scalar) is
    finite, symmetric and positive (semi)definite; traced weights pass unchecked."""
    if any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(W)):
        return
    W = np.asarray(W, float)
    M = np.diag(np.broadcast_to(W, (size,))) if W.ndim < 2 else W
    if M.shape != (size, size):
        raise ValueError(f"{name} must have shape ({size}, {size}) or ({size},), got {W.shape}")
    if not np.all(np.isfinite(M)) or not np.allclose(M, M.T, rtol=1e-12, atol=0):
        raise ValueError(f"{name} must be finite and symmetric, got {M.tolist()}")
    low = float(np.linalg.eigvalsh(M).min())
    scale = float(np.abs(M).max())
    if (definite and low <= 0) or (not definite and low < -1e-12 * scale):
        kind = "positive definite" if definite else "positive semidefinite"
        raise ValueError(f"{name} must be {kind}; its smallest eigenvalue is {low:.3g}")


@jax.jit
def _tvlqr(dynamics, X, U, Q, R, Qf):
    nx, m = X.shape[1], U.shape[1]
    Q, Qf, R = _weights(Q, nx, X.dtype), _weights(Qf, nx, X.dtype), _weights(R, m, X.dtype)
    A, B = jax.vmap(jax.jacfwd(dynamics, argnums=(0, 1)))(X[:-1], U)

    def step(P, AB):
        A_k, B_k = AB
        K = jnp.linalg.solve(R + B_k.T @ P @ B_k, B_k.T @ P @ A_k)
        P_new = Q + A_k.T @ P @ (A_k - B_k @ K)
        return 0.5 * (P_new + P_new.T), (K, P_new)

    _, (K, P) = jax.lax.scan(step, Qf, (A, B), reverse=True)
    return TVLQR(K, jnp.concatenate([P, Qf[None]], axis=0), X, U)


def tvlqr(dynamics, X: Array, U: Array, Q, R, Qf) -> TVLQR:
    """Discrete TVLQR along (X, U) of ``dynamics`` (see the module docstring).

    Args:
        dynamics: ``F(x, u) -> x⁺`` (a :class:`~jax.tree_util.Partial`).
        X: nominal states, shape ``(N+1, 2n)``; U: nominal inputs ``(N, m)``.
        Q, Qf: state weights ``(2n, 2n)`` or ``(2n,)``, symmetric positive
            semidefinite; R: input weight ``(m, m)`` or ``(m,)``, symmetric
            positive definite (so every R + B_kᵀ P_{k+1} B_k is invertible).
            Concrete weights that are not raise ValueError naming the weight;
            traced ones are not checked.
    """
    space = dynamics_state_space(dynamics)
    if space is not None and space.configuration is not None:
        raise ValueError(
            "tvlqr takes dynamics on a flat state (x ∈ ℝ^{2n}); these step a state whose "
            f"configuration lives on {space.configuration.name} (use ilqr, whose gains "
            "act on x ⊖ x̄)"
        )
    X, U = jnp.asarray(X), jnp.asarray(U)
    nx, m = X.shape[1], U.shape[1]
    _check_weight("Q", Q, nx, definite=False)
    _check_weight("Qf", Qf, nx, definite=False)
    _check_weight("R", R, m, definite=True)
    return _tvlqr(dynamics, X, U, Q, R, Qf)


def tvlqr_input(design: TVLQR, k, x: Array, *, lower=-jnp.inf, upper=jnp.inf) -> Array:
    """u = clip(ū_k − K_k (x − x̄_k), lo, hi) at step k (an int or traced index; k ≥ N holds N−1)."""
    k = jnp.clip(k, 0, design.U.shape[0] - 1)
    u = design.U[k] - design.K[k] @ (x - design.X[k])
    return jnp.clip(u, lower, upper)


def tvlqr_feedback(design: TVLQR, t, x: Array, *, dt, lower=-jnp.inf, upper=jnp.inf) -> Array:
    """The design as continuous-time feedback: u(t) = clip(ū_k − K_k (x − x̄(t)), lo, hi).

        k = ⌊t/h⌋,   x̄(t) = x̄_k + (t/h − k)(x̄_{k+1} − x̄_k)   (h = ``dt``)

    For a controller evaluated at every integrator stage (``rbx.simulate``)
    rather than held over the period: the input ū_k is held, the reference
    state moves between the knots. Comparing x(t) with the knot x̄_k instead
    reads the nominal motion over the period, (t − t_k) ẋ, as an error and
    pushes against it (an O(h K ẋ) input bias: 0.1 rad and ~0.3 N·m within
    one 20 ms period of a pendulum swinging at 5 rad/s). Shapes: t scalar
    [s], x ``(2n,)``, returns ``(m,)``; t ≥ N h holds the last knot's input
    and x̄_N.
    """
    N = design.U.shape[0]
    s = jnp.asarray(t) / dt
    k = jnp.clip(jnp.floor(s + 1e-9).astype(int), 0, N - 1)
    a = jnp.clip(s - k, 0.0, 1.0)
    x_ref = (1.0 - a) * design.X[k] + a * design.X[k + 1]
    u = design.U[k] - design.K[k] @ (x - x_ref)
    return jnp.clip(u, lower, upper)
