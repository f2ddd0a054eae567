"""The robots' static topology and array spatial algebra: axioms and brute-force references.

The algebra is checked against the Lie-group functions of ``rbx.kinematics`` (whose
exp, log, adjoint and ad are checked against modern_robotics and scipy) and against
definitions (the cross products as ad and −adᵀ, the spatial inertia's kinetic energy
in any frame); the topology against walking each body's parents one by one.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _robot_models import SHIPPED, UNSEEN

import rbx.robots as rr
from rbx import kinematics as K
from rbx.robots import _spatial as sp
from rbx.robots._topology import host_body_frames

RNG = np.random.default_rng(7)


def _robot(name):
    return rr.load_urdf(SHIPPED[name].read_text() if name in SHIPPED else UNSEEN[name])


@pytest.mark.parametrize("name", ["panda", "solo12", "branched_mimic", "skew_chain"])
def test_topology_against_walking_the_parents(name):
    robot = _robot(name)
    t = robot.topology
    nm = len(robot.bodies) - 1
    for b in range(len(robot.bodies)):
        walk, j = [], b
        while j > 0:
            walk.append(j)
            j = robot.bodies[j].parent
        assert t.path[b] == tuple(walk)
        assert t.parent[b] == robot.bodies[b].parent
        assert sorted(t.children[b]) == [c for c in range(1, nm + 1) if t.parent[c] == b]
        if b:
            assert set(np.flatnonzero(t.ancestor_mask[b - 1]) + 1) == set(walk)
    for link, b in enumerate(robot.link_body):
        assert set(np.flatnonzero(t.link_mask[link]) + 1) == set(t.path[b])
    np.testing.assert_array_equal(t.mimic, robot.mimic_matrix())
    with pytest.raises(ValueError):  # read-only: a table shared by every call
        t.ancestor_mask[0, 0] = 2.0


@pytest.mark.parametrize("name", ["ur5", "branched_mimic", "skew_chain"])
def test_host_frames_and_home_screws_match_the_traced_kinematics(name):
    robot = _robot(name)
    q = RNG.uniform(-2, 2, (3, robot.n_q))
    R, p, _ = host_body_frames(robot.topology, q)
    poses = np.stack([np.asarray(rr.link_poses(robot, robot.params, x)) for x in q])
    lb = np.asarray(robot.link_body)
    off = np.asarray(robot.link_offset)
    np.testing.assert_allclose(R[:, lb] @ off[:, :3, :3], poses[:, :, :3, :3], atol=1e-12)
    # home screws: the columns of the space Jacobian at q = 0 (before the mimic map E)
    J0 = np.asarray(rr.link_jacobians(robot, robot.params, np.zeros(robot.n_q)))
    last = int(np.argmax([len(robot.topology.path[b]) for b in lb]))
    mask = robot.topology.link_mask[last]
    np.testing.assert_allclose(
        J0[last], (mask[:, None] * robot.topology.home_screw).T @ robot.topology.mimic, atol=1e-12
    )
    np.testing.assert_allclose(
        p[:, lb] + np.einsum("klij,lj->kli", R[:, lb], off[:, :3, 3]),
        poses[:, :, :3, 3],
        atol=1e-12,
    )


def _twist():
    return jnp.asarray(RNG.normal(size=6))


def test_cross_products_are_ad_and_its_dual():
    for _ in range(5):
        V, W, F = _twist(), _twist(), _twist()
        np.testing.assert_allclose(sp.motion_cross(V, W), K.ad(V) @ W, atol=1e-14)
        np.testing.assert_allclose(sp.force_cross(V, F), -K.ad(V).T @ F, atol=1e-14)
        # duality: (V ×* F)·W = −F·(V × W)
        lhs = sp.force_cross(V, F) @ W
        np.testing.assert_allclose(lhs, -(F @ sp.motion_cross(V, W)), atol=1e-13)
    np.testing.assert_allclose(sp.skew(np.array([1.0, 2.0, 3.0])), K.hat(jnp.array([1.0, 2, 3])))


def test_world_inertia_gives_the_same_kinetic_energy_in_every_frame():
    """½ Vᵀ 𝕀_world V (twist at the world origin) = ½ V_bᵀ 𝕀_body V_b (V_b in the body frame)."""
    for _ in range(5):
        m = 1.0 + RNG.uniform()
        h = jnp.asarray(RNG.normal(size=3) * 0.1)
        A = RNG.normal(size=(3, 3))
        I = jnp.asarray(A @ A.T + 3 * np.eye(3))
        R = K.exp_so3(jnp.asarray(RNG.normal(size=3)))
        p = jnp.asarray(RNG.normal(size=3))
        V = _twist()
        Iw = sp.world_inertia(m, h, I, R, p)
        Ib = sp.world_inertia(m, h, I, jnp.eye(3), jnp.zeros(3))
        Vb = sp.to_body(R, p, V)
        np.testing.assert_allclose(V @ Iw @ V, Vb @ Ib @ Vb, rtol=1e-12)
        np.testing.assert_allclose(Iw, Iw.T, atol=1e-13)
        # to_body is the adjoint of the inverse pose; wrench_to_world its dual
        T = K.make_transform(R, p)
        np.testing.assert_allclose(Vb, K.adjoint(K.inverse_transform(T)) @ V, atol=1e-13)
        F = _twist()
        np.testing.assert_allclose(sp.wrench_to_world(R, p, F) @ V, F @ Vb, atol=1e-12)


@pytest.mark.parametrize("revolute", [True, False])
def test_child_frame_is_the_joint_motion_and_blends_like_its_branches(revolute):
    Rp = K.exp_so3(jnp.asarray(RNG.normal(size=3)))
    pp = jnp.asarray(RNG.normal(size=3))
    R0 = np.asarray(K.exp_so3(jnp.asarray(RNG.normal(size=3))))
    p0 = RNG.normal(size=3)
    a = RNG.normal(size=3)
    a /= np.linalg.norm(a)
    th = 0.7
    R, p, aw = sp.child_frame(Rp, pp, R0, p0, a, th, revolute)
    T0 = K.make_transform(Rp, pp) @ K.make_transform(jnp.asarray(R0), jnp.asarray(p0))
    S = np.concatenate([a, np.zeros(3)]) if revolute else np.concatenate([np.zeros(3), a])
    T = T0 @ K.exp_se3(jnp.asarray(S * th))
    np.testing.assert_allclose(R, T[:3, :3], atol=1e-14)
    np.testing.assert_allclose(p, T[:3, 3], atol=1e-14)
    Rb, pb, awb = sp.child_frame(Rp, pp, R0, p0, a, th, jnp.asarray(float(revolute)))
    np.testing.assert_allclose(Rb, R, atol=1e-14)
    np.testing.assert_allclose(pb, p, atol=1e-14)
    # the screw: the twist of the child frame per unit joint rate, at the world origin
    Tdot = jax.jacfwd(lambda x: T0 @ K.exp_se3(jnp.asarray(S) * x))(th)
    twist = K.vee(Tdot @ K.inverse_transform(T))
    np.testing.assert_allclose(sp.screw(p, aw, revolute), twist, atol=1e-13)
