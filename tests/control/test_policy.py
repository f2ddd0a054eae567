"""Policies through the simulator: gradients against finite differences; growth of ∂x_T/∂x_0
against the matrix exponential of a linear oscillator (scipy)."""

import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np
from jax.tree_util import Partial
from scipy.linalg import expm

import rbx
from rbx.control import gradient_growth, mlp_controller, mlp_init, train_policy
from rbx.systems import pendulum

K_SPRING, C_DAMP = 4.0, -0.3  # negative damping: an unstable oscillator (σ grows)

OSCILLATOR = rbx.System(
    kinetic_energy=lambda p, q, qd: 0.5 * jnp.sum(qd**2),
    potential_energy=lambda p, q: 0.5 * K_SPRING * jnp.sum(q**2),
    generalized_force=lambda p, q, qd: -C_DAMP * qd,
    n_q=1,
    name="oscillator",
)


def _zero(params, state, t):
    return jnp.zeros_like(state.q)


def test_gradient_growth_matches_matrix_exponential():
    dt, steps = 0.01, 300
    g = gradient_growth(OSCILLATOR, None, Partial(_zero), jnp.array([0.1, 0.0]), dt=dt, steps=steps)
    A = np.array([[0.0, 1.0], [-K_SPRING, -C_DAMP]])
    ref = np.array([np.linalg.norm(expm(A * t), 2) for t in np.asarray(g.t)])
    np.testing.assert_allclose(g.sigma, ref, rtol=1e-8)  # RK4 at h ω = 0.02
    np.testing.assert_allclose(g.ftle, np.log(ref) / np.asarray(g.t), rtol=1e-7, atol=1e-9)
    assert float(g.ftle[-1]) > 0.1  # the unstable loop is flagged


def _loss(weights, steps=150, dt=0.02, q0=0.3, target=np.pi):
    p = pendulum.Params(mass=0.766, length=0.5, inertia=0.19, damping=0.05)
    ctrl = mlp_controller(weights, torque_limit=1.5)
    tr = rbx.simulate(
        pendulum.system, p, jnp.array([q0]), jnp.zeros(1), dt=dt, steps=steps, controller=ctrl
    )
    err = 1.0 - jnp.cos(tr.q[:, 0] - target)  # zero at the target angle
    return dt * jnp.sum(err + 0.01 * tr.qd[:, 0] ** 2 + 0.01 * tr.tau[:, 0] ** 2)


def test_policy_gradient_through_simulate_matches_finite_differences():
    w = mlp_init(jax.random.PRNGKey(0), (3, 8, 1), dtype=jnp.float64)
    g = jax.grad(_loss)(w)
    flat, unravel = jax.flatten_util.ravel_pytree(w)
    gflat = jax.flatten_util.ravel_pytree(g)[0]
    rng = np.random.default_rng(0)
    for _ in range(3):
        v = jnp.asarray(rng.normal(size=flat.shape))
        eps = 1e-6
        fd = (_loss(unravel(flat + eps * v)) - _loss(unravel(flat - eps * v))) / (2 * eps)
        assert abs(float(fd) - float(gflat @ v)) < 1e-6 * (1 + abs(float(fd)))


def test_training_decreases_the_loss_with_clipping():
    w = mlp_init(jax.random.PRNGKey(1), (3, 8, 1), dtype=jnp.float64)
    # learn to damp a swing out of θ₀ = 1 rad to rest hanging
    loss = lambda w: _loss(w, q0=1.0, target=0.0)
    out = jax.jit(lambda w: train_policy(loss, w, steps=40, learning_rate=0.05, clip_norm=1.0))(w)
    assert float(out.loss[-1]) < 0.9 * float(out.loss[0])  # measured: 0.82
    assert np.all(np.isfinite(out.gradient_norm))
