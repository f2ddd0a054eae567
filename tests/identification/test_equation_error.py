"""Equation error and its linear least-squares cross-check against solve_ivp data and a
hand-written regressor."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy_reference as ref

import rbx
from rbx.systems import pendulum

BASE = pendulum.Params(mass=1.0, length=0.5, coulomb_velocity_scale=ref.VS)


@pytest.fixture(scope="module")
def param():
    return pendulum.parameterization(BASE, initial=dict(J=0.2, ml=0.35, b=0.1, Fc=0.05, tau0=0.0))


@pytest.fixture(scope="module")
def clean():
    return ref.pendulum_recording(T=400)


def _truth(names):
    return np.array([ref.PENDULUM[n] for n in names])


def test_regressor_autodiff_equals_hand_written(param):
    rng = np.random.default_rng(0)
    q, qd, qdd = (jnp.asarray(rng.normal(size=(30, 1))) for _ in range(3))
    Y = rbx.identification.regressor(pendulum.system, param, param.theta0(), q, qd, qdd)[:, 0, :]
    hand = ref.pendulum_regressor(q[:, 0], qd[:, 0], qdd[:, 0])
    np.testing.assert_allclose(Y, hand, rtol=1e-12, atol=1e-12)
    th = jnp.asarray(_truth(param.names))
    tau = rbx.identification.predicted_torque(pendulum.system, param, th, q, qd, qdd)[:, 0]
    np.testing.assert_allclose(tau, hand @ np.asarray(th), rtol=1e-12, atol=1e-12)


def test_exact_derivatives_recover_every_parameter(clean, param):
    """q̈ from the hand-written dynamics at the samples: least squares and the iterative
    fit reach the truth to rounding."""
    t, q, qd, tau = clean
    qdd = ref.pendulum_accel(q, qd, tau, ref.PENDULUM)
    d = rbx.identification.DerivativeData(q[:, None], qd[:, None], qdd[:, None], tau[:, None])
    ls, _, nonlin = rbx.identification.linear_least_squares(pendulum.system, param, d)
    assert float(nonlin) < 1e-12
    np.testing.assert_allclose(ls, _truth(param.names), rtol=1e-10)
    est = rbx.identification.fit_equation_error(
        pendulum.system, param, d, method="gauss_newton", steps=30
    )
    np.testing.assert_allclose(est.theta, _truth(param.names), rtol=1e-10)
    # the pure solver is vmap-able: two data sets (the second with twice the torque's
    # share of J: scaled data) in one call
    solve = rbx.identification.equation_error_solver(
        pendulum.system, param, method="gauss_newton", steps=30
    )
    d2 = d._replace(tau=d.tau + ref.PENDULUM["J"] * d.qdd)  # J doubled
    both = jax.vmap(solve, in_axes=(0, None))(
        jax.tree.map(lambda a, b: jnp.stack([a, b]), d, d2), jnp.asarray(param.initial)
    )
    np.testing.assert_allclose(both.theta[0], _truth(param.names), rtol=1e-10)
    np.testing.assert_allclose(both.theta[1, 0], 2 * ref.PENDULUM["J"], rtol=1e-10)


def test_filtered_derivatives_bias_is_what_the_filter_gives(clean, param):
    """Savitzky–Golay (W = 9, p = 4) on 100 Hz noise-free samples of a torque that jumps
    at every sample: the estimates carry the filter's bias, measured at 0.24 % (J), 0.44 %
    (m·l), 0.72 % (b), 0.76 % (F_c), 5 % (τ0 = −0.05: 2.5 mN·m), and the iterative fit
    equals least squares."""
    t, q, qd, tau = clean
    rec = rbx.identification.make_recording(t, q, tau, qd)
    d = rbx.identification.differentiate(rec, window=9, order=4, smooth_torque=False)
    assert isinstance(d, rbx.identification.FilteredData)
    est = rbx.identification.fit_equation_error(
        pendulum.system, param, d, method="gauss_newton", steps=30
    )
    ls, _, _ = rbx.identification.linear_least_squares(pendulum.system, param, d)
    np.testing.assert_allclose(est.theta, ls, rtol=1e-8)
    rel = np.abs(np.asarray(ls) / _truth(param.names) - 1)
    assert np.all(rel < np.array([4e-3, 7e-3, 1.1e-2, 1.1e-2, 7.5e-2])), rel


def test_m_and_l_separately_are_not_identifiable(clean):
    t, q, qd, tau = clean
    base = pendulum.Params(
        mass=1.0,
        length=0.5,
        inertia=0.14,
        damping=0.05,
        coulomb_friction=0.15,
        coulomb_velocity_scale=ref.VS,
    )
    par = rbx.identification.field_parameterization(base, ("inertia", "mass", "length", "damping"))
    d = rbx.identification.differentiate(
        rbx.identification.make_recording(t, q, tau, qd), window=9, order=4
    )
    est = rbx.identification.fit_equation_error(pendulum.system, par, d, steps=5)
    s = np.asarray(est.singular_values)
    assert s[-1] / s[0] < 1e-10  # exact rank deficiency: only m·l enters
    combo = rbx.identification.identifiable_combinations(est, par.names, rtol=1e-8)
    assert len(combo) == 1
    c = combo[0]["combination"]
    assert abs(abs(c["mass"]) - abs(c["length"])) < 1e-8 and c["mass"] * c["length"] < 0
    assert abs(c["inertia"]) < 1e-8 and abs(c["damping"]) < 1e-8
    est2 = rbx.identification.fit_equation_error(
        pendulum.system, pendulum.parameterization(base), d, steps=5
    )
    s2 = np.asarray(est2.singular_values)
    assert s2[-1] / s2[0] > 1e-4


def test_too_few_samples_is_a_clear_error(param):
    d = rbx.identification.DerivativeData(*(np.zeros((2, 1)) for _ in range(4)))
    with pytest.raises(rbx.identification.DataError, match="too few"):
        rbx.identification.fit_equation_error(pendulum.system, param, d)
