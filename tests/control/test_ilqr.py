"""iLQR / DDP against independent references: the discrete Riccati recursion (numpy),
scipy's bounded QP solver, and first-order (KKT) optimality by autodiff through the rollout."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.tree_util import Partial
from scipy.optimize import minimize

from rbx.control import (
    box_qp,
    control_gradient,
    ddp,
    ilqr,
    kkt_residual,
    quadratic_cost,
    rk4_dynamics,
    terminal_quadratic_cost,
    terminal_upright_cost,
)
from rbx.systems import pendulum


def _linear(A, B, x, u):
    return A @ x + B @ u


A = np.array([[1.0, 0.1, 0.0], [-0.2, 1.05, 0.1], [0.0, 0.05, 0.97]])
B = np.array([[0.0, 0.0], [0.1, 0.0], [0.02, 0.08]])
Q = np.diag([1.0, 0.5, 0.2])
R = np.array([[0.3, 0.05], [0.05, 0.2]])
QF = np.diag([5.0, 2.0, 1.0])
X0 = np.array([1.0, -0.5, 0.3])


def _lq_problem():
    F = Partial(_linear, jnp.asarray(A), jnp.asarray(B))
    l = quadratic_cost(Q=Q, R=R, x_ref=jnp.zeros(3))
    lf = terminal_quadratic_cost(Q=QF, x_ref=jnp.zeros(3))
    return F, l, lf


def _riccati(N):
    """Finite-horizon discrete LQR by the textbook recursion (numpy): u_k = −K_k x_k."""
    P = QF
    gains = []
    for _ in range(N):
        K = np.linalg.solve(R + B.T @ P @ B, B.T @ P @ A)
        gains.append(K)
        P = Q + A.T @ P @ (A - B @ K)
    gains = gains[::-1]
    x, U = X0.copy(), []
    for K in gains:
        U.append(-K @ x)
        x = A @ x + B @ U[-1]
    return np.array(U), np.array(gains), 0.5 * X0 @ P @ X0


@pytest.mark.parametrize("solver", [ilqr, ddp])
def test_linear_quadratic_matches_riccati(solver):
    N = 25
    F, l, lf = _lq_problem()
    U_ref, K_ref, J_ref = _riccati(N)
    s = solver(F, l, lf, X0, jnp.zeros((N, 2)), reg_init=0.0, tolerance=0.0, step_tolerance=1e-13)
    assert bool(s.converged)
    np.testing.assert_allclose(s.U, U_ref, atol=1e-10, rtol=0)
    np.testing.assert_allclose(s.K, -K_ref, atol=1e-10, rtol=0)
    assert abs(float(s.cost) - J_ref) < 1e-10 * J_ref
    # with the default regularisation the optimum is the same (more iterations)
    s = solver(F, l, lf, X0, jnp.ones((N, 2)), tolerance=0.0, step_tolerance=1e-13)
    np.testing.assert_allclose(s.U, U_ref, atol=1e-10, rtol=0)


def _kkt_check(U, g, lo, hi, tol):
    U, g = np.asarray(U), np.asarray(g)
    at_lo = np.isclose(U, lo, rtol=0, atol=1e-12)
    at_hi = np.isclose(U, hi, rtol=0, atol=1e-12)
    free = ~(at_lo | at_hi)
    assert np.all(np.abs(g[free]) < tol)
    assert np.all(g[at_lo] > -tol) and np.all(g[at_hi] < tol)
    return at_lo.sum() + at_hi.sum()


@pytest.mark.parametrize("solver", [ilqr, ddp])
def test_box_limits_satisfy_kkt(solver):
    N, lim = 25, 0.6
    F, l, lf = _lq_problem()
    s = solver(
        F, l, lf, X0, jnp.zeros((N, 2)), lower=-lim, upper=lim, tolerance=0.0, step_tolerance=1e-12
    )
    assert bool(s.converged)
    g = control_gradient(F, l, lf, jnp.asarray(X0), s.U)
    active = _kkt_check(s.U, g, -lim, lim, 1e-9)
    assert active >= 2  # the bounds bind (else the test would prove nothing)
    assert float(jnp.max(jnp.abs(kkt_residual(s.U, g, lower=-lim, upper=lim)))) < 1e-9
    unconstrained, _, _ = _riccati(N)
    assert np.abs(unconstrained).max() > lim


def test_box_qp_matches_scipy():
    rng = np.random.default_rng(0)
    solve = jax.jit(box_qp)  # one compile per size m
    for m in (1, 2, 3):
        for _ in range(5):
            M = rng.normal(size=(m, m))
            H = M @ M.T + 0.1 * np.eye(m)
            g = rng.normal(size=m) * 3
            lo, hi = -np.abs(rng.normal(size=m)), np.abs(rng.normal(size=m))
            res = solve(jnp.asarray(H), jnp.asarray(g), lo, hi, jnp.zeros(m))
            ref = minimize(
                lambda x, H=H, g=g: 0.5 * x @ H @ x + g @ x,
                np.zeros(m),
                jac=lambda x, H=H, g=g: H @ x + g,
                bounds=list(zip(lo, hi, strict=True)),
                method="L-BFGS-B",
                options={"ftol": 1e-15, "gtol": 1e-12},
            )
            np.testing.assert_allclose(res.x, ref.x, atol=1e-7)


def _swing_up(h=0.02, N=150, umax=1.5, coulomb=0.0):
    p = pendulum.Params(
        mass=0.766,
        length=0.5,
        inertia=0.19,
        damping=0.006,
        coulomb_friction=coulomb,
        coulomb_velocity_scale=0.05,
    )
    F = rk4_dynamics(pendulum.system, p, dt=h)
    xr = jnp.array([jnp.pi, 0.0])
    l = quadratic_cost(Q=jnp.array([1.0, 0.1]) * h, R=jnp.array([0.1]) * h, x_ref=xr)
    lf = terminal_quadratic_cost(Q=jnp.array([100.0, 10.0]), x_ref=xr)
    return F, l, lf, N, umax


@pytest.mark.slow
def test_ddp_from_cold_start_reaches_the_ilqr_optimum_with_friction():
    # the identified pendulum's design problem: smooth Coulomb friction 0.164 tanh(θ̇/0.05),
    # 5 s, |u| <= 1.125 N·m; from u = 0 the exact DDP Hessian is strongly indefinite, and
    # its path to the optimum depends on rounding (342 iterations under one XLA code
    # generation, 442 under another: the cap leaves room for either)
    F, l, lf, N, umax = _swing_up(N=250, umax=1.125, coulomb=0.164)
    x0 = jnp.zeros(2)
    sols = {}
    for name, solver in (("ilqr", ilqr), ("ddp", ddp)):
        s = solver(F, l, lf, x0, jnp.zeros((N, 1)), lower=-umax, upper=umax, max_iterations=1000)
        assert bool(s.converged), name
        assert abs(float(s.X[-1, 0]) - np.pi) < 0.02 and abs(float(s.X[-1, 1])) < 0.1
        assert float(jnp.max(jnp.abs(s.U))) == pytest.approx(umax)  # the limit binds
        g = control_gradient(F, l, lf, x0, s.U)
        sols[name] = s, float(jnp.max(jnp.abs(kkt_residual(s.U, g, lower=-umax, upper=umax))))
    # iLQR stops on the cost test (decrease < 1e-10 (1 + J)) with a projected gradient
    # of O(1e-4) left (measured 6e-5); DDP's Newton steps take it lower, to 3e-7 or, when
    # rounding makes the cost test pass one iteration earlier, 1.1e-5 (measured under
    # another XLA code generator)
    assert sols["ilqr"][1] < 1e-3
    assert sols["ddp"][1] < 1e-4
    J_ilqr, J_ddp = float(sols["ilqr"][0].cost), float(sols["ddp"][0].cost)
    assert J_ddp == pytest.approx(J_ilqr, rel=1e-9)


@pytest.mark.slow
def test_vmap_over_initial_states_and_targets():
    F, l, lf, N, umax = _swing_up(N=100)
    x0s = jnp.array([[0.0, 0.0], [0.3, -0.5]])
    targets = jnp.array([[np.pi, 0.0], [-np.pi, 0.0]])

    def solve(x0, target):
        lf_t = terminal_quadratic_cost(Q=jnp.array([100.0, 10.0]), x_ref=target)
        return ilqr(F, l, lf_t, x0, jnp.zeros((N, 1)), lower=-umax, upper=umax, max_iterations=150)

    batched = jax.vmap(solve)(x0s, targets)
    for i in range(2):
        one = solve(x0s[i], targets[i])
        np.testing.assert_allclose(batched.U[i], one.U, atol=1e-8)
        assert float(batched.cost[i]) == pytest.approx(float(one.cost), rel=1e-10)


def test_start_at_upright_singular_point_is_finite():
    F, _, _, N, umax = _swing_up(N=40)
    l = quadratic_cost(Q=jnp.array([1.0, 0.1]), R=jnp.array([0.1]), x_ref=jnp.array([np.pi, 0.0]))
    lf = terminal_upright_cost(weight_angle=10.0, weight_velocity=1.0)
    x0 = jnp.array([np.pi, 0.0])
    s = ilqr(F, l, lf, x0, jnp.zeros((N, 1)), lower=-umax, upper=umax)
    assert np.all(np.isfinite(s.U)) and np.all(np.isfinite(s.K))
    assert float(jnp.max(jnp.abs(s.U))) < 1e-6  # the upright is an equilibrium: stay
    g = control_gradient(F, l, lf, x0, s.U)
    assert np.all(np.isfinite(g))


def test_bad_shapes_name_the_argument():
    F, l, lf = _lq_problem()
    with pytest.raises(ValueError, match="U0"):
        ilqr(F, l, lf, X0, jnp.zeros(5))
    with pytest.raises(ValueError, match="actuation"):
        rk4_dynamics(pendulum.system, pendulum.Params(), dt=0.1, actuation=jnp.ones((2, 1)))


def test_ensemble_dynamics_and_cost_are_the_stacked_copies():
    from rbx.control import ensemble_cost, ensemble_rk4_dynamics

    masses = jnp.array([0.7, 0.8, 0.9])
    batch = pendulum.Params(mass=masses, length=0.5, damping=0.01)
    Fe = ensemble_rk4_dynamics(pendulum.system, batch, dt=0.02)
    x = jnp.array([0.1, 0.0, 0.2, -0.1, 3.0, 0.5])
    u = jnp.array([0.3])
    out = Fe(x, u).reshape(3, 2)
    lf = terminal_quadratic_cost(Q=jnp.array([2.0, 1.0]), x_ref=jnp.zeros(2))
    for i in range(3):
        Fi = rk4_dynamics(
            pendulum.system, pendulum.Params(mass=masses[i], length=0.5, damping=0.01), dt=0.02
        )
        np.testing.assert_allclose(out[i], Fi(x[2 * i : 2 * i + 2], u), rtol=1e-14)
    ref = np.mean([float(lf(x[2 * i : 2 * i + 2])) for i in range(3)])
    assert float(ensemble_cost(lf, 3)(x)) == pytest.approx(ref, rel=1e-14)


@pytest.mark.parametrize("solver", [ilqr, ddp])
def test_unconverged_box_qps_prevent_convergence(solver):
    # with no box-QP iterations every stage's QP stops at its warm start (k = 0, not the
    # constrained minimiser): the step test max|k| <= step_tolerance must not read that as
    # convergence, and the solution says how many stages failed
    N, lim = 25, 0.6
    F, l, lf = _lq_problem()
    kw = dict(lower=-lim, upper=lim, tolerance=0.0, step_tolerance=1e-12, max_iterations=30)
    s = solver(F, l, lf, X0, jnp.zeros((N, 2)), qp_iterations=0, **kw)
    assert not bool(s.converged)
    assert int(s.qp_failures) > 0
    assert np.all(np.isfinite(s.U)) and np.all(np.abs(np.asarray(s.U)) <= lim)
    ok = solver(F, l, lf, X0, jnp.zeros((N, 2)), **kw)
    assert bool(ok.converged) and int(ok.qp_failures) == 0


@pytest.mark.parametrize("solver", [ilqr, ddp])
def test_unordered_bounds_are_refused_or_flagged(solver):
    F, l, lf = _lq_problem()
    U0 = jnp.zeros((10, 2))
    lower = np.full((10, 2), -1.0)
    lower[3, 1] = 2.0
    with pytest.raises(ValueError, match=r"lower must be <= upper.*2\.0.*1\.0.*index \(3, 1\)"):
        solver(F, l, lf, X0, U0, lower=lower, upper=1.0)
    with pytest.raises(ValueError, match="lower must be <= upper"):
        solver(F, l, lf, X0, U0, lower=-1.0, upper=jnp.array([1.0, jnp.nan]))
    # traced bounds cannot be checked: the solution is flagged, and finite
    s = jax.jit(lambda lo, hi: solver(F, l, lf, X0, U0, lower=lo, upper=hi))(0.5, -0.5)
    assert not bool(s.converged)
    assert np.all(np.isfinite(s.U)) and np.isfinite(float(s.cost))
    s = jax.jit(lambda lo, hi: solver(F, l, lf, X0, U0, lower=lo, upper=hi))(-0.5, 0.5)
    assert bool(s.converged)
