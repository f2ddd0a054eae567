"""planar_2r kinematics and operational-space dynamics against closed forms in numpy."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from rbx.systems import planar_2r

ARM = planar_2r.Params(l1=0.7, l2=0.55, m2=1.5, mx1=0.5, mx2=0.6, zz1=0.3, zz2=0.35)
RNG = np.random.default_rng(7)
Q = RNG.uniform(-np.pi, np.pi, (20, 2))
Q[:, 1] = np.where(np.abs(np.sin(Q[:, 1])) < 0.2, 1.0, Q[:, 1])  # keep away from det J = 0
QD = RNG.normal(size=(20, 2)) * 2


def J_ref(q, p=ARM):
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    return np.array([[-p.l1 * s1 - p.l2 * s12, -p.l2 * s12], [p.l1 * c1 + p.l2 * c12, p.l2 * c12]])


def Jdot_ref(q, qd, p=ARM):
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s12, c12 = np.sin(q[0] + q[1]), np.cos(q[0] + q[1])
    w1, w12 = qd[0], qd[0] + qd[1]
    return np.array(
        [
            [-p.l1 * c1 * w1 - p.l2 * c12 * w12, -p.l2 * c12 * w12],
            [-p.l1 * s1 * w1 - p.l2 * s12 * w12, -p.l2 * s12 * w12],
        ]
    )


def MCG_ref(q, qd, p=ARM):
    """Closed-form M, Christoffel C and G of the 2R arm (numpy)."""
    c2, s2 = np.cos(q[1]), np.sin(q[1])
    h = p.mx2 * p.l1 * s2
    M = np.array(
        [
            [p.zz1 + p.zz2 + p.m2 * p.l1**2 + 2 * p.mx2 * p.l1 * c2, p.zz2 + p.mx2 * p.l1 * c2],
            [p.zz2 + p.mx2 * p.l1 * c2, p.zz2],
        ]
    )
    C = np.array([[-h * qd[1], -h * (qd[0] + qd[1])], [h * qd[0], 0.0]])
    c1, c12 = np.cos(q[0]), np.cos(q[0] + q[1])
    g = p.gravity
    G = np.array([g * (p.mx1 + p.m2 * p.l1) * c1 + g * p.mx2 * c12, g * p.mx2 * c12])
    return M, C, G


def test_jacobian_dot_matches_closed_form_and_finite_differences():
    jd = jax.jit(jax.vmap(lambda q, v: planar_2r.jacobian_dot(ARM, q, v)))(Q, QD)
    J = jax.jit(jax.vmap(lambda q: planar_2r.jacobian(ARM, q)))(Q)
    eps = 1e-6
    for i in range(Q.shape[0]):
        np.testing.assert_allclose(J[i], J_ref(Q[i]), rtol=0, atol=1e-14)
        np.testing.assert_allclose(jd[i], Jdot_ref(Q[i], QD[i]), rtol=0, atol=1e-13)
        # J̇ = d/dε J(q + ε q̇) at ε = 0, central differences of the closed-form J
        fd = (J_ref(Q[i] + eps * QD[i]) - J_ref(Q[i] - eps * QD[i])) / (2 * eps)
        np.testing.assert_allclose(jd[i], fd, rtol=0, atol=1e-8)


def test_operational_space_dynamics_matches_the_definitions():
    """Λ = J⁻ᵀ M J⁻¹, μ = J⁻ᵀ (C − M J⁻¹ J̇) J⁻¹, p = J⁻ᵀ G with numpy's inverse."""
    osd = jax.jit(jax.vmap(lambda q, v: planar_2r.operational_space_dynamics(ARM, q, v)))(Q, QD)
    assert not np.any(np.asarray(osd.singular))
    for i in range(Q.shape[0]):
        q, qd = Q[i], QD[i]
        M, C, G = MCG_ref(q, qd)
        J = J_ref(q)
        Ji = np.linalg.inv(J)
        Lam = Ji.T @ M @ Ji
        mu = Ji.T @ (C - M @ Ji @ Jdot_ref(q, qd)) @ Ji
        p = Ji.T @ G
        scale = np.linalg.cond(J) ** 2
        np.testing.assert_allclose(
            osd.Lambda[i], Lam, rtol=0, atol=1e-13 * scale * np.abs(Lam).max()
        )
        np.testing.assert_allclose(osd.mu[i], mu, rtol=0, atol=1e-13 * scale * np.abs(mu).max())
        np.testing.assert_allclose(osd.p[i], p, rtol=0, atol=1e-13 * scale * np.abs(p).max())
        np.testing.assert_allclose(osd.det_J[i], np.linalg.det(J), rtol=1e-12)
        # F = Λ ẍ + μ ẋ + p is the joint-space equation seen at the end effector:
        # J⁻ᵀ (M q̈ + C q̇ + G) with ẍ = J q̈ + J̇ q̇, ẋ = J q̇
        qdd = RNG.normal(size=2)
        xdd, xd = J @ qdd + Jdot_ref(q, qd) @ qd, J @ qd
        F = np.asarray(osd.Lambda[i] @ xdd + osd.mu[i] @ xd + osd.p[i])
        np.testing.assert_allclose(F, Ji.T @ (M @ qdd + C @ qd + G), rtol=1e-10, atol=1e-10)


@pytest.mark.parametrize("q2", [0.0, np.pi])
def test_operational_space_dynamics_at_a_singularity(q2):
    """Stretched (q2 = 0) or folded (q2 = π): a clear error when concrete; under jit zeros,
    singular=True and finite gradients."""
    q, qd = jnp.array([0.4, q2]), jnp.array([0.3, -0.2])
    with pytest.raises(planar_2r.SingularConfigurationError, match="det J"):
        planar_2r.operational_space_dynamics(ARM, q, qd)
    f = jax.jit(lambda q: planar_2r.operational_space_dynamics(ARM, q, qd))
    out = f(q)
    assert bool(out.singular)
    for x in (out.Lambda, out.mu, out.p):
        np.testing.assert_array_equal(x, 0.0)

    def total(q):
        o = planar_2r.operational_space_dynamics(ARM, q, qd)
        return jnp.sum(o.Lambda) + jnp.sum(o.mu) + jnp.sum(o.p) + o.det_J

    g = jax.jit(jax.grad(total))(q)
    assert np.all(np.isfinite(np.asarray(g)))
    # J̇ is finite there as well
    assert np.all(np.isfinite(np.asarray(planar_2r.jacobian_dot(ARM, q, qd))))
