"""Structural identities of the derived dynamics, run on every system case of conftest.py.

    M(q) symmetric positive definite        Ṁ − 2C skew-symmetric (Ṁ by jvp along q ⊕ s q̇)
    FD(ID(q̈)) = q̈,   h = C q̇ + G           dE/dt = q̇ᵀ(τ + Q_nc) along q̈ = FD(τ)
    vmap = loop,  jit = eager,  float32 in → float32 out (and ≈ float64)

On a configuration manifold (a floating base) q̇ is the velocity v and the motion is
q ⊕ s v (``rbx.integrate``). Tolerances are relative to each quantity's magnitude, a few
hundred ulp of float64 (times the case's ``tol``).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

import rbx

COUNT = 64
EPS = 1e-12  # relative tolerance in float64


def _moved(system, q, qd, s):
    """q ⊕ s q̇ (q + s q̇ on a flat space): the configuration a time s along the motion."""
    return rbx.integrate(system, q, qd, s)


def _quantities(system, p, q, qd, tau, qdd):
    M = rbx.mass_matrix(system, p, q)
    Mdot = jax.jvp(lambda s: rbx.mass_matrix(system, p, _moved(system, q, qd, s)), (0.0,), (1.0,))[
        1
    ]
    C = rbx.coriolis_matrix(system, p, q, qd)
    G = rbx.gravity_vector(system, p, q)
    h = rbx.bias_force(system, p, q, qd)
    id_tau = rbx.inverse_dynamics(system, p, q, qd, qdd)
    # FD(ID(q̈)) and FD(τ): one forward dynamics in the program, mapped over the two torques
    fd_id, acc = jax.vmap(lambda t: rbx.forward_dynamics(system, p, q, qd, t))(
        jnp.stack([id_tau, jnp.broadcast_to(tau, id_tau.shape)])
    )
    E = lambda q_, v_: rbx.total_energy(system, p, q_, v_)
    dE = jax.jvp(lambda s: E(_moved(system, q, qd, s), qd + s * acc), (0.0,), (1.0,))[1]
    Q = rbx.generalized_force(system, p, q, qd)
    power = qd @ (tau + Q)
    return dict(
        M=M, S=Mdot - 2 * C, C=C, G=G, h=h, fd_id=fd_id, acc=acc, dE=dE, power=power,
        id_tau=id_tau, E=E(q, qd), Q=Q,
    )  # fmt: skip


_BATCHES: dict = {}


def _batch(case):
    """All quantities at COUNT random states, one compilation per case (cached by name)."""
    if case.name not in _BATCHES:
        _BATCHES[case.name] = _compute(case)
    return _BATCHES[case.name]


def _compute(case):
    q, qd, tau = case.states(COUNT, seed=1)
    qdd = case.states(COUNT, seed=2)[2]
    f = jax.jit(jax.vmap(functools.partial(_quantities, case.system, case.params)))
    out = jax.tree_util.tree_map(np.asarray, f(q, qd, tau, qdd))
    return (np.asarray(q), np.asarray(qd), np.asarray(tau), np.asarray(qdd)), out


def _scale(*xs):
    return max(1.0, *(float(np.max(np.abs(x))) for x in xs))


def test_mass_matrix_symmetric_positive_definite(case):
    _, out = _batch(case)
    M = out["M"]
    np.testing.assert_allclose(M, np.swapaxes(M, 1, 2), rtol=0, atol=EPS * case.tol * _scale(M))
    eig = np.linalg.eigvalsh(M)
    assert np.all(eig > 0), (case.name, eig.min())


def test_mdot_minus_2c_is_skew_symmetric(case):
    _, out = _batch(case)
    S = out["S"]
    if case.system.n_q > 1:  # coupled systems: C ≠ 0, so the check is not empty
        assert np.any(np.abs(out["C"]) > 1e-3), case.name
    atol = 10 * EPS * case.tol * _scale(S, out["C"])
    np.testing.assert_allclose(S, -np.swapaxes(S, 1, 2), rtol=0, atol=atol)


def test_forward_inverts_inverse_dynamics(case):
    (_, _, _, qdd), out = _batch(case)
    cond = np.linalg.cond(out["M"]).max()
    atol = EPS * case.tol * cond * _scale(qdd)
    np.testing.assert_allclose(out["fd_id"], qdd, rtol=0, atol=atol)


def test_bias_force_is_coriolis_times_velocity_plus_gravity(case):
    (_, qd, _, _), out = _batch(case)
    Cqd = np.einsum("bij,bj->bi", out["C"], qd)
    atol = 10 * EPS * case.tol * _scale(out["h"], Cqd, out["G"])
    np.testing.assert_allclose(out["h"], Cqd + out["G"], rtol=0, atol=atol)


def test_energy_balance(case):
    """dE/dt = q̇ᵀ(τ + Q_nc) along q̈ = FD(q, q̇, τ) (E by jvp along (q̇, q̈))."""
    _, out = _batch(case)
    cond = np.linalg.cond(out["M"]).max()
    atol = 10 * EPS * case.tol * cond * _scale(out["power"], out["dE"])
    np.testing.assert_allclose(out["dE"], out["power"], rtol=0, atol=atol)


def _fd(system):
    return lambda p, q, qd, tau: rbx.forward_dynamics(system, p, q, qd, tau)


def test_vmap_and_jit_equal_eager_loop(case):
    (q, qd, tau, _), out = _batch(case)
    eager = _fd(case.system)
    jitted = jax.jit(eager)
    for i in range(3):
        e = np.asarray(
            eager(case.params, jnp.asarray(q[i]), jnp.asarray(qd[i]), jnp.asarray(tau[i]))
        )
        j = np.asarray(jitted(case.params, q[i], qd[i], tau[i]))
        scale = EPS * case.tol * _scale(e) * np.linalg.cond(out["M"][i])
        np.testing.assert_allclose(j, e, rtol=0, atol=scale)  # jit == eager
        np.testing.assert_allclose(out["acc"][i], e, rtol=0, atol=scale)  # vmap == loop


def _to_float32(tree):
    def cast(x):
        if isinstance(x, (jax.Array, np.ndarray)) and jnp.issubdtype(x.dtype, jnp.floating):
            return jnp.asarray(x, jnp.float32)
        return x

    return jax.tree_util.tree_map(cast, tree)


def test_float32_in_float32_out(case):
    """float32 state and params (Python-float params stay weakly typed) → float32 results,
    close to the float64 batch at the same states."""
    (q, qd, tau, qdd), f64 = _batch(case)
    q, qd, tau, qdd = (jnp.asarray(a[:4], jnp.float32) for a in (q, qd, tau, qdd))
    p32 = _to_float32(case.params)

    @jax.jit
    @functools.partial(jax.vmap, in_axes=(None, 0, 0, 0, 0))
    def everything(p, q, qd, tau, qdd):
        s = case.system
        return {
            "M": rbx.mass_matrix(s, p, q),
            "C": rbx.coriolis_matrix(s, p, q, qd),
            "G": rbx.gravity_vector(s, p, q),
            "h": rbx.bias_force(s, p, q, qd),
            "acc": rbx.forward_dynamics(s, p, q, qd, tau),
            "id_tau": rbx.inverse_dynamics(s, p, q, qd, qdd),
            "E": rbx.total_energy(s, p, q, qd),
            "Q": rbx.generalized_force(s, p, q, qd),
        }

    f32 = everything(p32, q, qd, tau, qdd)
    for name, out in f32.items():
        assert out.dtype == jnp.float32, (case.name, name, out.dtype)
        ref = f64[name][:4]
        assert ref.dtype == np.float64, (case.name, name)
        np.testing.assert_allclose(
            out, ref, rtol=0, atol=2e-4 * case.tol * _scale(ref), err_msg=name
        )
