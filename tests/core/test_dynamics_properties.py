"""Structural properties of the derived dynamics, for the shipped and user-defined systems."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

import rbx
from rbx.systems import pendulum, planar_2r

ARM = planar_2r.Params(l1=0.7, m2=1.5, mx1=0.5, mx2=0.6, zz1=0.3, zz2=0.35, damping=(0.2, 0.1))
PEND = pendulum.Params(mass=0.7, length=0.3, inertia=0.11, damping=0.05)
N = 200


# ------------------------------------------------ user-defined systems (a few lines each)


@rbx.params_dataclass
class DoublePendulumParams:
    m1: float = 1.0
    m2: float = 0.8
    l1: float = 0.6
    l2: float = 0.5
    g: float = 9.81


def _dp_points(p, q):  # point masses, θ from straight down
    x1, y1 = p.l1 * jnp.sin(q[0]), -p.l1 * jnp.cos(q[0])
    return (x1, y1), (x1 + p.l2 * jnp.sin(q[1]), y1 - p.l2 * jnp.cos(q[1]))


def _dp_T(p, q, qd):
    (v1x, v1y), (v2x, v2y) = jax.jvp(lambda q: _dp_points(p, q), (q,), (qd,))[1]
    return 0.5 * p.m1 * (v1x**2 + v1y**2) + 0.5 * p.m2 * (v2x**2 + v2y**2)


def _dp_V(p, q):
    (_, y1), (_, y2) = _dp_points(p, q)
    return p.g * (p.m1 * y1 + p.m2 * y2)


double_pendulum = rbx.System(_dp_T, _dp_V, n_q=2, name="double_pendulum")


@rbx.params_dataclass
class CartPoleParams:
    mc: float = 1.0
    mp: float = 0.3
    l: float = 0.5
    g: float = 9.81


cart_pole = rbx.System(
    kinetic_energy=lambda p, q, qd: (
        0.5 * p.mc * qd[0] ** 2
        + 0.5
        * p.mp
        * ((qd[0] + p.l * jnp.cos(q[1]) * qd[1]) ** 2 + (p.l * jnp.sin(q[1]) * qd[1]) ** 2)
    ),
    potential_energy=lambda p, q: -p.mp * p.g * p.l * jnp.cos(q[1]),
    n_q=2,
    coordinate_names=("x", "theta"),
    name="cart_pole",
)

SYSTEMS = {
    "pendulum": (pendulum.system, PEND),
    "planar_2r": (planar_2r.system, ARM),
    "double_pendulum": (double_pendulum, DoublePendulumParams()),
    "cart_pole": (cart_pole, CartPoleParams()),
}


def _states(n_q, seed=0, n=N, dtype=jnp.float64):
    k = jax.random.split(jax.random.PRNGKey(seed), 3)
    q = jax.random.uniform(k[0], (n, n_q), minval=-np.pi, maxval=np.pi, dtype=dtype)
    qd = jax.random.normal(k[1], (n, n_q), dtype=dtype) * 2
    qdd = jax.random.normal(k[2], (n, n_q), dtype=dtype) * 3
    return q, qd, qdd


def test_user_systems_mass_matrix_closed_form():
    q, _, _ = _states(2)
    p = DoublePendulumParams()
    M = jax.jit(jax.vmap(lambda q: rbx.mass_matrix(double_pendulum, p, q)))(q)
    c = np.cos(q[:, 0] - q[:, 1])
    np.testing.assert_allclose(M[:, 0, 0], (p.m1 + p.m2) * p.l1**2, atol=1e-12)
    np.testing.assert_allclose(M[:, 0, 1], p.m2 * p.l1 * p.l2 * c, atol=1e-12)
    np.testing.assert_allclose(M[:, 1, 0], p.m2 * p.l1 * p.l2 * c, atol=1e-12)
    np.testing.assert_allclose(M[:, 1, 1], p.m2 * p.l2**2, atol=1e-12)
    G = jax.vmap(lambda q: rbx.gravity_vector(double_pendulum, p, q))(q)
    np.testing.assert_allclose(G[:, 0], (p.m1 + p.m2) * p.g * p.l1 * np.sin(q[:, 0]), atol=1e-12)
    np.testing.assert_allclose(G[:, 1], p.m2 * p.g * p.l2 * np.sin(q[:, 1]), atol=1e-12)

    cp = CartPoleParams()
    M = jax.jit(jax.vmap(lambda q: rbx.mass_matrix(cart_pole, cp, q)))(q)
    c = np.cos(q[:, 1])
    np.testing.assert_allclose(M[:, 0, 0], cp.mc + cp.mp, atol=1e-12)
    np.testing.assert_allclose(M[:, 0, 1], cp.mp * cp.l * c, atol=1e-12)
    np.testing.assert_allclose(M[:, 1, 0], cp.mp * cp.l * c, atol=1e-12)
    np.testing.assert_allclose(M[:, 1, 1], cp.mp * cp.l**2, atol=1e-12)
    G = jax.vmap(lambda q: rbx.gravity_vector(cart_pole, cp, q))(q)
    np.testing.assert_allclose(G[:, 0], 0.0, atol=1e-12)
    np.testing.assert_allclose(G[:, 1], cp.mp * cp.g * cp.l * np.sin(q[:, 1]), atol=1e-12)


# The structural identities (M SPD, Ṁ − 2C skew, FD ∘ ID, h = C q̇ + G, energy balance,
# vmap/jit/float32) run on every system in tests/systems/test_structure.py.


@jax.jit
def _rk4_energy_error(p, q0, qd0, dt, steps):
    """max_t |E(t) − E(0)| of an RK4 rollout (one compile for every dt and step count)."""
    accel = rbx.sim.make_accel(planar_2r.system, p)
    E = lambda s: rbx.total_energy(planar_2r.system, p, s.q, s.qd)
    s0 = rbx.State(q0, qd0)

    def body(i, carry):
        s, err = carry
        s = rbx.sim.rk4_step(accel, s, i * dt, dt)
        return s, jnp.maximum(err, jnp.abs(E(s) - E(s0)))

    return jax.lax.fori_loop(0, steps, body, (s0, jnp.zeros_like(dt)))[1]


def test_energy_conserved_to_integrator_order():
    """RK4 energy error without damping falls ~2⁴ = 16× per halving of dt."""
    p = ARM.replace(damping=(0.0, 0.0))
    q0, qd0 = jnp.array([0.4, 1.1]), jnp.array([1.5, -2.0])
    dts = (0.008, 0.004, 0.002)
    errors = [float(_rk4_energy_error(p, q0, qd0, dt, int(round(1.0 / dt)))) for dt in dts]
    ratios = np.array(errors[:-1]) / np.array(errors[1:])
    assert errors[-1] < 1e-5, errors  # ~2e-7 of E for this vigorous swing
    assert np.all((ratios > 12) & (ratios < 20)), ratios


def test_grad_wrt_params_matches_central_differences():
    q, qd, tau = _states(2, seed=3, n=8)

    @jax.jit
    def loss(p):
        fd = jax.vmap(lambda q, v, t: rbx.forward_dynamics(planar_2r.system, p, q, v, t))
        return jnp.sum(jnp.sin(fd(q, qd, tau)))

    p0 = jax.tree_util.tree_map(
        jnp.asarray, ARM.replace(damping=(0.2, 0.1), coulomb_friction=(0.0, 0.0))
    )
    p0 = p0.replace(damping=jnp.stack(p0.damping), coulomb_friction=jnp.stack(p0.coulomb_friction))
    g = jax.grad(loss)(p0)
    eps = 1e-6
    checked = 0
    for f in dataclasses.fields(p0):
        val = getattr(p0, f.name)
        arr = np.atleast_1d(np.asarray(val, dtype=float))
        vector = np.ndim(val) > 0
        for i in range(arr.size):

            def shifted(d, name=f.name, arr=arr, i=i, vector=vector):
                a = arr.copy()
                a[i] += d
                return p0.replace(**{name: jnp.asarray(a if vector else a[0])})

            fd = (loss(shifted(eps)) - loss(shifted(-eps))) / (2 * eps)
            ad = np.atleast_1d(np.asarray(getattr(g, f.name)))[i]
            np.testing.assert_allclose(ad, fd, rtol=1e-6, atol=1e-7, err_msg=f.name)
            checked += 1
    assert checked >= 10


def test_grad_wrt_state():
    q, qd, tau = _states(2, seed=4, n=1)
    f = jax.jit(lambda q: rbx.forward_dynamics(planar_2r.system, ARM, q, qd[0], tau[0]))
    J = jax.jit(jax.jacfwd(f))(q[0])
    Jr = jax.jit(jax.jacrev(f))(q[0])
    eps = 1e-6
    fd = np.stack([(f(q[0] + eps * e) - f(q[0] - eps * e)) / (2 * eps) for e in np.eye(2)], 1)
    np.testing.assert_allclose(J, fd, rtol=1e-6, atol=1e-7)
    np.testing.assert_allclose(Jr, J, atol=1e-12)


def test_vmap_over_states_and_params_equals_loop():
    q, qd, tau = _states(2, seed=5, n=6)
    m2s = jnp.linspace(0.5, 2.0, 6)
    params = jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *[ARM.replace(m2=m) for m in m2s])
    fd = jax.jit(lambda p, q, v, t: rbx.forward_dynamics(planar_2r.system, p, q, v, t))
    batched = jax.vmap(fd)(params, q, qd, tau)
    over_states = jax.vmap(fd, in_axes=(None, 0, 0, 0))(ARM, q, qd, tau)
    for n in range(6):
        pn = ARM.replace(m2=m2s[n])
        np.testing.assert_allclose(batched[n], fd(pn, q[n], qd[n], tau[n]), atol=1e-13)
        np.testing.assert_allclose(over_states[n], fd(ARM, q[n], qd[n], tau[n]), atol=1e-13)


def test_jit_with_system_static_or_closed_over():
    q, qd, tau = (a[0] for a in _states(2, seed=7, n=1))
    fd_static = jax.jit(rbx.forward_dynamics, static_argnums=0)
    fd_closed = jax.jit(lambda p, q, v, t: rbx.forward_dynamics(planar_2r.system, p, q, v, t))
    ref = rbx.forward_dynamics(planar_2r.system, ARM, q, qd, tau)
    np.testing.assert_allclose(fd_static(planar_2r.system, ARM, q, qd, tau), ref, atol=1e-13)
    np.testing.assert_allclose(fd_closed(ARM, q, qd, tau), ref, atol=1e-13)
    assert hash(planar_2r.system) == hash(planar_2r.system)


def test_large_system_uses_generic_path():
    """A chain of 8 uncoupled pendula takes the LAPACK / jax.hessian path; same answers."""
    n = 8
    lengths = jnp.linspace(0.5, 1.2, n)
    chain = rbx.System(
        kinetic_energy=lambda p, q, qd: 0.5 * jnp.sum(p * lengths**2 * qd**2),
        potential_energy=lambda p, q: 9.81 * jnp.sum(p * lengths * (1 - jnp.cos(q))),
        n_q=n,
    )
    masses = jnp.linspace(1.0, 2.0, n)
    q, qd, tau = _states(n, seed=8, n=1)
    acc = rbx.forward_dynamics(chain, masses, q[0], qd[0], tau[0])
    ref = (tau[0] - masses * lengths * 9.81 * jnp.sin(q[0])) / (masses * lengths**2)
    np.testing.assert_allclose(acc, ref, atol=1e-12)
    np.testing.assert_allclose(
        rbx.inverse_dynamics(chain, masses, q[0], qd[0], acc), tau[0], atol=1e-12
    )


# An 8-link planar chain of point masses m_k at the link ends, absolute angles q_k from
# straight down, link lengths l_k: x_k = Σ_{i≤k} l_i sin q_i, y_k = −Σ_{i≤k} l_i cos q_i.
CHAIN_M = np.linspace(1.0, 0.3, 8)
CHAIN_L = np.linspace(0.5, 0.2, 8)


def _chain_T(p, q, qd):
    xd = jnp.cumsum(p["l"] * jnp.cos(q) * qd)
    yd = jnp.cumsum(p["l"] * jnp.sin(q) * qd)
    return 0.5 * jnp.sum(p["m"] * (xd**2 + yd**2))


def _chain_V(p, q):
    return p["g"] * jnp.sum(p["m"] * -jnp.cumsum(p["l"] * jnp.cos(q)))


def _chain_reference(q, qd, tau, g=9.81):
    """Closed form, numpy: with S_ij = Σ_{k ≥ max(i,j)} m_k,

    M_ij = S_ij l_i l_j cos(q_i − q_j),   (C q̇)_i = Σ_j S_ij l_i l_j sin(q_i − q_j) q̇_j²,
    G_i = g l_i sin q_i Σ_{k ≥ i} m_k,     q̈ = M⁻¹ (τ − C q̇ − G).
    """
    n = q.size
    tail = np.cumsum(CHAIN_M[::-1])[::-1]  # Σ_{k ≥ i} m_k
    S = tail[np.maximum.outer(np.arange(n), np.arange(n))]
    ll = np.outer(CHAIN_L, CHAIN_L)
    d = q[:, None] - q[None, :]
    M = S * ll * np.cos(d)
    Cqd = (S * ll * np.sin(d)) @ qd**2
    G = g * CHAIN_L * np.sin(q) * tail
    return M, Cqd, G, np.linalg.solve(M, tau - Cqd - G)


def test_coupled_chain_on_the_generic_path_matches_closed_form():
    """n = 8 > 6: jax.hessian for M and LAPACK Cholesky for FD, on a coupled chain (C ≠ 0)."""
    from rbx.core._linalg import _UNROLL_MAX

    chain = rbx.System(_chain_T, _chain_V, n_q=8, name="planar_chain_8")
    assert chain.n_q > _UNROLL_MAX
    p = {"m": jnp.asarray(CHAIN_M), "l": jnp.asarray(CHAIN_L), "g": 9.81}
    q, qd, tau = _states(8, seed=9, n=5)

    @jax.jit
    def engine(q, qd, tau):
        acc = rbx.forward_dynamics(chain, p, q, qd, tau)
        return (
            rbx.mass_matrix(chain, p, q),
            rbx.coriolis_matrix(chain, p, q, qd) @ qd,
            rbx.gravity_vector(chain, p, q),
            rbx.bias_force(chain, p, q, qd),
            acc,
            rbx.inverse_dynamics(chain, p, q, qd, acc),
        )

    for i in range(q.shape[0]):
        qi, vi, ti = (np.asarray(a[i]) for a in (q, qd, tau))
        M, Cqd, G, qdd = _chain_reference(qi, vi, ti)
        assert np.max(np.abs(Cqd)) > 0.1  # coupled: velocity terms matter
        M_e, Cqd_e, G_e, h_e, acc_e, tau_e = (np.asarray(x) for x in engine(qi, vi, ti))
        np.testing.assert_allclose(M_e, M, rtol=0, atol=1e-14)
        np.testing.assert_allclose(Cqd_e, Cqd, rtol=0, atol=1e-12)
        np.testing.assert_allclose(G_e, G, rtol=0, atol=1e-13)
        np.testing.assert_allclose(h_e, Cqd + G, rtol=0, atol=1e-12)
        np.testing.assert_allclose(acc_e, qdd, rtol=0, atol=1e-10 * np.linalg.cond(M))
        np.testing.assert_allclose(tau_e, ti, rtol=0, atol=1e-11)


def test_cholesky_solve_nan_when_not_positive_definite():
    A = jnp.array([[1.0, 2.0], [2.0, 1.0]])
    assert np.all(np.isnan(rbx.core.cholesky_solve(A, jnp.ones(2))))
    A = jnp.array([[4.0, 1.0], [1.0, 3.0]])
    np.testing.assert_allclose(rbx.core.cholesky_solve(A, jnp.array([1.0, 2.0])), [1 / 11, 7 / 11])
