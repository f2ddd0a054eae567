"""Output-error identification against scipy solve_ivp (rtol 1e-12) and MuJoCo data."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy_reference as ref
from scipy.stats import binom

import rbx
from rbx.systems import pendulum, planar_2r

BASE = pendulum.Params(mass=1.0, length=0.5, coulomb_velocity_scale=ref.VS)
START = dict(J=0.2, ml=0.35, b=0.1, Fc=0.05, tau0=0.0)


@pytest.fixture(scope="module")
def param():
    return pendulum.parameterization(BASE, initial=START)


@pytest.fixture(scope="module")
def clean():
    return ref.pendulum_recording(T=300)


def _rel(theta, names, truth=ref.PENDULUM):
    t = np.array([truth[n] for n in names])
    return np.abs(np.asarray(theta) - t) / np.abs(t)


def test_noise_free_recovers_every_parameter(clean, param):
    """RK4 with 8 substeps of 1.25 ms against solve_ivp data: ~1e-8 relative error."""
    t, q, qd, tau = clean
    w = rbx.identification.make_windows(
        rbx.identification.make_recording(t, q, tau, qd), window=0.5
    )
    est = rbx.identification.fit_output_error(
        pendulum.system, param, w, substeps=8, method="gauss_newton", steps=25
    )
    assert np.all(_rel(est.theta, param.names) < 5e-8), est.theta


def test_recordings_of_different_rates_and_lengths_fit_jointly(param):
    """Two recordings (100 Hz, 300 samples; 154 Hz, 260 samples): one fit, every parameter.

    A recording whose torque sensor is off by 0.2 N·m is given weight 0 and so must not
    bias the fit; with weight 1 it must.
    """
    recs = [
        ref.pendulum_recording(T=300, dt=0.01, seed=1),
        ref.pendulum_recording(T=260, dt=0.0065, seed=2, q0=0.4),
    ]
    t3, q3, qd3, tau3 = ref.pendulum_recording(T=200, dt=0.008, seed=3)
    mk = lambda r, **kw: rbx.identification.make_windows(
        rbx.identification.make_recording(r[0], r[1], r[3], r[2]), window=0.3, **kw
    )
    good = [mk(r) for r in recs]
    assert good[0].q.shape[1] != good[1].q.shape[1]  # K = 30 and 46
    biased = (t3, q3, qd3, tau3 + 0.2)
    fit = lambda ws: rbx.identification.fit_output_error(
        pendulum.system,
        param,
        rbx.identification.concat_windows(*ws),
        substeps=8,
        method="gauss_newton",
        steps=25,
    )
    est = fit(good + [mk(biased, weight=0.0)])
    assert np.all(_rel(est.theta, param.names) < 5e-8), est.theta
    est_b = fit(good + [mk(biased, weight=1.0)])
    assert np.max(_rel(est_b.theta, param.names)) > 1e-3


def test_gradient_through_simulator_matches_finite_differences(clean, param):
    t, q, qd, tau = clean
    rec = rbx.identification.make_recording(t[:120], q[:120], tau[:120], qd[:120])
    w = rbx.identification.complete_windows(rbx.identification.make_windows(rec, window=0.3))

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


def test_planar_2r_every_base_parameter_from_scipy_data():
    truth = ref.arm_base_parameters()
    base = planar_2r.Params(l1=ref.ARM["l1"], m2=ref.ARM["m2"], coulomb_velocity_scale=ref.VS)
    full = planar_2r.parameterization(base)
    start = truth * np.array([1.3, 0.75, 1.25, 0.8, 1.35, 0.7, 1.3, 0.75])  # every one off
    par = rbx.identification.Parameterization(
        full.names, full.to_params, tuple(start), full.positive
    )
    t, q, qd, tau = ref.arm_recording()
    w = rbx.identification.make_windows(
        rbx.identification.make_recording(t, q, tau, qd), window=0.5
    )
    est = rbx.identification.fit_output_error(
        planar_2r.system, par, w, substeps=8, method="gauss_newton", steps=30
    )
    # RK4 at 1.25 ms against solve_ivp: measured 1e-6 (inertial), 4e-5 (tanh friction)
    np.testing.assert_allclose(est.theta[:4], truth[:4], rtol=3e-6)
    np.testing.assert_allclose(est.theta[4:], truth[4:], rtol=1.5e-4)


def _mujoco_recording(*, frictionloss, T=600, dt=0.005):
    import mujoco

    m_, l_, b_ = 0.5, 0.5, 0.05
    xml = f"""<mujoco><option timestep="0.0005" gravity="0 0 -9.81" integrator="RK4"/>
    <worldbody><body><joint name="j" type="hinge" axis="0 1 0" damping="{b_}"
    frictionloss="{frictionloss}" armature="0"/>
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
    return t, q, qd, tau, dict(J=m_ * l_**2 + 1e-6, ml=m_ * l_, b=b_, Fc=frictionloss)


@pytest.mark.parametrize("frictionloss", [0.0, 0.15])
def test_mujoco_pendulum_every_parameter(frictionloss):
    """Without frictionloss the models agree exactly (RK4 both, 1e-7); MuJoCo's
    frictionloss is a soft constraint, not tanh(q̇/v_s): there the fit is a model
    mismatch, measured at 0.42 % (J), 0.13 % (m·l), 0.47 % (b) and 0.80 % (F_c)."""
    t, q, qd, tau, truth = _mujoco_recording(frictionloss=frictionloss)
    vs = 0.003 if frictionloss else ref.VS
    base = pendulum.Params(mass=1.0, length=0.5, coulomb_velocity_scale=vs)
    names = ("J", "ml", "b", "Fc") if frictionloss else ("J", "ml", "b")
    par = pendulum.parameterization(base, names=names, initial=dict(J=0.1, ml=0.3, b=0.1, Fc=0.05))
    w = rbx.identification.make_windows(
        rbx.identification.make_recording(t, q, tau, qd), window=0.25
    )
    est = rbx.identification.fit_output_error(
        pendulum.system, par, w, substeps=10, method="gauss_newton", steps=30
    )
    rel = _rel(est.theta, names, truth)
    tol = np.array([6e-3, 2e-3, 7e-3, 1.2e-2])[: len(names)] if frictionloss else 1e-7
    assert np.all(rel < tol), dict(zip(names, rel, strict=True))


def _coverage_threshold(n, level=0.95, p_false=1e-3):
    """The smallest fraction f with P(Binomial(n, level) < f n) ≤ p_false."""
    k = int(binom.ppf(p_false, n, level))
    return k / n


@pytest.mark.slow
def test_interval_calibration_50_noise_draws(clean, param):
    """σ = 1e-3 rad position noise: the truth inside the 95 % interval in most of 50 draws.

    Seed-independent by construction: the bound is the 0.1 % quantile of
    Binomial(50, 0.95), so a calibrated interval fails it with probability ≤ 1e-3 per
    parameter whatever the key; the key is fixed only for reproducibility.
    """
    t, q, qd, tau = clean
    rec = rbx.identification.make_recording(t, q, tau, qd)
    w = rbx.identification.complete_windows(rbx.identification.make_windows(rec, window=0.5))
    w = rbx.identification.Windows(*(jnp.asarray(x) for x in w))
    solve = rbx.identification.output_error_solver(
        pendulum.system,
        param,
        substeps=4,
        estimate_initial_states=True,
        method="gauss_newton",
        steps=20,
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
    truth = np.array([ref.PENDULUM[n] for n in param.names])
    frac = np.asarray((lo <= truth) & (truth <= hi)).mean(axis=0)
    assert np.all(np.isfinite(np.asarray(th)))
    assert np.all(frac >= _coverage_threshold(50)), dict(zip(param.names, frac, strict=True))
