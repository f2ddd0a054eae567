"""Identification against independent simulators (scipy solve_ivp, MuJoCo)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import rbx
from rbx.systems import pendulum, planar_2r

TRUE = dict(J=0.14, ml=0.25, b=0.05, Fc=0.15, tau0=-0.05)
G = 9.81
VS = 0.05


def _pendulum_rhs(x, u, p):
    """Hand-written J q̈ = u − ml g sin q − b q̇ − Fc tanh(q̇/v_s) − τ0."""
    q, qd = x
    f = u - p["ml"] * G * np.sin(q) - p["b"] * qd - p["Fc"] * np.tanh(qd / VS) - p["tau0"]
    return [qd, f / p["J"]]


def _scipy_recording(p, *, T=400, dt=0.01, seed=0):
    """ZOH sum-of-sines torque, solve_ivp at rtol = atol = 1e-12 on every interval."""
    rng = np.random.default_rng(seed)
    t = np.cumsum(np.r_[0.0, dt * (1 + 0.1 * rng.uniform(-1, 1, T - 1))])
    tau = 1.2 * np.sin(2 * np.pi * 0.5 * t) + 0.6 * np.sin(2 * np.pi * 1.3 * t + 1.0)
    x = np.zeros((T, 2))
    for k in range(T - 1):
        s = solve_ivp(
            lambda _t, y, u=tau[k]: _pendulum_rhs(y, u, p),
            (t[k], t[k + 1]),
            x[k],
            rtol=1e-12,
            atol=1e-12,
        )
        x[k + 1] = s.y[:, -1]
    return t, x[:, 0], x[:, 1], tau


@pytest.fixture(scope="module")
def clean():
    return _scipy_recording(TRUE)


@pytest.fixture(scope="module")
def param():
    base = pendulum.Params(mass=1.0, length=0.5, coulomb_velocity_scale=VS)
    return pendulum.parameterization(base, initial=dict(J=0.2, ml=0.35, b=0.1, Fc=0.05, tau0=0.0))


def _truth(names):
    return np.array([TRUE[n] for n in names])


def test_regressor_autodiff_equals_hand_written(param):
    rng = np.random.default_rng(0)
    q, qd, qdd = (jnp.asarray(rng.normal(size=(30, 1))) for _ in range(3))
    Y = rbx.identification.regressor(pendulum.system, param, param.theta0(), q, qd, qdd)[:, 0, :]
    ref = np.stack(
        [qdd[:, 0], G * np.sin(q[:, 0]), qd[:, 0], np.tanh(qd[:, 0] / VS), np.ones(30)], axis=1
    )
    np.testing.assert_allclose(Y, ref, rtol=1e-12, atol=1e-12)
    # linear model: Y θ + τ̂(0) reproduces τ̂(θ)
    th = jnp.asarray(_truth(param.names))
    tau = rbx.identification.predicted_torque(pendulum.system, param, th, q, qd, qdd)[:, 0]
    np.testing.assert_allclose(tau, ref @ np.asarray(th), rtol=1e-12, atol=1e-12)


def test_output_error_noise_free_recovers_friction(clean, param):
    t, q, qd, tau = clean
    rec = rbx.identification.make_recording(t, q, tau, qd)
    w = rbx.identification.make_windows(rec, window=0.5)
    est = rbx.identification.fit_output_error(
        pendulum.system, param, w, substeps=4, method="gauss_newton", steps=25
    )
    th = np.asarray(est.theta)
    rel = np.abs(th - _truth(param.names)) / np.abs(_truth(param.names))
    assert rel[param.names.index("b")] < 0.01, th
    assert rel[param.names.index("Fc")] < 0.03, th
    assert np.all(rel < 0.01), th


def test_equation_error_and_linear_ls_agree(clean, param):
    t, q, qd, tau = clean
    rec = rbx.identification.make_recording(t, q, tau, qd)
    d = rbx.identification.differentiate(rec, window=9, order=4, smooth_torque=False)
    # ZOH torque is a step signal: compare against torque at the sample instants only
    est = rbx.identification.fit_equation_error(
        pendulum.system, param, d, method="lbfgs", steps=300
    )
    ls, Y, nonlin = rbx.identification.linear_least_squares(pendulum.system, param, d)
    assert float(nonlin) < 1e-12
    np.testing.assert_allclose(est.theta, ls, rtol=1e-5, atol=1e-7)
    th = np.asarray(ls)
    rel = np.abs(th - _truth(param.names)) / np.abs(_truth(param.names))
    assert rel[param.names.index("b")] < 0.01 and rel[param.names.index("Fc")] < 0.03, th


def test_gradient_through_simulator_matches_finite_differences(clean, param):
    t, q, qd, tau = clean
    rec = rbx.identification.make_recording(t[:120], q[:120], tau[:120], qd[:120])
    w = rbx.identification.make_windows(rec, window=0.3)
    w = rbx.identification.Windows(*(jnp.asarray(x) for x in w))

    def loss(theta):
        qs, _ = rbx.identification.shooting_predictions(
            pendulum.system, param.to_params(theta), w, substeps=2
        )
        return jnp.mean((qs - w.q) ** 2)

    th = jnp.asarray(param.initial)
    g = jax.grad(loss)(th)
    for i in range(th.shape[0]):
        e = jnp.zeros_like(th).at[i].set(1e-6 * max(abs(float(th[i])), 1.0))
        fd = (loss(th + e) - loss(th - e)) / (2 * e[i])
        np.testing.assert_allclose(g[i], fd, rtol=1e-5, atol=1e-10)


def test_m_and_l_separately_are_not_identifiable(clean):
    t, q, qd, tau = clean
    base = pendulum.Params(
        mass=1.0,
        length=0.5,
        inertia=0.14,
        damping=0.05,
        coulomb_friction=0.15,
        coulomb_velocity_scale=VS,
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
    # the null direction is δm/m = −δl/l (m·l constant), nothing else
    assert abs(abs(c["mass"]) - abs(c["length"])) < 1e-8 and c["mass"] * c["length"] < 0
    assert abs(c["inertia"]) < 1e-8 and abs(c["damping"]) < 1e-8
    # the base parameterisation has full rank
    est2 = rbx.identification.fit_equation_error(
        pendulum.system, pendulum.parameterization(base), d, steps=5
    )
    s2 = np.asarray(est2.singular_values)
    assert s2[-1] / s2[0] > 1e-4


def test_planar_2r_base_parameters_recovered():
    base = planar_2r.Params(
        l1=0.5,
        m2=1.0,
        mx1=0.4,
        mx2=0.25,
        zz1=0.15,
        zz2=0.08,
        damping=(0.1, 0.05),
        coulomb_friction=(0.2, 0.1),
        coulomb_velocity_scale=VS,
    )
    par = planar_2r.parameterization(base)
    truth = np.array(par.initial)
    rng = np.random.default_rng(3)
    T = 300
    t = 0.01 * np.arange(T)
    tau = np.stack(
        [
            4 * np.sin(2 * np.pi * 0.7 * t) + 2 * np.sin(2 * np.pi * 1.9 * t),
            1.5 * np.sin(2 * np.pi * 1.1 * t + 1),
        ],
        1,
    )
    q, qd = rbx.identification.simulate_zoh(
        planar_2r.system,
        base,
        jnp.array([-np.pi / 2, 0.0]),
        jnp.zeros(2),
        jnp.asarray(t),
        jnp.asarray(tau),
        substeps=8,
    )
    rec = rbx.identification.make_recording(t, np.asarray(q), tau, np.asarray(qd))
    w = rbx.identification.make_windows(rec, window=0.5)
    start = rbx.identification.Parameterization(
        par.names, par.to_params, tuple(truth * (1.3 + 0.1 * rng.uniform(size=8))), par.positive
    )
    est = rbx.identification.fit_output_error(
        planar_2r.system, start, w, substeps=2, method="gauss_newton", steps=30
    )
    # fit integrator (2 RK4 substeps) differs from the data generator (8): spec tolerances
    np.testing.assert_allclose(est.theta[:6], truth[:6], rtol=1e-2)  # inertial, viscous
    np.testing.assert_allclose(est.theta[6:], truth[6:], rtol=3e-2)  # Coulomb


def _mujoco_recording(*, T=600, dt=0.005):
    import mujoco

    m_, l_, b_, fc_ = 0.5, 0.5, 0.05, 0.15
    xml = f"""<mujoco><option timestep="0.0005" gravity="0 0 -9.81" integrator="RK4"/>
    <worldbody><body><joint name="j" type="hinge" axis="0 1 0" damping="{b_}"
    frictionloss="{fc_}" armature="0"/>
    <inertial pos="0 0 -{l_}" mass="{m_}" diaginertia="1e-6 1e-6 1e-6"/></body></worldbody>
    <actuator><motor joint="j"/></actuator></mujoco>"""
    model = mujoco.MjModel.from_xml_string(xml)
    data = mujoco.MjData(model)
    sub = int(round(dt / model.opt.timestep))
    t = dt * np.arange(T)
    tau = 1.0 * np.sin(2 * np.pi * 0.6 * t) + 0.5 * np.sin(2 * np.pi * 1.5 * t)
    q, qd = np.zeros(T), np.zeros(T)
    for k in range(T):
        q[k], qd[k] = data.qpos[0], data.qvel[0]
        data.ctrl[0] = tau[k]
        for _ in range(sub):
            mujoco.mj_step(model, data)
    J = m_ * l_**2 + 1e-6
    return t, q, qd, tau, dict(J=J, ml=m_ * l_, b=b_, Fc=fc_)


def test_mujoco_damping_and_frictionloss():
    t, q, qd, tau, truth = _mujoco_recording()
    # MuJoCo frictionloss is a (soft) exact Coulomb law: use a sharp tanh (v_s = 3 mrad/s)
    base = pendulum.Params(mass=1.0, length=0.5, coulomb_velocity_scale=0.003)
    par = pendulum.parameterization(
        base, names=("J", "ml", "b", "Fc"), initial=dict(J=0.1, ml=0.3, b=0.1, Fc=0.05)
    )
    w = rbx.identification.make_windows(
        rbx.identification.make_recording(t, q, tau, qd), window=0.25
    )
    est = rbx.identification.fit_output_error(
        pendulum.system, par, w, substeps=4, method="gauss_newton", steps=30
    )
    th = dict(zip(par.names, np.asarray(est.theta), strict=False))
    assert abs(th["b"] - truth["b"]) / truth["b"] < 0.01, th
    assert abs(th["Fc"] - truth["Fc"]) / truth["Fc"] < 0.03, th


@pytest.mark.slow
def test_interval_calibration_50_seeds(clean, param):
    """σ = 1e-3 rad position noise: truth inside the 95 % interval in ≥ 90 % of 50 runs."""
    t, q, qd, tau = clean
    T = 200
    rec = rbx.identification.make_recording(t[:T], q[:T], tau[:T], qd[:T])
    w = rbx.identification.make_windows(rec, window=0.5)
    w = rbx.identification.Windows(*(jnp.asarray(x) for x in w))
    solve = rbx.identification.output_error_solver(
        pendulum.system,
        param,
        substeps=2,
        estimate_initial_states=True,
        method="gauss_newton",
        steps=12,
    )
    keys = jax.random.split(jax.random.PRNGKey(0), 50)

    def one(key):
        k1, k2 = jax.random.split(key)
        wn = w._replace(
            q=w.q + 1e-3 * jax.random.normal(k1, w.q.shape),
            qd=w.qd + 1e-2 * jax.random.normal(k2, w.qd.shape),
        )
        # windows overlap at their end/start sample: use the same noisy sample
        wn = wn._replace(q=wn.q.at[1:, 0].set(wn.q[:-1, -1]))
        est = solve(wn, jnp.asarray(param.initial))
        lo, hi = rbx.identification.confidence_interval(est)
        return est.theta, lo, hi

    th, lo, hi = jax.jit(jax.vmap(one))(keys)
    truth = _truth(param.names)
    inside = (lo <= truth) & (truth <= hi)
    frac = np.asarray(inside).mean(axis=0)
    assert np.all(np.isfinite(np.asarray(th)))
    assert np.all(frac >= 0.9), dict(zip(param.names, frac, strict=False))
