"""Integrators: convergence orders against scipy DOP853, symplectic energy, decimation, vmap."""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import rbx
from rbx.systems import pendulum, planar_2r

# ---------------------------------------------------------------- references (hand-written)

PEND = pendulum.Params(mass=1.3, length=0.7, damping=0.4, inertia=0.8)
ARM = planar_2r.Params(l1=0.9, m2=1.2, mx1=0.6, mx2=0.4, zz1=0.5, zz2=0.3, damping=(0.3, 0.2))


def pendulum_rhs(t, x, p=PEND):
    th, w = x
    J = p.inertia
    return [w, (-p.damping * w - p.mass * p.gravity * p.length * np.sin(th)) / J]


def arm_rhs(t, x, p=ARM):
    q1, q2, w1, w2 = x
    c2, s2 = np.cos(q2), np.sin(q2)
    h = p.mx2 * p.l1 * s2
    M = np.array(
        [
            [p.zz1 + p.zz2 + p.m2 * p.l1**2 + 2 * p.mx2 * p.l1 * c2, p.zz2 + p.mx2 * p.l1 * c2],
            [p.zz2 + p.mx2 * p.l1 * c2, p.zz2],
        ]
    )
    C = np.array([[-h * w2, -h * (w1 + w2)], [h * w1, 0.0]])
    g = p.gravity
    G = np.array(
        [
            g * (p.mx1 + p.m2 * p.l1) * np.cos(q1) + g * p.mx2 * np.cos(q1 + q2),
            g * p.mx2 * np.cos(q1 + q2),
        ]
    )
    qd = np.array([w1, w2])
    qdd = np.linalg.solve(M, -C @ qd - G - np.asarray(p.damping) * qd)
    return [w1, w2, *qdd]


CASES = {
    "pendulum": (pendulum.system, PEND, pendulum_rhs, np.array([2.0]), np.array([0.5])),
    "planar_2r": (planar_2r.system, ARM, arm_rhs, np.array([0.3, -0.8]), np.array([1.0, -0.5])),
}
T_END = 2.0
# Steps per method: in the asymptotic range and above the reference's 1e-12 floor.
NS = {
    "euler": [400, 800, 1600, 3200],
    "semi_implicit_euler": [400, 800, 1600, 3200],
    "verlet": [50, 100, 200, 400],
    "rk4": [20, 40, 80, 160],
}


@functools.partial(jax.jit, static_argnames=("system", "method"))
def _integrate_many(system, params, q0, qd0, dts, ns, *, method):
    """Final state after n steps of size dt, for every (dt, n) pair (one compilation)."""
    accel = rbx.sim.make_accel(system, params)
    step = rbx.sim.INTEGRATORS[method]

    def one(dt, n):
        def body(i, c):
            s, t = c
            return step(accel, s, t, dt), t + dt

        s, _ = jax.lax.fori_loop(0, n, body, (rbx.State(q0, qd0), jnp.zeros((), q0.dtype)))
        return jnp.concatenate([s.q, s.qd])

    return jax.vmap(one)(dts, ns)


@functools.lru_cache
def _reference(name):
    _, _, rhs, q0, qd0 = CASES[name]
    sol = solve_ivp(rhs, (0, T_END), [*q0, *qd0], method="DOP853", rtol=1e-12, atol=1e-12)
    return sol.y[:, -1]


@pytest.mark.parametrize("name", sorted(CASES))
@pytest.mark.parametrize("method", sorted(rbx.sim.INTEGRATORS))
def test_convergence_order(name, method):
    system, params, _, q0, qd0 = CASES[name]
    ns = np.asarray(NS[method])
    dts = T_END / ns
    xs = np.asarray(
        _integrate_many(
            system,
            params,
            jnp.asarray(q0),
            jnp.asarray(qd0),
            jnp.asarray(dts),
            jnp.asarray(ns),
            method=method,
        )
    )
    err = np.max(np.abs(xs - _reference(name)), axis=1)
    slope = np.polyfit(np.log(dts), np.log(err), 1)[0]
    assert abs(slope - rbx.sim.INTEGRATORS[method].order) <= 0.3, (method, name, slope, err)
    assert err[-1] < err[0]


def test_simulate_matches_the_step_loop_and_scipy():
    system, params, _, q0, qd0 = CASES["planar_2r"]
    tr = rbx.simulate(system, params, q0, qd0, dt=T_END / 400, steps=400, method="rk4")
    ref = _reference("planar_2r")
    np.testing.assert_allclose(np.concatenate([tr.q[-1], tr.qd[-1]]), ref, atol=1e-9)
    fin = rbx.sim.simulate_final(system, params, q0, qd0, dt=T_END / 400, steps=400)
    np.testing.assert_allclose(fin.q, tr.q[-1], rtol=0, atol=1e-14)
    np.testing.assert_allclose(fin.t, T_END, rtol=1e-12)


def test_controller_in_the_vector_field_matches_scipy():
    kp, kd, target = 6.0, 1.5, 0.4

    def pd(params, state, t, gains):
        return -gains[0] * (state.q - target) - gains[1] * state.qd

    ctrl = jax.tree_util.Partial(pd, gains=jnp.array([kp, kd]))
    ctrl = jax.tree_util.Partial(
        lambda params, state, t, g: pd(params, state, t, g), g=jnp.array([kp, kd])
    )
    tr = rbx.simulate(pendulum.system, PEND, 1.0, 0.0, dt=0.005, steps=400, controller=ctrl)

    def rhs(t, x):
        th, w = x
        tau = -kp * (th - target) - kd * w
        return [
            w,
            (tau - PEND.damping * w - PEND.mass * PEND.gravity * PEND.length * np.sin(th))
            / PEND.inertia,
        ]

    sol = solve_ivp(rhs, (0, 2.0), [1.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose([tr.q[-1, 0], tr.qd[-1, 0]], sol.y[:, -1], atol=1e-9)
    np.testing.assert_allclose(tr.tau[-1, 0], -kp * (tr.q[-1, 0] - target) - kd * tr.qd[-1, 0])


# ---------------------------------------------------------------- symplectic energy

UNDAMPED = pendulum.Params(mass=1.0, length=1.0)


def _energy_deviation(params, carry, state, t):
    E = rbx.total_energy(pendulum.system, params, state.q, state.qd)
    e0 = jnp.where(jnp.isnan(carry["e0"]), E, carry["e0"])
    dev = jnp.abs(E - e0)
    early = jnp.where(t <= 100.0, jnp.maximum(carry["early"], dev), carry["early"])
    return dict(e0=e0, early=early, all=jnp.maximum(carry["all"], dev), last=E - e0)


_INIT = dict(e0=jnp.array(jnp.nan), early=jnp.array(0.0), all=jnp.array(0.0), last=jnp.array(0.0))


@pytest.fixture(scope="module")
def long_runs():
    out = {}
    for method in ("euler", "semi_implicit_euler", "verlet"):
        fin = rbx.sim.simulate_final(
            pendulum.system,
            UNDAMPED,
            1.0,
            0.0,
            dt=0.01,
            steps=100_000,
            method=method,
            reduce=_energy_deviation,
            init=_INIT,
        )
        out[method] = jax.tree_util.tree_map(float, fin.carry)
    return out


@pytest.mark.parametrize("method", ["semi_implicit_euler", "verlet"])
def test_symplectic_energy_stays_bounded_over_1e5_steps(long_runs, method):
    c = long_runs[method]
    E0 = 9.81 * (1 - np.cos(1.0))
    # Bounded: the worst deviation over 1000 s is no worse than over the first 100 s
    # (oscillating O(h^p) error, no secular drift), and small.
    assert c["all"] <= 1.05 * c["early"]
    assert c["all"] < (0.05 if method == "semi_implicit_euler" else 1e-3) * E0
    # ...whereas explicit Euler drifts far away.
    assert long_runs["euler"]["all"] > 100 * c["all"]
    assert long_runs["euler"]["last"] > 2 * long_runs["euler"]["early"]  # still growing


# ---------------------------------------------------------------- decimation and vmap


def test_save_every_and_final_and_reduce_agree_with_the_full_trajectory():
    system, params, _, q0, qd0 = CASES["planar_2r"]
    full = rbx.simulate(system, params, q0, qd0, dt=0.01, steps=60, method="verlet")
    dec = rbx.simulate(system, params, q0, qd0, dt=0.01, steps=60, method="verlet", save_every=20)
    for a, b in zip(dec, full, strict=True):
        np.testing.assert_allclose(a, b[::20], rtol=0, atol=1e-14)
    assert dec.q.shape == (4, 2)

    def max_speed(params, c, s, t):
        return jnp.maximum(c, jnp.max(jnp.abs(s.qd)))

    fin = rbx.sim.simulate_final(
        system,
        params,
        q0,
        qd0,
        dt=0.01,
        steps=60,
        method="verlet",
        reduce=max_speed,
        init=jnp.array(0.0),
    )
    np.testing.assert_allclose(fin.q, full.q[-1], rtol=0, atol=1e-14)
    np.testing.assert_allclose(fin.carry, np.max(np.abs(full.qd)), rtol=1e-14)


def test_vmap_of_simulate_equals_each_simulate():
    X = jnp.asarray(np.random.default_rng(0).uniform(-2, 2, (5, 2)))

    def sim(x):
        return rbx.simulate(pendulum.system, PEND, x[:1], x[1:], dt=0.02, steps=50)

    batched = jax.vmap(sim)(X)
    for i in range(X.shape[0]):
        single = sim(X[i])
        for a, b in zip(batched, single, strict=True):
            np.testing.assert_allclose(a[i], b, rtol=1e-13, atol=1e-14)


@pytest.mark.parametrize("method", sorted(rbx.sim.INTEGRATORS))
def test_float32_is_kept(method):
    q0 = jnp.array([0.3, -0.2], jnp.float32)
    tr = rbx.simulate(
        planar_2r.system, ARM, q0, jnp.zeros(2, jnp.float32), dt=0.01, steps=4, method=method
    )
    assert tr.q.dtype == tr.qd.dtype == tr.t.dtype == jnp.float32
    fin = rbx.sim.simulate_final(planar_2r.system, ARM, q0, q0, dt=0.01, steps=4, method=method)
    assert fin.q.dtype == fin.qd.dtype == jnp.float32


def test_bad_arguments_raise():
    with pytest.raises(ValueError, match="method"):
        rbx.sim.simulate_final(pendulum.system, PEND, 0.1, 0.0, dt=0.1, steps=3, method="leapfrog")
    with pytest.raises(ValueError, match="steps"):
        rbx.sim.simulate_final(pendulum.system, PEND, 0.1, 0.0, dt=0.1, steps=0)
    with pytest.raises(ValueError, match="dt"):
        rbx.sim.simulate_final(pendulum.system, PEND, 0.1, 0.0, dt=-0.1, steps=3)
    with pytest.raises(ValueError, match="init"):
        rbx.sim.simulate_final(
            pendulum.system, PEND, 0.1, 0.0, dt=0.1, steps=3, reduce=lambda p, c, s, t: c
        )
    with pytest.raises(ValueError, match="shape"):
        rbx.sim.simulate_final(planar_2r.system, ARM, 0.1, 0.0, dt=0.1, steps=3)


def test_rk4_stage_loop_performs_the_inline_step():
    """A field marked ``compile_once`` runs RK4's stages in a loop: the same values
    (to a few ulp), its derivative too, with the field traced once in the program."""
    calls = []

    def field(q, qd, t):
        calls.append(1)
        return -jnp.sin(q) * (1.0 + 0.3 * jnp.cos(t)) - 0.1 * qd * jnp.abs(qd)

    def looped(q, qd, t):
        return field(q, qd, t)

    looped.compile_once = True
    x = rbx.State(jnp.array([0.3, -1.2, 2.0]), jnp.array([0.5, 0.1, -3.0]))
    step = lambda f: jax.jit(lambda s, h: rbx.sim.rk4_step(f, s, 0.37, h))
    a, b = step(field)(x, 1e-2), step(looped)(x, 1e-2)
    np.testing.assert_allclose(b.q, a.q, rtol=4e-16)
    np.testing.assert_allclose(b.qd, a.qd, rtol=4e-16)
    da = jax.jacfwd(lambda s: step(field)(s, 1e-2).qd)(x)
    db = jax.jacfwd(lambda s: step(looped)(s, 1e-2).qd)(x)
    np.testing.assert_allclose(db.q, da.q, rtol=1e-14, atol=1e-15)
    calls.clear()
    jax.make_jaxpr(lambda s: rbx.sim.rk4_step(looped, s, 0.0, 1e-2))(x)
    assert len(calls) == 1
