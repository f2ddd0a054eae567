"""A System's own exact route to q̈ and τ (``System.forward_dynamics`` /
``System.inverse_dynamics``) is what the engine and every rollout call."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

import rbx


def _pendulum(**shortcuts):
    return rbx.System(
        kinetic_energy=lambda p, q, qd: 0.5 * p["J"] * qd[0] ** 2,
        potential_energy=lambda p, q: -p["mgl"] * jnp.cos(q[0]),
        n_q=1,
        **shortcuts,
    )


def _closed_form_fd(p, q, qd, tau):
    return (tau - p["mgl"] * jnp.sin(q)) / p["J"]


def _closed_form_id(p, q, qd, qdd):
    return p["J"] * qdd + p["mgl"] * jnp.sin(q)


P = {"J": 0.3, "mgl": 1.7}


def test_forward_dynamics_uses_the_shortcut_and_agrees_with_the_energies():
    calls = []

    def fd(p, q, qd, tau):
        calls.append(1)
        return _closed_form_fd(p, q, qd, tau)

    fast, slow = _pendulum(forward_dynamics=fd), _pendulum()
    q, qd, tau = jnp.array([0.4]), jnp.array([-0.2]), jnp.array([0.1])
    a = rbx.forward_dynamics(fast, P, q, qd, tau)
    assert calls, "the shortcut was not called"
    np.testing.assert_allclose(a, rbx.forward_dynamics(slow, P, q, qd, tau), rtol=1e-14)
    # rollouts go through it too, and differentiate through it
    traj = rbx.simulate(fast, P, q, qd, dt=0.01, steps=50)
    ref = rbx.simulate(slow, P, q, qd, dt=0.01, steps=50)
    np.testing.assert_allclose(traj.q, ref.q, rtol=1e-13, atol=1e-15)
    g = jax.grad(lambda J: rbx.forward_dynamics(fast, {**P, "J": J}, q, qd, tau)[0])(0.3)
    np.testing.assert_allclose(g, -float(_closed_form_fd(P, q, qd, tau)[0]) / 0.3, rtol=1e-12)


def test_inverse_dynamics_uses_the_shortcut_and_keeps_the_dtype():
    fast = _pendulum(inverse_dynamics=_closed_form_id)
    q, qd, qdd = (jnp.array([x], jnp.float32) for x in (0.4, -0.2, 1.3))
    tau = rbx.inverse_dynamics(fast, P, q, qd, qdd)
    assert tau.dtype == jnp.float32
    ref = rbx.inverse_dynamics(_pendulum(), P, q, qd, qdd)
    np.testing.assert_allclose(tau, ref, rtol=1e-6)
