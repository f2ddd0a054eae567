"""UR5 rest-to-rest motion by iLQR: limits, target, and the torques re-simulated on Pinocchio.

The independent check integrates the zero-order-hold torques with scipy's ``solve_ivp``
(DOP853, rtol 1e-11) on Pinocchio's ``aba`` of the same URDF: the final state must agree with
the design's to the RK4 discretisation error at h = T/N, and be at the goal at rest.
"""

import jax.numpy as jnp
import numpy as np
import pinocchio as pin  # the test extra installs it; never skipped
import pytest
from _optimized import DEFAULT_CODE_GENERATION
from rbx_experiments import trajopt_robot as tr
from scipy.integrate import solve_ivp

# configs/trajopt_ur5.toml's problem (the Config defaults): four rounds, w up to 1e6.
CFG = tr.Config()
POS_TOL = 1e-5  # [rad, rad/s] the penalty at w = 1e6 leaves violations ~ force / w (measured 7e-7)


# ~370 iLQR iterations: run-time bound, so compiled with XLA's default code
OPTIONS = tuple(DEFAULT_CODE_GENERATION.items())


@pytest.fixture(scope="module")
def result():
    # the run reports the KKT residual; not computed here
    return tr.compute(CFG, kkt=False, compiler_options=OPTIONS)


@pytest.mark.slow
def test_every_round_converges_and_a_perturbed_guess_gives_the_same_solution(result):
    # the claims below are about converged solves: an iterate cut off at the iteration
    # limit depends on the path of the iterations, and so on rounding
    assert result.converged, result.history
    assert all(h["converged"] for h in result.history), result.history
    assert result.kkt is None  # not computed here: reported as such, not as NaN
    # the whole continuation again from the initial guess times (1 + 1e-12 ξ): every round
    # converges, with no failed box QP, to the same torques (measured max |ΔU| = 5e-9 N·m
    # for two draws of ξ, against the tolerance 1e-6 u_max below)
    pb, solve, _ = tr.compiled_solver(CFG, OPTIONS)  # the fixture's compiled program
    rng = np.random.default_rng(0)
    U = tr.minimum_jerk_guess(pb, CFG.steps, CFG.duration)
    U = jnp.asarray(U * (1.0 + 1e-12 * rng.standard_normal(U.shape)))
    for r in range(CFG.rounds):
        sol = solve(jnp.asarray(pb.x_start), U, *tr.weights(CFG, r))
        assert bool(sol.converged) and int(sol.qp_failures) == 0, (r, int(sol.iterations))
        U = sol.U
    assert np.max(np.abs(np.asarray(U) - result.U)) <= 1e-6 * np.max(result.u_max)


@pytest.mark.slow
def test_limits_hold_and_the_goal_is_reached(result):
    v = tr.limit_violation(result.X, result.U, result.x_lower, result.x_upper, result.u_max)
    assert v["torque"] <= 1e-12  # the box QP keeps u inside its bounds exactly
    assert v["position"] <= POS_TOL and v["velocity"] <= POS_TOL, v
    assert np.max(np.abs(result.X[-1] - result.x_goal)) <= POS_TOL
    assert result.effort > 0
    # the limits matter: some torque is at its bound and some joint at its position limit
    assert np.any(np.abs(result.U) >= (1.0 - 1e-6) * result.u_max)
    margin = np.minimum(result.X[:, :6] - result.x_lower[:6], result.x_upper[:6] - result.X[:, :6])
    assert margin.min() < 1e-5


def _pinocchio(U, x0, h, substeps):
    """States at the knots under the held torques, on Pinocchio's aba: (exact flow by
    solve_ivp, the same s-substep RK4 as the design)."""
    model = pin.buildModelFromUrdf(str(tr.DATA / CFG.urdf))
    data = model.createData()
    robot = tr.problem(CFG).robot
    idx = [model.joints[model.getJointId(n)].idx_q for n in robot.joint_names]
    assert model.nq == model.nv == 6 and sorted(idx) == list(range(6))
    n = 6

    def rhs(t, x, u):
        q, v, tau = np.zeros(n), np.zeros(n), np.zeros(n)
        q[idx], v[idx], tau[idx] = x[:n], x[n:], u
        return np.concatenate([x[n:], np.asarray(pin.aba(model, data, q, v, tau))[idx]])

    def rk4(x, u, dt):
        k1 = rhs(0, x, u)
        k2 = rhs(0, x + dt / 2 * k1, u)
        k3 = rhs(0, x + dt / 2 * k2, u)
        k4 = rhs(0, x + dt * k3, u)
        return x + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    exact, same = [np.asarray(x0, float)], [np.asarray(x0, float)]
    for u in U:
        sol = solve_ivp(
            rhs, (0.0, h), exact[-1], args=(u,), method="DOP853", rtol=1e-11, atol=1e-12
        )
        exact.append(sol.y[:, -1])
        x = same[-1]
        for _ in range(substeps):
            x = rk4(x, u, h / substeps)
        same.append(x)
    return np.stack(exact), np.stack(same)


@pytest.mark.slow
def test_torques_resimulated_on_pinocchio_reach_the_same_state(result):
    h = CFG.duration / CFG.steps
    exact, same = _pinocchio(result.U, result.X[0], h, CFG.substeps)
    # Pinocchio's dynamics under the design's own integrator: the same states to round-off
    assert np.max(np.abs(same - result.X)) <= 1e-9
    # the exact flow differs by RK4's global error at h/s = 12.5 ms, amplified along this
    # unstable open-loop motion: measured 5.8e-4 at the final state
    err = np.max(np.abs(exact[-1] - result.X[-1]))
    assert err <= 5e-3, err
