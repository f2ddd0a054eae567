"""Shooting windows: cutting, joining recordings of different rates, padding; their
prediction errors against solve_ivp predictions of every window."""

import jax.numpy as jnp
import numpy as np
import pytest
import scipy_reference as ref
from scipy.integrate import solve_ivp

import rbx
from rbx.systems import pendulum

BASE = pendulum.Params(mass=1.0, length=0.5, coulomb_velocity_scale=ref.VS)
PAR = pendulum.parameterization(BASE)
OTHER = dict(J=0.16, ml=0.23, b=0.07, Fc=0.12, tau0=-0.02)  # not the data's parameters


def _rec(T, dt, seed, q0=0.0):
    t, q, qd, tau = ref.pendulum_recording(T=T, dt=dt, seed=seed, q0=q0)
    return rbx.identification.make_recording(t, q, tau, qd, name=f"r{seed}")


@pytest.fixture(scope="module")
def two():
    return _rec(120, 0.01, 1), _rec(100, 0.0065, 2, q0=0.4)


def _scipy_window_predictions(w, p):
    """Each window simulated by solve_ivp from its measured state, torque held."""
    w = rbx.identification.complete_windows(w)
    W, K1, _ = w.q.shape
    out = np.zeros((W, K1))
    for i in range(W):
        y = [w.q[i, 0, 0], w.qd[i, 0, 0]]
        out[i, 0] = y[0]
        for k in range(K1 - 1):
            a, b = w.t[i, k], w.t[i, k + 1]
            if b > a:
                y = solve_ivp(
                    lambda _t, x, u=w.tau[i, k, 0]: [x[1], ref.pendulum_accel(x[0], x[1], u, p)],
                    (a, b),
                    y,
                    rtol=1e-12,
                    atol=1e-12,
                ).y[:, -1]
            out[i, k + 1] = y[0]
    return out


def _theta(p):
    return PAR.to_params(jnp.asarray([p[n] for n in PAR.names]))


def test_make_windows_shapes_history_and_recording(two):
    r, _ = two
    assert isinstance(r, rbx.identification.Recording)
    H = int(np.ceil(0.025 / r.median_dt))
    assert H == 3
    w = rbx.identification.make_windows(r, window=0.1, history=0.025, recording=4, weight=2.0)
    assert w.q.shape == (11, 11, 1) and w.history_t.shape == (11, 3)
    np.testing.assert_array_equal(w.t[1], r.t[10:21])
    np.testing.assert_array_equal(w.history_t[1], r.t[7:10])
    np.testing.assert_array_equal(w.history_tau[0, :, 0], r.tau[[0, 0, 0], 0])  # before t0
    assert np.all(w.recording == 4) and np.all(w.weight == 2.0) and np.all(w.mask == 1)
    for bad in (dict(window=0.0), dict(window=0.1, history=-1.0), dict(window=0.1, weight=-1)):
        with pytest.raises(rbx.identification.DataError):
            rbx.identification.make_windows(r, **bad)


def test_concat_windows_of_different_rates(two):
    a, b = (rbx.identification.make_windows(r, window=0.2) for r in two)
    assert a.q.shape[1] == 21 and b.q.shape[1] == 32
    w = rbx.identification.concat_windows(a, b)
    assert w.q.shape == (a.q.shape[0] + b.q.shape[0], 32, 1)
    na = a.q.shape[0]
    assert np.all(w.mask[:na, :21] == 1) and np.all(w.mask[:na, 21:] == 0)
    assert np.all(w.mask[na:] == 1)
    np.testing.assert_array_equal(w.recording, np.r_[np.zeros(na), np.ones(b.q.shape[0])])
    np.testing.assert_array_equal(w.t[:na, 21:], np.repeat(a.t[:, -1:], 11, 1))
    # padding is a zero-length interval: the prediction stays at the window's last state
    q, _ = rbx.identification.shooting_predictions(pendulum.system, _theta(OTHER), w, substeps=4)
    qa, _ = rbx.identification.shooting_predictions(pendulum.system, _theta(OTHER), a, substeps=4)
    np.testing.assert_allclose(q[:na, :21], qa, rtol=0, atol=1e-14)
    np.testing.assert_allclose(q[:na, 21:], np.repeat(qa[:, -1:], 11, 1), rtol=0, atol=1e-14)
    with pytest.raises(rbx.identification.DataError, match="joint counts"):
        rbx.identification.concat_windows(a, a._replace(q=np.zeros((*a.q.shape[:2], 2))))
    with pytest.raises(rbx.identification.DataError):
        rbx.identification.concat_windows()


def test_window_rmse_and_shooting_rmse_match_scipy(two):
    """Errors of rbx's predictions at parameters other than the data's, against
    solve_ivp predictions of the same windows (two rates joined, weights 2 and 1)."""
    a = rbx.identification.make_windows(two[0], window=0.2, weight=2.0)
    b = rbx.identification.make_windows(two[1], window=0.2)
    w = rbx.identification.concat_windows(a, b)
    pred = np.concatenate(
        [
            np.pad(_scipy_window_predictions(a, OTHER), ((0, 0), (0, 11)), mode="edge"),
            _scipy_window_predictions(b, OTHER),
        ]
    )
    e = pred[:, 1:] - w.q[:, 1:, 0]
    m = w.mask[:, 1:]
    ref_w = np.sqrt(np.sum(m * e**2, 1) / m.sum(1))
    got = rbx.identification.window_rmse(pendulum.system, _theta(OTHER), w, substeps=8)
    np.testing.assert_allclose(got, ref_w, rtol=1e-7)
    assert np.all(ref_w > 1e-4)  # the parameters differ: errors are not trivial zeros
    om = w.weight[:, None] * m
    ref_all = np.sqrt(np.sum(om * e**2) / np.sum(om))
    got_all = rbx.identification.shooting_rmse(pendulum.system, _theta(OTHER), w, substeps=8)
    np.testing.assert_allclose(got_all, ref_all, rtol=1e-7)


def test_pad_windows_changes_nothing_but_shapes(two):
    w = rbx.identification.make_windows(two[0], window=0.2)
    p = rbx.identification.pad_windows(w, 9, n_samples=30, n_history=2)
    assert p.q.shape == (9, 30, 1) and p.history_t.shape == (9, 2)
    assert np.all(p.weight[5:] == 0) and np.all(p.mask[:, 21:] == 0)
    kw = dict(substeps=2)
    r0 = rbx.identification.shooting_rmse(pendulum.system, _theta(OTHER), w, **kw)
    r1 = rbx.identification.shooting_rmse(pendulum.system, _theta(OTHER), p, **kw)
    np.testing.assert_allclose(r1, r0, rtol=1e-13)
    np.testing.assert_allclose(
        rbx.identification.window_rmse(pendulum.system, _theta(OTHER), p, **kw)[:5],
        rbx.identification.window_rmse(pendulum.system, _theta(OTHER), w, **kw),
        rtol=1e-13,
    )
    with pytest.raises(ValueError, match="cannot pad"):
        rbx.identification.pad_windows(w, 3)


def test_trim_windows_drops_outliers_and_non_finite_predictions(two):
    w = rbx.identification.complete_windows(rbx.identification.make_windows(two[0], window=0.2))
    tau = np.array(w.tau)
    tau[2] = 1e308  # the prediction of window 2 overflows: inf/nan
    q = np.array(w.q)
    q[4, 1:] += 1.0  # window 4 disagrees with every model by 1 rad
    w = w._replace(tau=tau, q=q)
    truth = _theta(ref.PENDULUM)
    e = np.asarray(rbx.identification.window_rmse(pendulum.system, truth, w, substeps=4))
    assert not np.isfinite(e[2])
    trimmed, dropped = rbx.identification.trim_windows(
        pendulum.system, truth, w, factor=5.0, substeps=4
    )
    np.testing.assert_array_equal(np.flatnonzero(dropped), [2, 4])
    np.testing.assert_array_equal(np.asarray(trimmed.weight), [1, 1, 0, 1, 0])
    finite = rbx.identification.shooting_rmse(pendulum.system, truth, trimmed, substeps=4)
    assert np.isfinite(finite) and finite < 1e-6
    all_bad = w._replace(tau=np.full_like(tau, 1e308))
    with pytest.raises(rbx.identification.DataError, match="finite"):
        rbx.identification.trim_windows(pendulum.system, truth, all_bad, factor=5.0)


def test_zero_weight_diverging_window_does_not_poison_the_fit(two):
    """A dropped window whose prediction is inf/nan contributes exactly zero residual."""
    w = rbx.identification.complete_windows(rbx.identification.make_windows(two[0], window=0.2))
    tau = np.array(w.tau)
    tau[1] = 1e308
    weight = np.array(w.weight)
    weight[1] = 0.0
    w = w._replace(tau=tau, weight=weight)
    par = pendulum.parameterization(BASE, initial=dict(J=0.2, ml=0.35, b=0.1, Fc=0.05))
    est = rbx.identification.fit_output_error(
        pendulum.system, par, w, substeps=8, method="gauss_newton", steps=25
    )
    truth = np.array([ref.PENDULUM[n] for n in par.names])
    assert np.all(np.isfinite(np.asarray(est.std_error)))
    np.testing.assert_allclose(est.theta, truth, rtol=1e-6)
