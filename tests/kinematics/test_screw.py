"""rbx.screw against modern_robotics, finite differences and the group identities."""

import jax
import jax.numpy as jnp
import modern_robotics as mr
import numpy as np
import pytest
import scipy.linalg
from _kinematics_chains import UR5_HOME, UR5_SCREWS, helical_chain

from rbx import kinematics as screw
from rbx.systems import rrp_leg

RNG = np.random.default_rng(0)
S_HEL, M_HEL, AXES_HEL, POINTS_HEL = helical_chain()
CHAINS = {
    "rrp_leg": (np.asarray(rrp_leg.screws), np.asarray(rrp_leg.M_home)),
    "ur5": (UR5_SCREWS, UR5_HOME),
    "helical": (S_HEL, M_HEL),
}


def _batched(f):
    return jax.jit(jax.vmap(f, in_axes=(None, None, 0)))


FK_S = _batched(screw.fk_space)
FK_B = _batched(screw.fk_body)
J_S = jax.jit(jax.vmap(screw.jacobian_space, in_axes=(None, 0)))
J_B = jax.jit(jax.vmap(screw.jacobian_body, in_axes=(None, 0)))


@pytest.mark.parametrize("name", CHAINS)
def test_fk_and_jacobians_match_modern_robotics(name):
    S, M = CHAINS[name]
    n = S.shape[0]
    Q = RNG.uniform(-np.pi, np.pi, size=(12, n))
    B = np.asarray(screw.body_screws(S, M))
    Bref = (mr.Adjoint(mr.TransInv(M)) @ S.T).T
    np.testing.assert_allclose(B, Bref, atol=1e-14)
    Ts, Tb = np.asarray(FK_S(S, M, Q)), np.asarray(FK_B(B, M, Q))
    Js, Jb = np.asarray(J_S(S, Q)), np.asarray(J_B(B, Q))
    for i, q in enumerate(Q):
        np.testing.assert_allclose(Ts[i], mr.FKinSpace(M, S.T, q), atol=1e-13)
        np.testing.assert_allclose(Tb[i], mr.FKinBody(M, Bref.T, q), atol=1e-13)
        np.testing.assert_allclose(Js[i], mr.JacobianSpace(S.T, q), atol=1e-13)
        np.testing.assert_allclose(Jb[i], mr.JacobianBody(Bref.T, q), atol=1e-13)


def test_rrp_leg_fk_closed_form():
    S, M = CHAINS["rrp_leg"]
    Q = RNG.uniform(-3, 3, size=(20, 3))
    T = np.asarray(FK_S(S, M, Q))
    q1, q2, q3 = Q.T
    p = np.stack([q3 * np.sin(q1) * np.cos(q2), -q3 * np.sin(q2), q3 * np.cos(q1) * np.cos(q2)], 1)
    np.testing.assert_allclose(T[:, :3, 3], p, atol=1e-14)


def _twists():
    out = []
    for theta in [0.0, 1e-12, 1e-7, 1e-3, 0.09, 0.1, 0.11, 0.5, 1.0, 2.0, 3.0, np.pi - 1e-6]:
        a = RNG.normal(size=3)
        out.append(np.concatenate([theta * a / np.linalg.norm(a), RNG.normal(size=3)]))
    out.append(np.concatenate([np.zeros(3), RNG.normal(size=3)]))  # pure translation
    return np.array(out)


def test_exp_log_match_modern_robotics():
    V = _twists()
    T = np.asarray(jax.vmap(screw.exp_se3)(V))
    logs = np.asarray(jax.vmap(screw.log_se3)(T))
    for i, v in enumerate(V):
        ref = scipy.linalg.expm(mr.VecTose3(v))
        np.testing.assert_allclose(T[i], ref, atol=1e-14)
        if np.linalg.norm(v[:3]) > 1e-6 or np.linalg.norm(v[:3]) == 0:  # mr rounds ‖ω‖<1e-6 to 0
            np.testing.assert_allclose(T[i], mr.MatrixExp6(mr.VecTose3(v)), atol=1e-14)
        np.testing.assert_allclose(logs[i], v, atol=1e-9 if i == 11 else 1e-13)
        np.testing.assert_allclose(screw.hat(logs[i]), scipy.linalg.logm(ref).real, atol=1e-8)
        # mr's MatrixLog6 rounds ‖ω‖ < 1e-6 to 0 and loses ~1e-4 within 1e-6 of π (acos)
        if 1e-6 < np.linalg.norm(v[:3]) < np.pi - 1e-4:
            np.testing.assert_allclose(screw.hat(logs[i]), mr.MatrixLog6(ref), atol=1e-9)
        np.testing.assert_allclose(screw.exp_so3(v[:3]), ref[:3, :3], atol=1e-14)


def test_left_jacobian_inverse_against_scipy_and_autodiff():
    """J_l(ξ)⁻¹ δ = d/dε log(exp(ε[δ]) exp([ξ])): central differences of scipy's expm/logm
    (independent of rbx's exp and log, error ~1e-9) and forward-mode autodiff of rbx's log∘exp
    (to rounding), from θ = 0 to θ = π − 1e-6; values and derivatives finite at θ = 0."""
    eps = 1e-6
    for xi in _twists():
        Jl = np.asarray(screw.left_jacobian_inverse_se3(jnp.asarray(xi)))
        X = scipy.linalg.expm(mr.VecTose3(xi))
        if np.linalg.norm(xi[:3]) < np.pi - 1e-3:  # logm's branch is ambiguous at π
            fd = np.stack(
                [
                    mr.se3ToVec(
                        scipy.linalg.logm(scipy.linalg.expm(mr.VecTose3(eps * e)) @ X).real
                        - scipy.linalg.logm(scipy.linalg.expm(mr.VecTose3(-eps * e)) @ X).real
                    )
                    / (2 * eps)
                    for e in np.eye(6)
                ],
                1,
            )
            np.testing.assert_allclose(Jl, fd, atol=2e-8)
        Xj = screw.exp_se3(jnp.asarray(xi))
        ad = jax.jacfwd(lambda d, Xj=Xj: screw.log_se3(screw.exp_se3(d) @ Xj))(jnp.zeros(6))
        np.testing.assert_allclose(Jl, np.asarray(ad), atol=1e-12 * max(1.0, np.abs(Jl).max()))
    g = jax.jacfwd(screw.left_jacobian_inverse_se3)(jnp.asarray([0.0, 0, 0, 1, 2, 3]))
    assert bool(jnp.all(jnp.isfinite(g)))


def test_log_at_pi_is_a_logarithm():
    for axis in [
        np.array([1.0, 0, 0]),
        np.array([0, 1.0, 0]),
        np.array([0, 0, 1.0]),
        RNG.normal(size=3),
    ]:
        axis = axis / np.linalg.norm(axis)
        R = np.asarray(screw.exp_so3(np.pi * axis))
        w = np.asarray(screw.log_so3(R))
        assert np.isclose(np.linalg.norm(w), np.pi, atol=1e-12)
        assert min(np.linalg.norm(w - np.pi * axis), np.linalg.norm(w + np.pi * axis)) < 1e-7
        np.testing.assert_allclose(screw.exp_so3(w), R, atol=1e-14)
    R = np.diag([1.0, -1.0, -1.0])  # exact rotation by π about x
    np.testing.assert_allclose(np.abs(np.asarray(screw.log_so3(R))), [np.pi, 0, 0], atol=1e-15)


def test_hat_vee_adjoint():
    v = RNG.normal(size=6)
    np.testing.assert_allclose(screw.vee(screw.hat(v)), v)
    np.testing.assert_allclose(screw.vee(screw.hat(v[:3])), v[:3])
    np.testing.assert_allclose(screw.hat(v[:3]) @ v[3:], np.cross(v[:3], v[3:]), atol=1e-15)
    T = np.asarray(screw.exp_se3(RNG.normal(size=6)))
    Ad = np.asarray(screw.adjoint(T))
    np.testing.assert_allclose(Ad, mr.Adjoint(T), atol=1e-15)
    np.testing.assert_allclose(screw.hat(Ad @ v), T @ screw.hat(v) @ np.linalg.inv(T), atol=1e-13)
    np.testing.assert_allclose(screw.ad(v), mr.ad(v), atol=1e-15)
    np.testing.assert_allclose(screw.inverse_transform(T), np.linalg.inv(T), atol=1e-14)


def test_screw_axes_from_axis_point_pitch():
    s, q = AXES_HEL[1], POINTS_HEL[1]
    np.testing.assert_allclose(
        screw.screw_axis(3 * s, q, 0.3), mr.ScrewToAxis(q, s, 0.3), atol=1e-15
    )
    np.testing.assert_allclose(screw.revolute_screw(s, q), mr.ScrewToAxis(q, s, 0.0), atol=1e-15)
    np.testing.assert_allclose(screw.prismatic_screw(2 * s), np.r_[0, 0, 0, s], atol=1e-15)
    # a helical motion by θ rotates about the line and advances h θ along it
    h, theta = 0.3, 1.234
    T = np.asarray(screw.exp_se3(theta * np.asarray(screw.helical_screw(s, q, h))))
    np.testing.assert_allclose(T[:3, :3] @ q + T[:3, 3], q + h * theta * s, atol=1e-14)


THETAS = np.array([0.0, 1e-8, 0.3, np.pi - 1e-3, np.pi - 1e-7, np.pi])
AXIS = np.array([0.3, -0.5, 0.8]) / np.linalg.norm([0.3, -0.5, 0.8])


@jax.jit
@jax.vmap
def _log_exp_jacobians(V):
    J3 = jax.jacfwd(lambda w_: screw.log_so3(screw.exp_so3(w_)))(V[:3])
    J6 = jax.jacfwd(lambda v_: screw.log_se3(screw.exp_se3(v_)))(V)
    return J3, J6


def test_log_exp_jacobian_is_identity():
    """d log(exp(ω))/dω = I for ‖ω‖ < π, and its analytic continuation at 0 and at π (finite)."""
    V = np.concatenate([THETAS[:, None] * AXIS, np.tile([0.1, -0.2, 0.3], (len(THETAS), 1))], 1)
    J3, J6 = _log_exp_jacobians(V)
    np.testing.assert_allclose(J3, np.broadcast_to(np.eye(3), J3.shape), atol=1e-9)
    np.testing.assert_allclose(J6, np.broadcast_to(np.eye(6), J6.shape), atol=1e-8)


def _angle2(d, R0):
    """θ² of exp(d) R0 (smooth in d, including at θ = 0 and up to θ = π)."""
    return jnp.sum(screw.log_so3(screw.exp_so3(d) @ R0) ** 2)


@jax.jit
@jax.vmap
def _grads(w0, d):
    R0 = screw.exp_so3(w0)
    T0 = screw.exp_se3(jnp.concatenate([w0, jnp.ones(3)]))
    eps = 1e-6
    E = jnp.eye(3)
    fd = jax.vmap(lambda e: (_angle2(d + eps * e, R0) - _angle2(d - eps * e, R0)) / (2 * eps))(E)
    return (
        jax.grad(_angle2)(d, R0),
        fd,
        jax.grad(lambda R: jnp.sum(screw.log_so3(R) ** 2))(R0),
        jax.grad(lambda T: jnp.sum(screw.log_se3(T)))(T0),
        jax.grad(lambda w: jnp.sum(screw.exp_so3(w)))(w0),
        jax.grad(lambda v: jnp.sum(screw.exp_se3(v)))(jnp.concatenate([w0, jnp.ones(3)])),
    )


def test_gradients_finite_and_match_finite_differences():
    """Exact, finite gradients at the identity, near π and at π (regression: NaN at π)."""
    thetas = np.array([0.0, 1e-9, np.pi - 1e-4, np.pi])
    a = np.array([0.6, 0.0, 0.8])
    d = np.zeros((4, 3))
    d[3] = [1e-3, 2e-3, -1e-3]  # at θ = π, differentiate inside one branch of log
    g, fd, *others = _grads(thetas[:, None] * a, d)
    np.testing.assert_allclose(g, fd, atol=1e-6)
    for o in (g, *others):
        assert np.all(np.isfinite(np.asarray(o)))
    # at the identity the gradient of θ² is exactly 2ω = 0
    np.testing.assert_allclose(g[0], 0.0, atol=1e-15)


def test_exp_derivative_at_identity_is_generator():
    J, J6 = jax.jit(lambda z: (jax.jacfwd(screw.exp_so3)(z[:3]), jax.jacfwd(screw.exp_se3)(z)))(
        jnp.zeros(6)
    )  # ∂R/∂ω_i = [e_i], shape (3, 3, 3); ∂T/∂V_i = [E_i], shape (4, 4, 6)
    for i in range(3):
        np.testing.assert_allclose(J[:, :, i], screw.hat(np.eye(3)[i]), atol=1e-15)
    for i in range(6):
        np.testing.assert_allclose(J6[:, :, i], screw.hat(np.eye(6)[i]), atol=1e-15)


def _central_differences(f, q, eps=1e-6):
    """(f(q + εe_i) − f(q − εe_i))/2ε for all i, stacked on the last axis (one vmapped call)."""
    E = eps * np.eye(q.shape[0])
    Qp, Qm = q + E, q - E
    return np.moveaxis((np.asarray(f(Qp)) - np.asarray(f(Qm))) / (2 * eps), 0, -1)


@pytest.mark.parametrize("name", ["ur5", "helical"])
def test_space_jacobian_against_finite_differences(name):
    S, M = CHAINS[name]
    q = RNG.uniform(-2, 2, size=S.shape[0])
    Js = np.asarray(J_S(S, q[None]))[0]
    T = np.asarray(FK_S(S, M, q[None]))[0]
    dT = _central_differences(lambda Q: FK_S(S, M, Q), q)
    for i in range(S.shape[0]):
        np.testing.assert_allclose(screw.vee(dT[..., i] @ np.linalg.inv(T)), Js[:, i], atol=1e-8)


@jax.jit
def _point_quantities(S, M, q, r):
    G = screw.geometric_jacobian(S, M, q, point=r)
    A = screw.analytic_jacobian(S, M, q, point=r)
    return G, A, screw.jacobian_space(S, q)


_POINT = jax.jit(
    jax.vmap(lambda S, M, q, r: screw.point_position(S, M, q, point=r), (None, None, 0, None))
)


@pytest.mark.parametrize("name", CHAINS)
def test_point_jacobians(name):
    S, M = CHAINS[name]
    n = S.shape[0]
    q = RNG.uniform(-2, 2, size=n)
    r = np.array([0.05, -0.1, 0.2])
    G, A, Js = map(np.asarray, _point_quantities(S, M, q, r))
    np.testing.assert_allclose(G[3:], A, atol=1e-13)
    np.testing.assert_allclose(G[:3], Js[:3], atol=1e-15)
    fd = _central_differences(lambda Q: _POINT(S, M, Q, r), q)
    np.testing.assert_allclose(A, fd, atol=1e-8)
    # angular rows: ω from Ṙ Rᵀ by finite differences
    dR = _central_differences(lambda Q: FK_S(S, M, Q)[:, :3, :3], q)
    R = np.asarray(FK_S(S, M, q[None]))[0, :3, :3]
    for i in range(n):
        np.testing.assert_allclose(screw.vee(dR[..., i] @ R.T), G[:3, i], atol=1e-8)


def test_vmap_matches_single_calls():
    S, M = UR5_SCREWS, UR5_HOME
    Q = RNG.uniform(-3, 3, size=(5, 6))
    Ts = np.asarray(FK_S(S, M, Q))
    for i in range(5):
        np.testing.assert_allclose(Ts[i], screw.fk_space(S, M, Q[i]), atol=1e-15)
    V = _twists()
    L = np.asarray(jax.vmap(screw.log_se3)(jax.vmap(screw.exp_se3)(V)))
    for i in range(len(V)):
        np.testing.assert_allclose(L[i], screw.log_se3(screw.exp_se3(V[i])), atol=1e-15)


@jax.jit
def _float32_outputs(S, M, q, v):
    B = screw.body_screws(S, M)
    return [
        screw.exp_so3(v[:3]),
        screw.log_so3(screw.exp_so3(v[:3])),
        screw.exp_se3(v),
        screw.log_se3(screw.exp_se3(v)),
        screw.fk_space(S, M, q),
        screw.fk_body(B, M, q),
        screw.jacobian_space(S, q),
        screw.jacobian_body(B, q),
        screw.geometric_jacobian(S, M, q),
        screw.analytic_jacobian(S, M, q),
        screw.adjoint(screw.exp_se3(v)),
        jax.grad(lambda w: jnp.sum(screw.log_so3(screw.exp_so3(w))))(v[:3]),
    ]


def test_float32_keeps_dtype():
    S = jnp.asarray(UR5_SCREWS, jnp.float32)
    M = jnp.asarray(UR5_HOME, jnp.float32)
    q = jnp.asarray(RNG.uniform(-2, 2, size=6), jnp.float32)
    v = jnp.asarray(_twists()[9], jnp.float32)
    outs = _float32_outputs(S, M, q, v)
    for o in outs:
        assert o.dtype == jnp.float32
    np.testing.assert_allclose(outs[3], v, atol=1e-5)
    ref = mr.FKinSpace(UR5_HOME, UR5_SCREWS.T, np.asarray(q, float))
    np.testing.assert_allclose(outs[4], ref, atol=1e-5)
