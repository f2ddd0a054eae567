"""TVLQR against a numpy Riccati recursion on Jacobians of scipy's integration of the pendulum."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.tree_util import Partial
from scipy.integrate import solve_ivp

from rbx.control import open_loop_rollout, rk4_dynamics, tvlqr, tvlqr_feedback, tvlqr_input
from rbx.systems import pendulum

J, ML, B_VISC, G = 0.19, 0.383, 0.03, 9.81
H, N = 0.02, 60
Q, R, QF = np.diag([10.0, 1.0]), np.array([[0.5]]), np.diag([50.0, 5.0])


def _flow(x, u):
    """Exact one-step flow of J θ̈ + b θ̇ + m l g sin θ = u (hand-written), scipy at rtol 1e-12."""
    f = lambda t, y: [y[1], (u - B_VISC * y[1] - ML * G * np.sin(y[0])) / J]
    return solve_ivp(f, (0, H), x, rtol=1e-12, atol=1e-13, method="DOP853").y[:, -1]


def _jacobians(x, u, eps=1e-5):
    A = np.zeros((2, 2))
    for i in range(2):
        d = np.zeros(2)
        d[i] = eps
        A[:, i] = (_flow(x + d, u) - _flow(x - d, u)) / (2 * eps)
    Bm = ((_flow(x, u + eps) - _flow(x, u - eps)) / (2 * eps))[:, None]
    return A, Bm


def _riccati(As, Bs):
    P, Ks, Ps = QF, [], [QF]
    for A, Bm in zip(As[::-1], Bs[::-1], strict=True):
        K = np.linalg.solve(R + Bm.T @ P @ Bm, Bm.T @ P @ A)
        P = Q + A.T @ P @ (A - Bm @ K)
        Ks.append(K)
        Ps.append(P)
    return np.array(Ks[::-1]), np.array(Ps[::-1])


def test_tvlqr_matches_riccati_on_scipy_flow_jacobians():
    p = pendulum.Params(mass=ML / 0.5, length=0.5, inertia=J, damping=B_VISC)
    F = rk4_dynamics(pendulum.system, p, dt=H, substeps=4)
    t = H * np.arange(N)
    U = jnp.asarray(1.2 * np.sin(2.0 * t) + 0.3)[:, None]
    X = open_loop_rollout(F, jnp.array([0.2, 0.0]), U)
    design = tvlqr(F, X, U, Q, R, QF)
    X_np, U_np = np.asarray(X), np.asarray(U)
    As, Bs = zip(*(_jacobians(X_np[k], U_np[k, 0]) for k in range(N)), strict=True)
    K_ref, P_ref = _riccati(As, Bs)
    # 4 RK4 substeps of h/4 vs the exact flow: ~1e-9 per step; central differences ~1e-10
    np.testing.assert_allclose(design.P, P_ref, rtol=2e-6)
    np.testing.assert_allclose(design.K, K_ref, rtol=2e-6, atol=1e-8)
    # the nominal passes through the law unchanged; a deviation is fed back
    np.testing.assert_allclose(tvlqr_input(design, 3, X[3]), U[3], atol=1e-14)
    dx = jnp.array([0.01, -0.02])
    np.testing.assert_allclose(tvlqr_input(design, 3, X[3] + dx), U[3] - K_ref[3] @ dx, rtol=1e-5)


def test_tvlqr_upright_is_finite():
    p = pendulum.Params(mass=ML / 0.5, length=0.5, inertia=J)
    F = rk4_dynamics(pendulum.system, p, dt=H)
    X = jnp.tile(jnp.array([np.pi, 0.0]), (N + 1, 1))
    design = tvlqr(F, X, jnp.zeros((N, 1)), Q, R, QF)
    assert np.all(np.isfinite(design.K)) and np.all(np.isfinite(design.P))
    # at the fixed upright, far from the horizon's end, K approaches the infinite-horizon gain
    assert np.allclose(design.K[0], design.K[1], rtol=1e-3)


def _double_integrator(h, x, u):
    """Exact zero-order-hold flow of q̈ = u over h."""
    return jnp.array([x[0] + h * x[1] + 0.5 * h**2 * u[0], x[1] + h * u[0]])


def test_tvlqr_feedback_interpolates_the_reference_between_knots():
    h, n = 0.1, 8
    F = Partial(_double_integrator, h)
    U = jnp.asarray(np.linspace(-1.0, 2.0, n))[:, None]
    X = open_loop_rollout(F, jnp.array([0.3, -0.2]), U)
    design = tvlqr(F, X, U, Q, R, QF)
    Xn, Un, K = np.asarray(X), np.asarray(U), np.asarray(design.K)
    feedback = jax.jit(lambda t, x: tvlqr_feedback(design, t, x, dt=h))
    for k in (0, 3, n - 1):
        # at the knots: the discrete law
        np.testing.assert_allclose(
            feedback(k * h, X[k] + 0.01),
            tvlqr_input(design, k, X[k] + 0.01),
            atol=1e-14,
        )
        # on the exact motion x(t_k + τ) under the held input, the reference x̄(t) is the
        # chord between the knots: q − q̄ = ½ u τ (τ − h), q̇ − q̄̇ = 0 (closed form)
        for tau in (0.25 * h, 0.5 * h, 0.9 * h):
            u, (q, qd) = Un[k, 0], Xn[k]
            x = jnp.array([q + qd * tau + 0.5 * u * tau**2, qd + u * tau])
            expected = u - K[k, 0, 0] * 0.5 * u * tau * (tau - h)
            got = feedback(k * h + tau, x)
            np.testing.assert_allclose(got, [expected], rtol=1e-12, atol=1e-14)
    # past the horizon: the last input about the final state; the bounds clip
    late = feedback(2 * n * h, X[-1])
    np.testing.assert_allclose(late, U[-1], atol=1e-14)
    assert float(tvlqr_feedback(design, 0.0, X[0] + 10.0, dt=h, lower=-0.5, upper=0.5)[0]) == -0.5


def test_weights_that_make_the_recursion_singular_are_refused():
    # R = 0 with Q_f = 0 makes R + B_Nᵀ P_N B_N = 0: the gains came back NaN without a word
    p = pendulum.Params(mass=ML / 0.5, length=0.5, inertia=J, damping=B_VISC)
    F = rk4_dynamics(pendulum.system, p, dt=H)
    U = jnp.zeros((5, 1))
    X = open_loop_rollout(F, jnp.array([0.2, 0.0]), U)
    with pytest.raises(ValueError, match=r"R must be positive definite.*eigenvalue is 0"):
        tvlqr(F, X, U, Q, np.zeros((1, 1)), np.zeros((2, 2)))
    with pytest.raises(ValueError, match="Qf must be positive semidefinite"):
        tvlqr(F, X, U, Q, R, np.diag([1.0, -1.0]))
    with pytest.raises(ValueError, match=r"Q must have shape \(2, 2\)"):
        tvlqr(F, X, U, np.eye(3), R, QF)
    with pytest.raises(ValueError, match="R must be finite and symmetric"):
        tvlqr(F, X, U, Q, np.array([[np.nan]]), QF)
    design = tvlqr(F, X, U, [10.0, 1.0], 0.5, QF)  # diagonal and scalar forms are accepted
    assert np.all(np.isfinite(design.K))
