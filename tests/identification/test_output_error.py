"""Output-error identification against scipy solve_ivp (rtol 1e-12) and MuJoCo data."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy_reference as ref
from _optimized import DEFAULT_CODE_GENERATION
from scipy.stats import binom, norm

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


N_DRAWS = 500
LEVEL = 0.95
P_FALSE = 1e-3  # chance that a calibrated interval fails the coverage band, per parameter
WIDTH_BOUND = 1.15  # mean width / empirical spread must lie in [1/1.15, 1.15]


def _coverage_band(n, level=LEVEL, p_false=P_FALSE):
    """Counts [k_lo, k_hi] holding Binomial(n, level) but for p_false/2 on either side."""
    k_lo = int(binom.ppf(p_false / 2, n, level))
    k_hi = int(binom.isf(p_false / 2, n, level))
    return k_lo, k_hi


def _coverage_if_scaled(c, level=LEVEL):
    """True coverage of intervals c× the right width: P(|Z| ≤ c z)."""
    z = norm.ppf(0.5 * (1 + level))
    return 2 * norm.cdf(c * z) - 1


@pytest.mark.slow
def test_intervals_are_calibrated_neither_too_narrow_nor_too_wide(clean, param):
    """σ = 1e-3 rad position noise, estimated window initial states, 500 noise draws fitted
    in one vmapped, compiled solve: each parameter's 95 % interval holds the truth in a
    fraction of draws inside the band of Binomial(500, 0.95) (its 0.05 % and 99.95 %
    quantiles, 0.914–0.978), and the intervals' mean half-width / 1.96 is the empirical
    spread of the estimates within a factor 1.15.

    Why 500: intervals 1.3× too narrow cover 86.8 %, 1.3× too wide 98.9 %; with 500 draws
    the band rejects the first with probability 0.9990 and the second with 0.961 (computed
    below from the binomial), and a calibrated interval passes with probability 0.9993
    (fewer draws cannot do both at this false-alarm rate: 480 is the least). The width
    ratio scatters by 1/√(2·500) ≈ 3.2 %, so 1.15 is 4.4 standard deviations for a
    calibrated interval and a 1.3× error (ratio 1.3 or 0.77) never passes. The same
    recorded sample ends one window and starts the next: it is one measurement (one noise
    value, one residual); counted twice the damping and offset intervals were 7–9 % too
    narrow (coverage 0.925). Every fit starts at the truth and converges in 6
    Gauss–Newton steps (10 give the same estimates to 1e-8); 2 RK4 substeps per 10 ms
    sample keep the model error far below the noise.
    """
    k_lo, k_hi = _coverage_band(N_DRAWS)
    narrow, wide = _coverage_if_scaled(1 / 1.3), _coverage_if_scaled(1.3)
    assert binom.cdf(k_hi, N_DRAWS, narrow) - binom.cdf(k_lo - 1, N_DRAWS, narrow) <= 0.05
    assert binom.cdf(k_hi, N_DRAWS, wide) - binom.cdf(k_lo - 1, N_DRAWS, wide) <= 0.05
    t, q, qd, tau = clean
    rec = rbx.identification.make_recording(t, q, tau, qd)
    w = rbx.identification.complete_windows(rbx.identification.make_windows(rec, window=0.5))
    w = rbx.identification.Windows(*(jnp.asarray(x) for x in w))
    solve = rbx.identification.output_error_solver(
        pendulum.system,
        param,
        substeps=2,
        estimate_initial_states=True,
        method="gauss_newton",
        steps=6,
    )
    truth = np.array([ref.PENDULUM[n] for n in param.names])
    keys = jax.random.split(jax.random.PRNGKey(0), N_DRAWS)

    def one(key):
        k1, k2 = jax.random.split(key)
        wn = w._replace(
            q=w.q + 1e-3 * jax.random.normal(k1, w.q.shape),
            qd=w.qd + 1e-2 * jax.random.normal(k2, w.qd.shape),
        )
        # windows overlap at their end/start sample: the same noisy sample
        wn = wn._replace(q=wn.q.at[1:, 0].set(wn.q[:-1, -1]))
        est = solve(wn, jnp.asarray(truth))
        return est.theta, est.std_error, est.n_residuals

    # 500 fits in one program, bound by run time: XLA's default code generation
    batch = jax.jit(jax.vmap(one)).lower(keys).compile(DEFAULT_CODE_GENERATION)
    th, se, n_res = (np.asarray(x) for x in batch(keys))
    assert np.all(np.isfinite(th)) and np.all(se > 0)
    # every recorded sample the windows cover is one residual, none twice (295 here)
    assert np.all(n_res == np.unique(np.asarray(w.t)).size)
    z = jax.scipy.special.ndtri(0.5 * (1 + LEVEL))
    inside = np.abs(th - truth) <= z * se
    count = dict(zip(param.names, inside.sum(0).tolist(), strict=True))
    assert np.all((inside.sum(0) >= k_lo) & (inside.sum(0) <= k_hi)), (count, k_lo, k_hi)
    ratio = se.mean(0) / th.std(0, ddof=1)
    named = dict(zip(param.names, ratio.round(3).tolist(), strict=True))
    assert np.all((ratio >= 1 / WIDTH_BOUND) & (ratio <= WIDTH_BOUND)), named


def test_a_sample_shared_by_two_windows_counts_once():
    """Contiguous windows share their boundary sample: with estimated initial states its
    residual is kept at the earlier window's end only. Not across recordings (two
    recordings both starting at t = 0 share nothing), and not after a window of weight 0
    (a trimmed window's end is no residual, so the next window keeps its start)."""
    from rbx.identification._output_error import _shared_start

    t, q, qd, tau = ref.pendulum_recording(T=120)
    rec = rbx.identification.make_recording(t, q, tau, qd)
    a = rbx.identification.make_windows(rec, window=0.3, recording=0)
    joined = rbx.identification.concat_windows(a, a)  # a second recording, the same times
    W = a.q.shape[0]
    w = rbx.identification.complete_windows(joined)
    w = rbx.identification.Windows(*(jnp.asarray(x) for x in w))
    first = [False] + [True] * (W - 1)
    np.testing.assert_array_equal(_shared_start(w), first + first)
    trimmed = w._replace(weight=w.weight.at[1].set(0.0))
    expect = [False, True, False] + [True] * (W - 3) + first
    np.testing.assert_array_equal(_shared_start(trimmed), expect)
