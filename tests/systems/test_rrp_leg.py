"""The RRP leg: FK against modern_robotics and the closed form, analytic IK with all branches."""

import jax
import jax.numpy as jnp
import modern_robotics as mr
import numpy as np

from rbx import kinematics as screw
from rbx.systems import rrp_leg as leg

RNG = np.random.default_rng(4)
IK = jax.jit(jax.vmap(leg.ik_analytic))
FK = jax.jit(jax.vmap(leg.fk))
LIMITS = dict(
    lower=np.array([-np.pi / 2, -np.pi / 2, 0.2]), upper=np.array([np.pi / 2, np.pi / 2, 1.0])
)
IK_LIM = jax.jit(jax.vmap(lambda p: leg.ik_analytic(p, **LIMITS)))


def _wrap(a):
    return np.mod(a + np.pi, 2 * np.pi) - np.pi


def test_fk_matches_screws_and_modern_robotics():
    Q = RNG.uniform(-np.pi, np.pi, size=(10, 3))
    P = np.asarray(FK(Q))
    for q, p in zip(Q, P, strict=True):
        T = mr.FKinSpace(np.eye(4), np.asarray(leg.screws).T, q)
        np.testing.assert_allclose(p, T[:3, 3], atol=1e-14)
        np.testing.assert_allclose(leg.fk_pose(q), T, atol=1e-14)
        np.testing.assert_allclose(
            leg.space_jacobian(q), mr.JacobianSpace(np.asarray(leg.screws).T, q), atol=1e-14
        )
        np.testing.assert_allclose(
            leg.jacobian(q), screw.geometric_jacobian(leg.screws, leg.M_home, q)[3:], atol=1e-14
        )
    np.testing.assert_allclose(np.linalg.norm(P, axis=1), np.abs(Q[:, 2]), atol=1e-14)


def test_all_four_solutions_reproduce_the_target():
    """FK(IK(x)) = x for every branch, in all octants (quadrant-safe: z < 0, x < 0, y < 0)."""
    P = RNG.uniform(-1, 1, size=(500, 3))
    sols, valid = IK(P)
    assert np.all(valid)  # no limits
    recon = np.asarray(jax.vmap(FK)(sols))
    np.testing.assert_allclose(recon, np.broadcast_to(P[:, None], recon.shape), atol=1e-14)
    sols = np.asarray(sols)
    assert np.all(np.isfinite(sols))
    assert np.all(np.abs(sols[..., :2]) <= np.pi + 1e-15)
    # four distinct solutions for a generic target
    np.testing.assert_allclose(sols[:, 0, 2], np.linalg.norm(P, axis=1), atol=1e-15)
    np.testing.assert_allclose(sols[:, 2, 2], -np.linalg.norm(P, axis=1), atol=1e-15)
    assert np.all(np.abs(_wrap(sols[:, 0, 1] - sols[:, 1, 1])) > 1e-6)


def test_generating_configuration_is_recovered():
    Q = RNG.uniform([-np.pi, -np.pi, -1.0], [np.pi, np.pi, 1.0], size=(300, 3))
    sols, _ = IK(np.asarray(FK(Q)))
    d = np.abs(_wrap(np.asarray(sols)[..., :2] - Q[:, None, :2])).max(-1)
    d = np.maximum(d, np.abs(np.asarray(sols)[..., 2] - Q[:, None, 2]))
    assert np.all(d.min(axis=1) < 1e-10)


def test_report_formula_is_not_quadrant_safe():
    """The report's q1 = atan(x/z) gets targets behind the leg (z < 0) wrong; ours does not."""
    q = np.array([2.5, 0.3, 0.8])
    p = np.asarray(leg.fk(q))
    q1_report = np.arctan(p[0] / p[2])
    assert abs(q1_report - q[0]) > 1.0
    sols, _ = leg.ik_analytic(p)
    np.testing.assert_allclose(np.asarray(sols)[0], q, atol=1e-14)


def test_validity_mask_respects_limits():
    Q = np.asarray(leg.sample_joints(jax.random.PRNGKey(0), 400, **LIMITS))
    P = np.asarray(FK(Q))
    sols, valid = map(np.asarray, IK_LIM(P))
    lo, hi = LIMITS["lower"], LIMITS["upper"]
    inside = np.all((sols >= lo - 1e-12) & (sols <= hi + 1e-12), axis=-1)
    np.testing.assert_array_equal(valid, inside)
    assert np.all(valid.sum(1) >= 1)  # the generating q is admissible
    best = np.where(valid, np.abs(sols - Q[:, None]).max(-1), np.inf).min(1)
    assert np.all(best < 1e-10)
    # q3 < 0 branches are never valid with q3 ≥ 0.2
    assert not valid[:, 2:].any()
    # a target outside the shell has no valid solution
    _, v = leg.ik_analytic(np.array([0.0, 0.0, 1.5]), **LIMITS)
    assert not np.asarray(v).any()


def test_wrapping_to_limit_window():
    """With limits [0, 2π] on q1 a solution at q1 = −π/2 is reported as 3π/2 and valid."""
    q = np.array([-np.pi / 2, 0.2, 0.5])
    sols, valid = leg.ik_analytic(leg.fk(q), lower=[0, -np.pi, 0], upper=[2 * np.pi, np.pi, 1])
    i = int(np.argmax(np.asarray(valid)))
    np.testing.assert_allclose(np.asarray(sols)[i], [3 * np.pi / 2, 0.2, 0.5], atol=1e-14)


def test_singular_targets_never_nan():
    P = np.array([[0.0, 0.7, 0.0], [0.0, -0.4, 0.0], [0.0, 0.0, 0.0], [1e-20, 0.5, -1e-20]])
    kinds = np.asarray(jax.vmap(leg.classify_target)(P))
    np.testing.assert_array_equal(
        kinds,
        [
            leg.TargetKind.Q1_FREE,
            leg.TargetKind.Q1_FREE,
            leg.TargetKind.ORIGIN,
            leg.TargetKind.Q1_FREE,
        ],
    )
    sols, valid = map(np.asarray, IK(P))
    assert np.all(np.isfinite(sols)) and np.all(valid)
    recon = np.asarray(jax.vmap(FK)(sols))
    np.testing.assert_allclose(recon, np.broadcast_to(P[:, None], recon.shape), atol=1e-15)
    np.testing.assert_allclose(sols[0, 0], [0.0, -np.pi / 2, 0.7], atol=1e-15)  # q1 set to 0
    assert leg.classify_target(np.array([0.1, 0.2, 0.3])) == leg.TargetKind.REGULAR
    g = jax.jacfwd(lambda p: leg.ik_analytic(p)[0])(jnp.array([0.3, -0.2, 0.5]))
    assert np.all(np.isfinite(np.asarray(g)))


def test_workspace_is_the_shell():
    P = np.asarray(leg.sample_workspace(jax.random.PRNGKey(1), 2000, **LIMITS))
    r = np.linalg.norm(P, axis=1)
    assert r.min() >= 0.2 - 1e-15 and r.max() <= 1.0 + 1e-15
    assert np.all(P[:, 2] >= -1e-15)  # |q1|, |q2| ≤ π/2: the front half shell


def test_vmap_and_float32():
    P = RNG.uniform(-1, 1, size=(3, 3))
    sols, valid = IK(P)
    for i in range(3):
        s, v = leg.ik_analytic(P[i])
        np.testing.assert_allclose(sols[i], s, atol=1e-15)
        np.testing.assert_array_equal(valid[i], v)
    p32 = jnp.asarray(P[0], jnp.float32)
    s32, _ = leg.ik_analytic(p32)
    assert s32.dtype == jnp.float32 and leg.fk(s32[0]).dtype == jnp.float32
    np.testing.assert_allclose(leg.fk(s32[1]), P[0], atol=1e-6)
