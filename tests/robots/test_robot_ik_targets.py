"""Pose IK with several links, position-only and orientation-only targets, and weights.

The targets are link poses T_l(q*) at random q* within the limits (so every one is
reachable), the errors recomputed here from rbx's forward kinematics of the URDF.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _robot_models import SHIPPED, UNSEEN

import rbx.robots as rr
from rbx.kinematics import IKStatus, hat


@pytest.fixture(scope="module")
def two_arms():
    """Two arms on a waist, the second's shoulder a mimic of the first's, a prismatic finger."""
    return rr.load_urdf(UNSEEN["branched_mimic"])


@pytest.fixture(scope="module")
def ur5():
    return rr.load_urdf(SHIPPED["ur5"])


@pytest.fixture(scope="module")
def panda_arm():
    return rr.load_urdf(SHIPPED["panda"].read_text().replace('type="prismatic"', 'type="fixed"'))


def _poses(robot, links, count, seed):
    q = rr.default_starts(robot, count + 1, seed=seed)[1:]
    pose = jax.vmap(lambda q_: jnp.stack([rr.link_pose(robot, robot.params, q_, x) for x in links]))
    return q, pose(q)


def _errors(robot, q, links, T):
    """(‖p − p*‖, angle of Rᵀ R*) per target and link, from rbx's FK."""
    P = jax.vmap(lambda q_: jnp.stack([rr.link_pose(robot, robot.params, q_, x) for x in links]))(q)
    P, T = np.asarray(P), np.asarray(T)
    dp = np.linalg.norm(P[..., :3, 3] - T[..., :3, 3], axis=-1)
    M = np.einsum("...ji,...jk->...ik", P[..., :3, :3], T[..., :3, :3])
    c = np.clip((np.trace(M, axis1=-2, axis2=-1) - 1) / 2, -1, 1)
    skew = np.stack(
        [M[..., 2, 1] - M[..., 1, 2], M[..., 0, 2] - M[..., 2, 0], M[..., 1, 0] - M[..., 0, 1]]
    )
    return dp, np.arctan2(0.5 * np.linalg.norm(skew, axis=0), c)


def test_both_hands_of_a_two_arm_robot_at_once(two_arms):
    links = ("l_finger", "r_lower")
    _, T = _poses(two_arms, links, 24, seed=1)
    res = jax.jit(lambda T_: rr.solve_ik(two_arms, T_, list(links)))(T)
    assert res.position_error.shape == (24, 2)
    assert np.all(np.asarray(res.status) == IKStatus.CONVERGED)
    dp, dr = _errors(two_arms, res.q, links, T)
    assert dp.max() <= 1e-10 and dr.max() <= 1e-10
    np.testing.assert_allclose(res.position_error, dp, atol=1e-12)
    lo, hi = two_arms.limits.lower, two_arms.limits.upper
    assert np.all((np.asarray(res.q) >= lo - 1e-12) & (np.asarray(res.q) <= hi + 1e-12))


def test_position_only_and_orientation_only_targets(panda_arm, ur5):
    """A position asks 3 of the 6 pose rows: the Panda's hand reaches p* with any rotation;
    an orientation asks the other 3: the UR5's tool turns to R* wherever it is."""
    link = "panda_hand_tcp"
    _, T = _poses(panda_arm, [link], 16, seed=2)
    res = rr.solve_ik(panda_arm, T[:, 0], link, kind="position")
    dp, dr = _errors(panda_arm, res.q, [link], T)
    assert np.all(np.asarray(res.status) == IKStatus.CONVERGED)
    assert dp.max() <= 1e-10
    assert np.median(dr) > 1e-3  # the rotation was free, and ended elsewhere

    _, T = _poses(ur5, ["tool0"], 16, seed=3)
    res = rr.solve_ik(ur5, T[:, 0], "tool0", kind="orientation")
    dp, dr = _errors(ur5, res.q, ["tool0"], T)
    assert np.all(np.asarray(res.status) == IKStatus.CONVERGED)
    assert dr.max() <= 1e-10
    assert np.median(dp) > 1e-3


def test_weights_decide_which_of_two_conflicting_targets_is_met(panda_arm):
    """The hand's pose from one q*, the elbow's position from another: no q meets both;
    the heavier-weighted target is met more closely, and neither is called CONVERGED."""
    links = ["panda_hand_tcp", "panda_link4"]
    _, T1 = _poses(panda_arm, links, 1, seed=4)
    _, T2 = _poses(panda_arm, links, 1, seed=5)
    T = jnp.stack([T1[0, 0], T2[0, 1]])
    errs = {}
    for w in ((10.0, 1.0), (1.0, 10.0)):
        res = rr.solve_ik(panda_arm, T, links, kind=["pose", "position"], weights=w, n_starts=8)
        assert int(res.status) != IKStatus.CONVERGED
        errs[w] = np.asarray(res.position_error)
    assert errs[(10.0, 1.0)][0] < errs[(1.0, 10.0)][0]
    assert errs[(1.0, 10.0)][1] < errs[(10.0, 1.0)][1]


def test_derivative_of_a_split_target_is_that_of_the_pose(ur5):
    """One link asked for its position and, as a second entry, its orientation: the same
    equations as its pose, so the same solution and the same implicit derivative, which
    matches finite differences of re-solves."""
    q, T = _poses(ur5, ["tool0"], 1, seed=7)
    T = T[0, 0]
    start = (q[0] + 0.05)[None]
    split = lambda T_: rr.solve_ik(  # noqa: E731
        ur5, jnp.stack([T_, T_]), ["tool0", "tool0"], kind=["position", "orientation"], starts=start
    )
    whole = lambda T_: rr.solve_ik(ur5, T_, "tool0", starts=start)  # noqa: E731
    np.testing.assert_allclose(split(T).q, whole(T).q, atol=1e-9)
    twist = jnp.array([0.1, -0.2, 0.3, 0.02, 0.01, -0.03])
    dT = T @ hat(twist)
    d_split = jax.jvp(lambda T_: split(T_).q, (T,), (dT,))[1]
    eps = 1e-4
    Tp = T @ jax.scipy.linalg.expm(eps * hat(twist))
    Tm = T @ jax.scipy.linalg.expm(-eps * hat(twist))
    fd = (split(Tp).q - split(Tm).q) / (2 * eps)
    np.testing.assert_allclose(d_split, fd, atol=3e-6)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        (dict(link=["tool0", "wrist_1_link"], kind=["pose"]), "kind must be one of"),
        (dict(link="tool0", kind="posture"), "kind must be one of"),
        (dict(link=["tool0", "wrist_1_link"], weights=[1.0, -1.0]), "weights must be 2 positive"),
        (
            dict(link=["tool0", "wrist_1_link"], target=np.eye(4)),
            r"target must have shape \(L, 4, 4\)",
        ),
        (
            dict(link=["tool0", "wrist_1_link"], target=np.tile(np.eye(4), (3, 1, 1))),
            "3 poses for 2 links",
        ),
    ],
)
def test_bad_targets_name_the_argument(ur5, kwargs, match):
    kwargs = {"target": np.tile(np.eye(4), (2, 1, 1)), **kwargs}
    with pytest.raises(ValueError, match=match):
        rr.solve_ik(ur5, **kwargs)


@pytest.mark.slow
def test_posture_moves_a_redundant_arm_toward_q_rest_and_keeps_the_targets(panda_arm):
    """From the same start, the posture run keeps meeting the targets and never ends with a
    higher posture cost than the plain solve (it starts from that solution); at most
    targets it ends stationary, the posture gradient orthogonal to the self-motion
    (W (q_rest − q) ⟂ null(J)); its implicit derivative matches re-solves."""
    link = "panda_hand_tcp"
    _, T = _poses(panda_arm, [link], 16, seed=3)
    T = T[:, 0]
    rest = jnp.asarray(0.5 * (panda_arm.limits.lower + panda_arm.limits.upper))
    # the posture's starts: q_rest, then the default ones
    starts = jnp.concatenate([rest[None], rr.default_starts(panda_arm, 63)])
    plain = jax.jit(lambda T_: rr.solve_ik(panda_arm, T_, link, starts=starts))(T)
    solve = lambda T_: rr.solve_ik(  # noqa: E731
        panda_arm, T_, link, posture=rest, posture_tol=1e-12, posture_iters=400
    )
    res = jax.jit(solve)(T)
    assert np.all(np.asarray(res.status) == IKStatus.CONVERGED)
    dp, dr = _errors(panda_arm, res.q, [link], T[:, None])
    assert dp.max() <= 1e-10 and dr.max() <= 1e-10
    cost = lambda q: np.sum((np.asarray(q) - np.asarray(rest)) ** 2, axis=1)  # noqa: E731
    assert np.all(cost(res.q) <= cost(plain.q) + 1e-12)
    assert np.mean(cost(res.q)) < 0.9 * np.mean(cost(plain.q))
    J = jax.vmap(lambda q_: rr.link_jacobian(panda_arm, panda_arm.params, q_, link, frame="body"))(
        res.q
    )
    null = np.linalg.svd(np.asarray(J))[2][:, -1]  # (B, n): the self-motion direction
    stationary = np.abs(np.einsum("bn,bn->b", null, np.asarray(rest - res.q))) <= 1e-8
    assert stationary.mean() >= 0.5
    # the derivative at a stationary target, against re-solves of the same batch with that
    # target moved (a target's result does not depend on its batch)
    i = int(np.argmax(stationary))
    twist = jnp.array([0.1, -0.2, 0.3, 0.02, 0.01, -0.03])
    dT = jnp.zeros_like(T).at[i].set(T[i] @ hat(twist))
    d = jax.jit(lambda T_, dT_: jax.jvp(lambda x: solve(x).q, (T_,), (dT_,))[1])(T, dT)[i]
    eps = 1e-4
    moved = lambda e: T.at[i].set(T[i] @ jax.scipy.linalg.expm(e * hat(twist)))  # noqa: E731
    fd = (jax.jit(solve)(moved(eps)).q[i] - jax.jit(solve)(moved(-eps)).q[i]) / (2 * eps)
    np.testing.assert_allclose(d, fd, atol=1e-6)
