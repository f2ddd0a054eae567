"""Receding-horizon MPC: on a linear-quadratic problem each applied input is −K₀⁽ᴴ⁾ x,
the first gain of the H-step Riccati recursion (numpy)."""

import jax.numpy as jnp
import numpy as np
import pytest
from jax.tree_util import Partial

from rbx.control import ilqr, quadratic_cost, simulate_mpc, terminal_quadratic_cost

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
    assert np.all(np.asarray(out.converged))  # 3 iterations solve each LQ problem
    assert out.iterations.shape == (steps,) and out.predicted_cost.shape == (steps,)


def test_unconverged_solves_are_flagged_and_their_first_input_applied():
    # one iteration with both convergence tests at 0 cannot converge: every period is
    # flagged, and what is applied is the first input of that one-iteration solve
    H, steps = 15, 6
    F = Partial(_linear, jnp.asarray(A), jnp.asarray(B))
    l = quadratic_cost(Q=Q, R=R, x_ref=jnp.zeros(2))
    lf = terminal_quadratic_cost(Q=QF, x_ref=jnp.zeros(2))
    x0, U0 = jnp.array([1.0, 0.5]), jnp.zeros((H, 1))
    kw = dict(lower=-0.3, upper=0.3, tolerance=0.0, step_tolerance=0.0)
    out = simulate_mpc(F, F, l, lf, x0, U0, steps=steps, iterations=1, **kw)
    assert not np.any(np.asarray(out.converged))
    np.testing.assert_array_equal(out.iterations, np.ones(steps))
    first = ilqr(F, l, lf, x0, U0, max_iterations=1, **kw)
    assert not bool(first.converged)
    np.testing.assert_array_equal(out.U[0], first.U[0])
    assert float(out.predicted_cost[0]) == float(first.cost)
    assert np.all(np.isfinite(out.X)) and np.all(np.abs(np.asarray(out.U)) <= 0.3)
    # with the default tests and enough iterations the same loop converges every period
    ok = simulate_mpc(F, F, l, lf, x0, U0, steps=steps, iterations=20, lower=-0.3, upper=0.3)
    assert np.all(np.asarray(ok.converged))


def test_unordered_bounds_are_refused():
    F = Partial(_linear, jnp.asarray(A), jnp.asarray(B))
    l = quadratic_cost(Q=Q, R=R, x_ref=jnp.zeros(2))
    lf = terminal_quadratic_cost(Q=QF, x_ref=jnp.zeros(2))
    with pytest.raises(ValueError, match="lower must be <= upper"):
        simulate_mpc(F, F, l, lf, jnp.ones(2), jnp.zeros((5, 1)), steps=2, lower=1.0, upper=0.0)
