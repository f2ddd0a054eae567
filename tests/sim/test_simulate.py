"""rbx.simulate against scipy solve_ivp (DOP853, rtol = atol = 1e-12) and its argument checks."""

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import rbx
from rbx.systems import pendulum, planar_2r

PEND = pendulum.Params(mass=0.7, length=0.3, inertia=0.11, damping=0.05)
ARM = planar_2r.Params(l1=0.7, m2=1.5, mx1=0.5, mx2=0.6, zz1=0.3, zz2=0.35, damping=(0.2, 0.1))
DURATION = 2.0


def pendulum_rhs(t, x):
    th, w = x
    J, mgl, b = 0.11, 0.7 * 9.81 * 0.3, 0.05
    return [w, (-b * w - mgl * np.sin(th)) / J]


def arm_rhs(t, x):
    """Closed-form 2R forward dynamics (the coursework's, corrected), numpy."""
    q1, q2, w1, w2 = x
    p = ARM
    c2, s2 = np.cos(q2), np.sin(q2)
    h = p.mx2 * p.l1 * s2
    M = np.array(
        [
            [p.zz1 + p.zz2 + p.m2 * p.l1**2 + 2 * p.mx2 * p.l1 * c2, p.zz2 + p.mx2 * p.l1 * c2],
            [p.zz2 + p.mx2 * p.l1 * c2, p.zz2],
        ]
    )
    Cqd = np.array([-h * w2 * w1 - h * (w1 + w2) * w2, h * w1**2])
    g = p.gravity
    G = np.array(
        [
            g * (p.mx1 + p.m2 * p.l1) * np.cos(q1) + g * p.mx2 * np.cos(q1 + q2),
            g * p.mx2 * np.cos(q1 + q2),
        ]
    )
    qdd = np.linalg.solve(M, -np.asarray(p.damping) * np.array([w1, w2]) - Cqd - G)
    return [w1, w2, *qdd]


def reference(rhs, x0, t_eval):
    sol = solve_ivp(
        rhs, (0.0, t_eval[-1]), x0, method="DOP853", rtol=1e-12, atol=1e-12, t_eval=t_eval
    )
    assert sol.success
    return sol.y.T


@pytest.mark.parametrize(
    "system,params,rhs,q0,qd0",
    [
        (pendulum.system, PEND, pendulum_rhs, [2.5], [0.0]),
        (planar_2r.system, ARM, arm_rhs, [0.3, 1.2], [1.0, -1.5]),
    ],
    ids=["damped_pendulum", "planar_2r"],
)
def test_rk4_matches_solve_ivp(system, params, rhs, q0, qd0):
    n = len(q0)
    errors = []
    for dt in (0.004, 0.002):
        steps = int(round(DURATION / dt))
        tr = rbx.simulate(
            system,
            params,
            jnp.array(q0),
            jnp.array(qd0),
            dt=dt,
            steps=steps,
            save_every=steps // 20,
        )
        ref = reference(rhs, q0 + qd0, np.asarray(tr.t))
        np.testing.assert_allclose(tr.t, np.linspace(0, DURATION, 21), atol=1e-12)
        x = np.concatenate([tr.q, tr.qd], axis=1)
        errors.append(np.max(np.abs(x - ref)))
        assert x.shape == (21, 2 * n)
    # RK4 is 4th order: the error is small and drops ~16× when dt halves
    assert errors[1] < 1e-6, errors
    assert 11 < errors[0] / errors[1] < 22, errors


def test_save_every_subsamples_the_same_rollout():
    q0, qd0 = jnp.array([0.3, 1.2]), jnp.array([1.0, -1.5])
    full = rbx.simulate(planar_2r.system, ARM, q0, qd0, dt=0.01, steps=60)
    sub = rbx.simulate(planar_2r.system, ARM, q0, qd0, dt=0.01, steps=60, save_every=5)
    assert full.q.shape == (61, 2) and sub.q.shape == (13, 2)
    np.testing.assert_allclose(sub.q, full.q[::5], atol=1e-14)
    np.testing.assert_allclose(sub.qd, full.qd[::5], atol=1e-14)
    np.testing.assert_allclose(sub.t, full.t[::5], atol=1e-14)
    np.testing.assert_array_equal(full.q[0], q0)
    ends = rbx.simulate(planar_2r.system, ARM, q0, qd0, dt=0.01, steps=60, save_every=60)
    assert ends.q.shape == (2, 2)
    np.testing.assert_allclose(ends.q[-1], full.q[-1], atol=1e-14)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(dt=0.0, steps=10), "dt"),
        (dict(dt=-0.01, steps=10), "dt"),
        (dict(dt=0.01, steps=0), "steps"),
        (dict(dt=0.01, steps=2.5), "steps"),
        (dict(dt=0.01, steps=10, save_every=3), "save_every"),
        (dict(dt=0.01, steps=10, save_every=0), "save_every"),
        (dict(dt=0.01, steps=10, method="leapfrog"), "method"),
    ],
)
def test_bad_arguments_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        rbx.simulate(planar_2r.system, ARM, jnp.zeros(2), jnp.zeros(2), **kwargs)


@pytest.mark.parametrize("q0,qd0", [(jnp.zeros(3), jnp.zeros(2)), (jnp.zeros(2), jnp.zeros(1))])
def test_bad_shapes_raise(q0, qd0):
    with pytest.raises(ValueError, match="shape"):
        rbx.simulate(planar_2r.system, ARM, q0, qd0, dt=0.01, steps=10)
