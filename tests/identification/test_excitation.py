"""Fourier excitation: analytic derivatives, information gain, limits."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import rbx
from rbx.systems import pendulum

VS = 0.05


def test_information_matrix_equals_hand_written_regressor():
    """F = YᵀY/σ² with Y the pendulum's regressor written out by hand (not autodiff)."""
    G = 9.81
    base = pendulum.Params(
        mass=0.5,
        length=0.5,
        damping=0.05,
        coulomb_friction=0.1,
        torque_offset=-0.05,
        gravity=G,
        coulomb_velocity_scale=VS,
    )
    par = pendulum.parameterization(base)
    rng = np.random.default_rng(1)
    q, qd, qdd = (rng.normal(size=(50, 1)) for _ in range(3))
    F = rbx.identification.information_matrix(
        pendulum.system, par, jnp.asarray(par.initial), q, qd, qdd, sigma=2.0
    )
    Y = np.concatenate(
        [qdd, G * np.sin(q), qd, np.tanh(qd / VS), np.ones_like(q)], axis=1
    )  # τ = J q̈ + ml g sin q + b q̇ + F_c tanh(q̇/v_s) + τ0
    np.testing.assert_allclose(F, Y.T @ Y / 4.0, rtol=1e-12)


def test_fourier_derivatives_match_autodiff():
    key = jax.random.PRNGKey(0)
    c = rbx.identification.FourierCoefficients(
        jnp.array([0.1, -0.2]), *jax.random.normal(key, (2, 2, 3))
    )
    t = jnp.linspace(0, 3, 7)
    q, qd, qdd = rbx.identification.fourier_trajectory(c, t, base_frequency=0.2)
    f = lambda s: rbx.identification.fourier_trajectory(c, s[None], base_frequency=0.2)[0][0]
    np.testing.assert_allclose(jax.vmap(jax.jacfwd(f))(t), qd, atol=1e-12)
    np.testing.assert_allclose(jax.vmap(jax.jacfwd(jax.jacfwd(f)))(t), qdd, atol=1e-10)


@pytest.mark.slow
def test_design_increases_information_within_limits():
    base = pendulum.Params(
        mass=0.5,
        length=0.5,
        damping=0.05,
        coulomb_friction=0.1,
        torque_offset=-0.05,
        coulomb_velocity_scale=0.05,
    )
    par = pendulum.parameterization(base)
    th = jnp.asarray(par.initial)
    K, f, N = 3, 0.2, 200
    a = jnp.zeros((1, K)).at[0, 0].set(0.8 * 2 * np.pi * f)
    sine = rbx.identification.FourierCoefficients(jnp.zeros(1), a, jnp.zeros((1, K)))
    kw = dict(q_limits=np.array([[-2.0, 2.0]]), qd_max=np.array([5.0]), tau_max=np.array([2.0]))
    best, hist = rbx.identification.design_excitation(
        pendulum.system,
        par,
        th,
        sine._replace(b=0.1 + a),
        base_frequency=f,
        n_samples=N,
        steps=150,
        penalty=1e4,
        **kw,
    )
    t = jnp.arange(N) / (N * f)
    m0 = rbx.identification.excitation_metrics(
        pendulum.system,
        par,
        th,
        *rbx.identification.fourier_trajectory(sine, t, base_frequency=f),
        **kw,
    )
    m1 = rbx.identification.excitation_metrics(
        pendulum.system,
        par,
        th,
        *rbx.identification.fourier_trajectory(best, t, base_frequency=f),
        **kw,
    )
    assert isinstance(m1, rbx.identification.ExcitationMetrics)
    assert float(m1.logdet) > float(m0.logdet) + 1.0
    assert float(m1.max_violation) < 0.05
