"""iLQR and DDP on a state manifold: a free rigid body turned by body torques.

The shooting objective J(U) does not depend on the coordinates the solver linearises in,
so the independent references are coordinate-free: the gradient of J through the
rollout on the group (``control_gradient``) vanishes at the solution, and SciPy's
L-BFGS-B on J(U) with that gradient finds the same optimum. The free box of
``rk4_dynamics`` is the docs' example (docs/trajectory_optimisation.md), so the two share
one compiled solver; DDP, whose second-order terms are costly to compile through the
robot's forward dynamics, runs on the same body's Euler step written out by hand (with
its ``StateSpace`` passed explicitly).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.optimize

import rbx
import rbx.robots as rr
from rbx.control import (
    StateSpace,
    ddp,
    effort_cost,
    ensemble_rk4_dynamics,
    ilqr,
    open_loop_rollout,
    rk4_dynamics,
    state_space,
    terminal_quadratic_cost,
    trajectory_cost,
    tvlqr,
)
from rbx.kinematics import free_flyer_space

BOX = """<robot name="box"><link name="box"><inertial><mass value="2.0"/>
<inertia ixx="0.1" ixy="0" ixz="0" iyy="0.2" iyz="0" izz="0.3"/></inertial></link></robot>"""
N = 20


@functools.cache
def _problem():
    robot = rr.load_urdf(BOX, floating_base=True)
    P = robot.params.replace(gravity=jnp.zeros(3))
    torques = jnp.zeros((6, 3)).at[3:].set(jnp.eye(3))
    F = rk4_dynamics(robot.system, P, dt=0.1, actuation=torques)
    S = state_space(robot.system)
    # a 1.5 rad turn about an oblique axis (not a principal one: the body must tumble)
    axis = np.array([0.0, 0.6, 0.8])
    goal = jnp.asarray(np.r_[0.0, 0.0, 0.0, np.sin(0.75) * axis, np.cos(0.75), np.zeros(6)])
    x0 = jnp.concatenate([rbx.neutral_configuration(robot.system), jnp.zeros(6)])
    Q = jnp.r_[jnp.ones(3), 100.0 * jnp.ones(3), jnp.ones(3), 10.0 * jnp.ones(3)]
    running = effort_cost(R=0.01 * jnp.ones(3))
    terminal = terminal_quadratic_cost(Q=Q, x_ref=goal, state_space=S)
    return robot, F, S, x0, goal, running, terminal


@functools.cache
def _solved():
    _, F, _, x0, _, running, terminal = _problem()
    return ilqr(F, running, terminal, x0, jnp.zeros((N, 3)))


INERTIA = jnp.diag(jnp.array([0.1, 0.2, 0.3]))
EULER_SPACE = StateSpace(7, 6, free_flyer_space(0))


def _euler_step(x, u, h=0.1):
    """Semi-implicit Euler of the torque-driven free body: ω⁺ = ω + h I⁻¹ (u − ω × I ω),
    q⁺ = q ⊕ h (ν, ω⁺) (x = (p, Q, ν, ω), body frame, no force)."""
    q, nu, w = x[:7], x[7:10], x[10:]
    w = w + h * jnp.linalg.solve(INERTIA, u - jnp.cross(w, INERTIA @ w))
    v = jnp.concatenate([nu, w])
    return jnp.concatenate([EULER_SPACE.configuration.integrate(q, h * v), v])


@functools.cache
def _euler_solved(second_order):
    _, _, _, x0, _, running, _ = _problem()
    terminal = _problem()[-1]
    terminal = terminal_quadratic_cost(
        Q=terminal.args[1], x_ref=terminal.args[0], state_space=EULER_SPACE
    )
    solve = ddp if second_order else ilqr
    F = jax.tree_util.Partial(_euler_step)
    return solve(F, running, terminal, x0, jnp.zeros((N, 3)), state_space=EULER_SPACE), F, terminal


def _objective(F, terminal):
    """u ↦ (J, ∂J/∂u) of the open-loop rollout on the group (reverse mode), u = U.ravel()."""
    _, _, _, x0, _, running, _ = _problem()

    @jax.jit
    def J_and_grad(u):
        J = lambda u: trajectory_cost(
            running, terminal, open_loop_rollout(F, x0, u.reshape(N, 3)), u.reshape(N, 3)
        )
        return jax.value_and_grad(J)(u)

    return J_and_grad


@functools.cache
def _scipy_optimum(euler):
    """L-BFGS-B on J(U) from U = 0, and the objective it used."""
    if euler:
        _, F, terminal = _euler_solved(True)
    else:
        _, F, _, _, _, _, terminal = _problem()
    J_and_grad = _objective(F, terminal)
    fun = lambda u: tuple(np.asarray(a, np.float64) for a in J_and_grad(jnp.asarray(u)))
    opts = dict(maxiter=5000, ftol=1e-15, gtol=1e-11)
    res = scipy.optimize.minimize(fun, np.zeros(3 * N), jac=True, method="L-BFGS-B", options=opts)
    return res, J_and_grad


def _check_optimum(sol, euler):
    """sol is the shooting optimum: J's gradient through the rollout vanishes (to the
    solver's tolerance: 1e-3 of the effort's own gradient R u) and L-BFGS-B finds the same
    cost and inputs."""
    ref, J_and_grad = _scipy_optimum(euler)
    assert ref.success, ref.message
    g = J_and_grad(sol.U.ravel())[1]
    assert float(jnp.abs(g).max()) < 1e-3 * float(jnp.abs(0.01 * sol.U).max())
    assert abs(float(sol.cost) - ref.fun) < 1e-8 * ref.fun
    np.testing.assert_allclose(np.asarray(sol.U).ravel(), ref.x, rtol=0, atol=1e-3)


def test_ilqr_on_the_group_reaches_the_shooting_optimum():
    robot, F, S, x0, goal, running, terminal = _problem()
    sol = _solved()
    assert bool(sol.converged), (int(sol.iterations), float(sol.cost))
    assert sol.K.shape == (N, 3, 12)  # gains on x ⊖ x̄ ∈ ℝ^{2 n_v}
    # the states stay on the group: unit quaternions, the rollout of the returned inputs
    norms = np.linalg.norm(np.asarray(sol.X[:, 3:7]), axis=1)
    np.testing.assert_allclose(norms, 1.0, rtol=0, atol=1e-12)
    _check_optimum(sol, euler=False)
    # and it turns the box: the rotation error is what the terminal weight leaves
    err = np.asarray(S.difference(goal, sol.X[-1]))
    assert np.linalg.norm(err[3:6]) < 0.05 and np.linalg.norm(err[9:]) < 0.1


def test_ddp_on_the_group_reaches_the_shooting_optimum():
    """The second-order terms V_x'·∂²F in the local coordinates, on the hand-written step."""
    sol, _, _ = _euler_solved(True)
    assert bool(sol.converged), (int(sol.iterations), float(sol.cost))
    _check_optimum(sol, euler=True)


def test_costs_on_the_group_weigh_the_pose_error():
    """x ⊖ x_r: −Q is the same pose (zero cost), a turn θ about an axis costs ½ Q θ²."""
    _, _, S, _, goal, _, terminal = _problem()
    flipped = goal.at[3:7].multiply(-1.0)
    assert float(terminal(flipped)) < 1e-28
    turned = S.integrate(goal, jnp.zeros(12).at[5].set(0.3))
    assert float(terminal(turned)) == pytest.approx(0.5 * 100.0 * 0.09, rel=1e-12)


def test_flat_only_solvers_refuse_a_manifold():
    robot, F, _, x0, _, _, _ = _problem()
    X = jnp.tile(x0, (N + 1, 1))
    with pytest.raises(ValueError, match="tvlqr takes dynamics on a flat state"):
        tvlqr(F, X, jnp.zeros((N, 3)), 1.0, 1.0, 1.0)
    with pytest.raises(ValueError, match="ensemble_rk4_dynamics takes a system whose"):
        ensemble_rk4_dynamics(robot.system, robot.params, dt=0.1)
    with pytest.raises(ValueError, match=r"x0 must have shape \(13,\)"):
        ilqr(F, effort_cost(R=1.0 * jnp.ones(3)), lambda x: 0.0 * x[0], x0[:12], jnp.zeros((N, 3)))
