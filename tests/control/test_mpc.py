"""Receding-horizon MPC: on a linear-quadratic problem each applied input is −K₀⁽ᴴ⁾ x,
the first gain of the H-step Riccati recursion (numpy)."""

import jax.numpy as jnp
import numpy as np
from jax.tree_util import Partial

from rbx.control import quadratic_cost, simulate_mpc, terminal_quadratic_cost

A = np.array([[1.0, 0.1], [-0.3, 1.02]])
B = np.array([[0.0], [0.1]])
Q, R, QF = np.diag([1.0, 0.2]), np.array([[0.5]]), np.diag([3.0, 1.0])


def _linear(A, B, x, u):
    return A @ x + B @ u


def test_linear_mpc_applies_the_first_riccati_gain():
    H, steps = 15, 20
    P = QF
    for _ in range(H):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        P = Q + A.T @ P @ (A - B @ K)
    F = Partial(_linear, jnp.asarray(A), jnp.asarray(B))
    l = quadratic_cost(Q=Q, R=R, x_ref=jnp.zeros(2))
    lf = terminal_quadratic_cost(Q=QF, x_ref=jnp.zeros(2))
    out = simulate_mpc(
        F, F, l, lf, jnp.array([1.0, 0.5]), jnp.zeros((H, 1)), steps=steps, iterations=3
    )
    x = np.array([1.0, 0.5])
    for k in range(steps):
        u = -K @ x
        np.testing.assert_allclose(out.U[k], u, atol=1e-10)
        x = A @ x + B @ u
    np.testing.assert_allclose(out.X[-1], x, atol=1e-10)
