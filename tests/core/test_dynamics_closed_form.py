"""Engine vs closed forms written out here, and vs a sympy Euler–Lagrange derivation.

Pendulum (θ = 0 hanging, inertia J about the pivot independent of m·l) and the
coursework's 2R arm (Exercise 5, with its corrections: Christoffel C,
G1 = g (mx1 + m2 l1) cos q1 + g mx2 cos(q1 + q2)), at many random states
(vmapped), to 1e-12.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import sympy as sp

import rbx
from rbx.systems import pendulum, planar_2r

N = 500
TOL = 1e-12

# ----------------------------------------------------------------- pendulum

PEND = pendulum.Params(
    mass=0.7, length=0.3, inertia=0.11, damping=0.05, coulomb_friction=0.02, gravity=9.81
)


def _pendulum_states(seed):
    k = jax.random.split(jax.random.PRNGKey(seed), 3)
    q = jax.random.uniform(k[0], (N, 1), minval=-2 * np.pi, maxval=2 * np.pi)
    qd = jax.random.normal(k[1], (N, 1)) * 3.0
    qdd = jax.random.normal(k[2], (N, 1)) * 5.0
    return q, qd, qdd


def _engine(system, p, q, qd, qdd):
    """M, C, G, h, τ = ID(q̈), FD(τ) and E, vmapped over states."""

    def one(q, v, a):
        tau = rbx.inverse_dynamics(system, p, q, v, a)
        return (
            rbx.mass_matrix(system, p, q),
            rbx.coriolis_matrix(system, p, q, v),
            rbx.gravity_vector(system, p, q),
            rbx.bias_force(system, p, q, v),
            tau,
            rbx.forward_dynamics(system, p, q, v, tau),
            rbx.total_energy(system, p, q, v),
        )

    return jax.vmap(one)(q, qd, qdd)


_engine = jax.jit(_engine, static_argnums=0)


def test_pendulum_closed_form():
    q, qd, qdd = _pendulum_states(0)
    J, ml, g, b, fc = 0.11, 0.7 * 0.3, 9.81, 0.05, 0.02
    M, C, G, h, tau, acc, E = _engine(pendulum.system, PEND, q, qd, qdd)
    th, w, a = q[:, 0], qd[:, 0], qdd[:, 0]
    np.testing.assert_allclose(M[:, 0, 0], J, rtol=0, atol=TOL)
    np.testing.assert_allclose(C, 0.0, rtol=0, atol=TOL)
    np.testing.assert_allclose(G[:, 0], ml * g * np.sin(th), rtol=0, atol=TOL)
    np.testing.assert_allclose(h[:, 0], ml * g * np.sin(th), rtol=0, atol=TOL)
    tau_ref = J * a + b * w + fc * np.sign(w) + ml * g * np.sin(th)
    np.testing.assert_allclose(tau[:, 0], tau_ref, rtol=0, atol=TOL)
    np.testing.assert_allclose(acc, qdd, rtol=0, atol=1e-11)
    np.testing.assert_allclose(E, 0.5 * J * w**2 + ml * g * (1 - np.cos(th)), rtol=0, atol=TOL)


def test_pendulum_default_inertia_is_point_mass():
    p = pendulum.Params(mass=1.3, length=0.4)
    M = rbx.mass_matrix(pendulum.system, p, jnp.array([0.3]))
    np.testing.assert_allclose(M, [[1.3 * 0.4**2]], rtol=0, atol=TOL)


def test_pendulum_smooth_coulomb():
    p = PEND.replace(coulomb_velocity_scale=0.1)
    qd = jnp.linspace(-1, 1, 41)[:, None]
    Q = jax.vmap(lambda v: rbx.generalized_force(pendulum.system, p, jnp.zeros(1), v))(qd)
    np.testing.assert_allclose(Q[:, 0], -0.05 * qd[:, 0] - 0.02 * np.tanh(qd[:, 0] / 0.1), atol=TOL)


# ------------------------------------------------------------------ 2R arm

ARM = planar_2r.Params(
    l1=0.7,
    m2=1.5,
    mx1=0.5,
    mx2=0.6,
    zz1=0.3,
    zz2=0.35,
    gravity=9.81,
    damping=(0.2, 0.1),
    coulomb_friction=(0.05, 0.03),
)


def arm_closed_form(p, q, qd, qdd):
    """Exercise 5 closed forms (corrected), numpy, batched over rows."""
    q1, q2 = q[:, 0], q[:, 1]
    w1, w2 = qd[:, 0], qd[:, 1]
    c2, s2 = np.cos(q2), np.sin(q2)
    l1, m2, mx1, mx2, zz1, zz2, g = p.l1, p.m2, p.mx1, p.mx2, p.zz1, p.zz2, p.gravity
    h = mx2 * l1 * s2
    M = np.empty((len(q), 2, 2))
    M[:, 0, 0] = zz1 + zz2 + m2 * l1**2 + 2 * mx2 * l1 * c2
    M[:, 0, 1] = M[:, 1, 0] = zz2 + mx2 * l1 * c2
    M[:, 1, 1] = zz2
    C = np.empty((len(q), 2, 2))
    C[:, 0, 0] = -h * w2
    C[:, 0, 1] = -h * (w1 + w2)
    C[:, 1, 0] = h * w1
    C[:, 1, 1] = 0.0
    G = np.stack(
        [
            g * (mx1 + m2 * l1) * np.cos(q1) + g * mx2 * np.cos(q1 + q2),
            g * mx2 * np.cos(q1 + q2),
        ],
        axis=-1,
    )
    b, fc = np.asarray(p.damping), np.asarray(p.coulomb_friction)
    tau = (
        np.einsum("nij,nj->ni", M, qdd)
        + np.einsum("nij,nj->ni", C, qd)
        + G
        + b * qd
        + fc * np.sign(qd)
    )
    return M, C, G, tau


def _arm_states(seed, n=N):
    k = jax.random.split(jax.random.PRNGKey(seed), 3)
    q = jax.random.uniform(k[0], (n, 2), minval=-np.pi, maxval=np.pi)
    qd = jax.random.normal(k[1], (n, 2)) * 2.0
    qdd = jax.random.normal(k[2], (n, 2)) * 4.0
    return q, qd, qdd


def test_arm_closed_form():
    q, qd, qdd = _arm_states(1)
    M, C, G, h, tau, acc, _ = _engine(planar_2r.system, ARM, q, qd, qdd)
    Mr, Cr, Gr, taur = arm_closed_form(ARM, np.asarray(q), np.asarray(qd), np.asarray(qdd))
    np.testing.assert_allclose(M, Mr, rtol=0, atol=TOL)
    np.testing.assert_allclose(C, Cr, rtol=0, atol=TOL)
    np.testing.assert_allclose(G, Gr, rtol=0, atol=TOL)
    np.testing.assert_allclose(h, np.einsum("nij,nj->ni", Cr, qd) + Gr, rtol=0, atol=TOL)
    np.testing.assert_allclose(tau, taur, rtol=0, atol=TOL)
    np.testing.assert_allclose(acc, qdd, rtol=0, atol=1e-11)


def test_arm_report_coriolis_factorisation_is_not_christoffel():
    """Coursework Ex 5.1: [[0, −h(2q̇1+q̇2)], [h q̇1, 0]] gives C q̇ but is not the engine's C."""
    q, qd, qdd = _arm_states(2)
    C = _engine(planar_2r.system, ARM, q, qd, qdd)[1]
    h = ARM.mx2 * ARM.l1 * np.sin(np.asarray(q[:, 1]))
    w1, w2 = np.asarray(qd[:, 0]), np.asarray(qd[:, 1])
    C_report = np.zeros((N, 2, 2))
    C_report[:, 0, 1] = -h * (2 * w1 + w2)
    C_report[:, 1, 0] = h * w1
    np.testing.assert_allclose(
        np.einsum("nij,nj->ni", C, qd), np.einsum("nij,nj->ni", C_report, qd), atol=TOL
    )
    assert np.max(np.abs(np.asarray(C) - C_report)) > 1e-3


# ------------------------------------------------------------------ sympy


@pytest.fixture(scope="module")
def sympy_arm():
    """Euler–Lagrange equations of the 2R arm derived symbolically from its energies.

    Independent of the engine's body-frame formula: body 2 is written with
    König's theorem (mass m2 at its centre of mass c2 = mx2/m2 along link 2,
    inertia about the COM zz2 − m2 c2²); body 1 turns about its fixed origin.
    """
    t = sp.symbols("t")
    l1, m2, mx1, mx2, zz1, zz2, g = sp.symbols("l1 m2 mx1 mx2 zz1 zz2 g", positive=True)
    q1, q2 = sp.Function("q1")(t), sp.Function("q2")(t)
    c2 = mx2 / m2
    xc = l1 * sp.cos(q1) + c2 * sp.cos(q1 + q2)
    yc = l1 * sp.sin(q1) + c2 * sp.sin(q1 + q2)
    w1, w2 = q1.diff(t), q1.diff(t) + q2.diff(t)
    T = (
        sp.Rational(1, 2) * zz1 * w1**2
        + sp.Rational(1, 2) * m2 * (xc.diff(t) ** 2 + yc.diff(t) ** 2)
        + sp.Rational(1, 2) * (zz2 - m2 * c2**2) * w2**2
    )
    V = g * mx1 * sp.sin(q1) + g * m2 * yc
    L = T - V
    qs = [q1, q2]
    tau = [L.diff(qi.diff(t)).diff(t) - L.diff(qi) for qi in qs]
    Q, QD, QDD = sp.symbols("Q1:3"), sp.symbols("QD1:3"), sp.symbols("QDD1:3")
    subs = {}
    for i, qi in enumerate(qs):
        subs[qi.diff(t, 2)] = QDD[i]
    for i, qi in enumerate(qs):
        subs[qi.diff(t)] = QD[i]
    for i, qi in enumerate(qs):
        subs[qi] = Q[i]
    tau = [sp.expand(e.subs(subs)) for e in tau]
    Tq = sp.expand(T.subs(subs))
    M = sp.hessian(Tq, QD)
    G = [sp.diff(V.subs(subs), Qi) for Qi in Q]
    syms = (l1, m2, mx1, mx2, zz1, zz2, g)
    return dict(tau=tau, M=M, G=G, syms=syms, Q=Q, QD=QD, QDD=QDD)


def test_sympy_matches_handwritten_closed_form(sympy_arm):
    """The sympy M and G simplify to the (corrected) closed forms used above."""
    l1, m2, mx1, mx2, zz1, zz2, g = sympy_arm["syms"]
    Q = sympy_arm["Q"]
    M_ref = sp.Matrix(
        [
            [zz1 + zz2 + m2 * l1**2 + 2 * mx2 * l1 * sp.cos(Q[1]), zz2 + mx2 * l1 * sp.cos(Q[1])],
            [zz2 + mx2 * l1 * sp.cos(Q[1]), zz2],
        ]
    )
    assert sp.trigsimp(sp.expand(sympy_arm["M"] - M_ref)) == sp.zeros(2, 2)
    G_ref = [
        g * (mx1 + m2 * l1) * sp.cos(Q[0]) + g * mx2 * sp.cos(Q[0] + Q[1]),
        g * mx2 * sp.cos(Q[0] + Q[1]),
    ]
    for a, b in zip(sympy_arm["G"], G_ref, strict=True):
        assert sp.expand(sp.expand_trig(a - b)) == 0


def test_engine_matches_sympy_euler_lagrange(sympy_arm):
    p = ARM.replace(damping=(0.0, 0.0), coulomb_friction=(0.0, 0.0))
    f = sp.lambdify(
        (*sympy_arm["syms"], *sympy_arm["Q"], *sympy_arm["QD"], *sympy_arm["QDD"]),
        sympy_arm["tau"],
        "numpy",
    )
    q, qd, qdd = (np.asarray(a) for a in _arm_states(3))
    consts = (p.l1, p.m2, p.mx1, p.mx2, p.zz1, p.zz2, p.gravity)
    tau_ref = np.stack(f(*consts, *q.T, *qd.T, *qdd.T), axis=-1)
    tau = _engine(planar_2r.system, p, q, qd, qdd)[4]
    np.testing.assert_allclose(tau, tau_ref, rtol=0, atol=TOL)
