"""Actuator and sensor effects identified from solve_ivp data with the effect built in."""

import numpy as np
import pytest
import scipy_reference as ref

import rbx
from rbx.systems import pendulum

BASE = pendulum.Params(mass=1.0, length=0.5, coulomb_velocity_scale=ref.VS)


def _fit(
    recs,
    effects,
    *,
    names=("J", "ml", "b", "Fc", "tau0"),
    initial=None,
    substeps=8,
    noise=0.0,
    history=0.0,
    base=BASE,
    start=None,
):
    start = start or dict(J=0.17, ml=0.3, b=0.07, Fc=0.12, tau0=-0.03)  # 20–40 % off
    par = pendulum.parameterization(base, names=names, initial=start)
    opts = rbx.identification.EffectOptions(**{e: True for e in effects}, velocity_scale=ref.VS)
    full = rbx.identification.with_effects(
        par, opts, n_q=1, recordings=tuple(str(i) for i in range(len(recs))), initial=initial
    )
    rng = np.random.default_rng(0)
    ws = []
    for t, q, qd, tau in recs:
        qn = q + noise * rng.normal(size=q.shape)
        rec = rbx.identification.make_recording(t, qn, tau, qd)
        ws.append(rbx.identification.make_windows(rec, window=0.4, history=history, recording=0))
    w = rbx.identification.concat_windows(*ws)
    est = rbx.identification.fit_output_error(
        pendulum.system, full, w, substeps=substeps, method="gauss_newton", steps=30
    )
    return full, est


def _check(full, est, truth, rtol):
    th = dict(zip(full.names, np.asarray(est.theta), strict=True))
    for n, v in truth.items():
        assert abs(th[n] - v) <= rtol * max(abs(v), 1e-3), (n, th[n], v, th)
    assert set(truth) == set(full.names)


def test_delay_continuous_value():
    """d = 7.3 ms (not a whole number of 10 ms samples); the torque interpolated linearly."""
    d = 0.0073
    rec = ref.pendulum_recording(T=300, delay=d)
    full, est = _fit([rec], ("delay",), history=0.02)
    # kinks of the interpolated torque fall inside integrator steps: measured ~1e-5
    _check(full, est, {**ref.PENDULUM, "delay": d}, 1e-4)


def test_first_order_lag():
    lag = 0.012
    rec = ref.pendulum_recording(T=300, lag=lag)
    full, est = _fit([rec], ("lag",), history=0.25)  # the lag state at a window start
    _check(full, est, {**ref.PENDULUM, "lag": lag}, 1e-6)


def test_gain_with_known_first_moment():
    """τ = g τ_m scales the whole equation of motion: g is identifiable only when one
    rigid-body parameter (here m·l) is known."""
    g = 0.85
    rec = ref.pendulum_recording(T=300, gain=g)
    known = pendulum.Params(mass=0.5, length=0.5, coulomb_velocity_scale=ref.VS)  # ml = 0.25
    full, est = _fit([rec], ("gain",), names=("J", "b", "Fc", "tau0"), base=known)
    truth = {n: ref.PENDULUM[n] for n in ("J", "b", "Fc", "tau0")}
    _check(full, est, {**truth, "gain": g}, 1e-6)
    s_all = np.asarray(est.singular_values)
    assert s_all[-1] / s_all[0] > 1e-4  # identifiable with ml fixed


def test_gain_recovered_with_inertia_held_by_fix_parameters():
    """The full model (J, m·l, b, F_c, τ₀, gain) with J held at its value: the other five,
    the gain g = 1.3 among them, recovered from solve_ivp data."""
    g = 1.3
    t, q, qd, tau = ref.pendulum_recording(T=300, gain=g)
    par = pendulum.parameterization(BASE, initial=dict(J=0.17, ml=0.3, b=0.07, Fc=0.12, tau0=-0.03))
    opts = rbx.identification.EffectOptions(gain=True, velocity_scale=ref.VS)
    full = rbx.identification.with_effects(par, opts, n_q=1)
    held = rbx.identification.fix_parameters(full, {"J": ref.PENDULUM["J"]})
    assert held.names == ("ml", "b", "Fc", "tau0", "gain")
    w = rbx.identification.make_windows(
        rbx.identification.make_recording(t, q, tau, qd), window=0.4
    )
    est = rbx.identification.fit_output_error(
        pendulum.system, held, w, substeps=8, method="gauss_newton", steps=30
    )
    truth = {n: ref.PENDULUM[n] for n in held.names if n != "gain"}
    _check(held, est, {**truth, "gain": g}, 1e-6)
    s = np.asarray(est.singular_values)
    assert s[-1] / s[0] > 1e-4  # identifiable once J is held
    with pytest.raises(ValueError, match=r"unknown parameter\(s\) \['JJ'\]; allowed: \['J'"):
        rbx.identification.fix_parameters(full, {"JJ": 0.1})
    with pytest.raises(ValueError, match="J must be a finite number > 0"):
        rbx.identification.fix_parameters(full, {"J": 0.0})


def test_gain_is_not_identifiable_with_every_rigid_body_parameter():
    rec = ref.pendulum_recording(T=200)
    full, est = _fit([rec], ("gain",), names=("J", "ml", "b", "Fc", "tau0"), substeps=2)
    s = np.asarray(est.singular_values)
    assert s[-1] / s[0] < 1e-6
    combo = rbx.identification.identifiable_combinations(est, full.names, rtol=1e-6)
    assert len(combo) == 1 and abs(combo[0]["combination"]["gain"]) > 0.3


def test_stribeck_and_direction_dependent_coulomb():
    """Started within 5 %. The Stribeck law is not convex in v_st: from 30 % off
    (v_st = 0.2 for 0.3) Gauss–Newton falls into v_st → 0, a spike of friction at rest."""
    p = {**ref.PENDULUM, "Fs": 0.08, "v_st": 0.3, "dFc": 0.03}
    rec = ref.pendulum_recording(p, T=400)
    near = {k: 1.05 * v for k, v in p.items()}
    full, est = _fit(
        [rec],
        ("stribeck", "coulomb_asymmetry"),
        start={k: near[k] for k in ("J", "ml", "b", "Fc", "tau0")},
        initial={k: near[k] for k in ("Fs", "v_st", "dFc")},
    )
    _check(full, est, p, 1e-6)  # measured 3e-7


@pytest.mark.slow
def test_per_recording_offsets_and_their_intervals():
    """Two sessions with different sensor offsets, 1 mrad noise: offsets within 4 se."""
    recs = [
        ref.pendulum_recording({**ref.PENDULUM, "tau0": -0.05}, T=300, seed=1),
        ref.pendulum_recording({**ref.PENDULUM, "tau0": 0.04}, T=300, seed=2, q0=0.3),
    ]
    full, est = _fit(recs, ("recording_offsets",), names=("J", "ml", "b", "Fc"), noise=1e-3)
    th = dict(zip(full.names, np.asarray(est.theta), strict=True))
    se = dict(zip(full.names, np.asarray(est.std_error), strict=True))
    # recording_offset enters as +τ_off on the applied torque; the data's τ0 opposes it
    for name, v in (("offset[0]", 0.05), ("offset[1]", -0.04)):
        assert 0 < se[name] < 0.01 and abs(th[name] - v) < 4 * se[name], (name, th, se)


def test_simulate_window_with_gain_and_offset_matches_scipy():
    """ModelParams(system, Effects(gain, offset)): u = g τ_m + τ_off, against solve_ivp."""
    t, q, qd, tau = ref.pendulum_recording({**ref.PENDULUM, "tau0": -0.02}, T=60, gain=0.9)
    sys_p = pendulum.parameterization(BASE).to_params(
        np.array([ref.PENDULUM[n] for n in ("J", "ml", "b", "Fc")] + [0.0])
    )
    e = rbx.identification.Effects(gain=np.array([0.9]), offset=np.array([0.02]))
    qs, qds = rbx.identification.simulate_window(
        pendulum.system,
        rbx.identification.ModelParams(sys_p, e),
        q[:1],
        qd[:1],
        t,
        tau[:, None],
        substeps=8,
    )
    np.testing.assert_allclose(qs[:, 0], q, atol=1e-9)
    np.testing.assert_allclose(qds[:, 0], qd, atol=1e-8)
    q0, _ = rbx.identification.simulate_zoh(
        pendulum.system, sys_p, q[:1], qd[:1], t, tau[:, None], substeps=8
    )
    assert np.max(np.abs(np.asarray(q0[:, 0]) - q)) > 1e-3  # without the effects: different
