"""Pose IK on a Robot: reachable targets converge, honest status, limits, implicit derivative."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _robot_models import SHIPPED, UNSEEN

import rbx.robots as rr
from rbx.kinematics import IKStatus


@pytest.fixture(scope="module")
def ur5():
    return rr.load_urdf(SHIPPED["ur5"])


@pytest.fixture(scope="module")
def panda_arm():
    text = SHIPPED["panda"].read_text().replace('type="prismatic"', 'type="fixed"')
    return rr.load_urdf(text)


def _targets(robot, link, count, seed):
    qs = rr.default_starts(robot, count + 1, seed=seed)[1:]
    return qs, jax.vmap(lambda q: rr.link_pose(robot, robot.params, q, link))(qs)


@pytest.mark.slow
@pytest.mark.parametrize(("name", "link"), [("ur5", "tool0"), ("panda_arm", "panda_hand_tcp")])
def test_reachable_poses_converge_within_limits(name, link, request):
    """Defaults: 99.97–99.98 % of 10⁴ random targets converge (benchmarks/robot_ik.py);
    200 here, so at most one failure."""
    robot = request.getfixturevalue(name)
    _, T = _targets(robot, link, 200, seed=11)
    res = jax.jit(lambda T: rr.solve_ik(robot, T, link))(T)
    ok = np.asarray(res.status) == IKStatus.CONVERGED
    assert ok.sum() >= 199
    assert float(jnp.max(jnp.where(ok, res.position_error, 0))) <= 1e-10
    assert float(jnp.max(jnp.where(ok, res.rotation_error, 0))) <= 1e-10
    assert float(jnp.max(jnp.where(ok, res.error, 0))) <= 1e-9  # the weighted residual
    # the status is honest: the pose of the returned q really is that close
    T_got = jax.vmap(lambda q: rr.link_pose(robot, robot.params, q, link))(res.q)
    dp = np.linalg.norm(np.asarray(T_got[:, :3, 3] - T[:, :3, 3]), axis=1)
    assert np.all(dp[ok] <= 1e-10)
    q = np.asarray(res.q)
    assert np.all(q >= robot.limits.lower - 1e-12) and np.all(q <= robot.limits.upper + 1e-12)


@pytest.mark.slow
@pytest.mark.parametrize(
    ("name", "link"),
    [("skew_chain", "tool"), ("branched_mimic", "l_finger"), ("chain30", "l29")],
)
def test_robots_it_was_not_tuned_on_converge(name, link):
    """Skewed axes with a prismatic joint mid-chain and a continuous joint (5 coordinates),
    a mimic joint and a prismatic finger, a 30-joint chain: 1,000 targets each converged
    (benchmarks/ik_success.py); 48 here, every one, each checked against the forward kinematics."""
    robot = rr.load_urdf(UNSEEN[name])
    qs, T = _targets(robot, link, 48, seed=12)
    res = jax.jit(lambda T: rr.solve_ik(robot, T, link))(T)
    assert np.all(np.asarray(res.status) == IKStatus.CONVERGED)
    T_got = jax.vmap(lambda q: rr.link_pose(robot, robot.params, q, link))(res.q)
    np.testing.assert_allclose(T_got, T, rtol=0, atol=1e-9)
    q = np.asarray(res.q)
    assert np.all(q >= robot.limits.lower - 1e-12) and np.all(q <= robot.limits.upper + 1e-12)


def test_unreachable_target_is_not_reported_converged(ur5):
    T = jnp.eye(4).at[:3, 3].set(jnp.array([2.0, 0.0, 0.5]))  # 2 m away: beyond the UR5's reach
    res = rr.solve_ik(ur5, T, "tool0", n_starts=2, max_iters=60)
    assert int(res.status) != IKStatus.CONVERGED
    assert float(res.position_error) > 0.5


def test_implicit_derivative_matches_resolving(ur5):
    """6-DoF: the solution is locally unique, so dq*/dT* equals finite differences of the solver."""
    qs, T = _targets(ur5, "tool0", 1, seed=3)
    T = T[0]
    q_star = rr.solve_ik(ur5, T, "tool0", starts=qs[0][None] + 0.05).q
    twist = jnp.array([0.1, -0.2, 0.3, 0.02, 0.01, -0.03])
    dT = T @ rr_hat(twist)  # T* moved along a body twist
    d = jax.jvp(lambda T_: rr.solve_ik(ur5, T_, "tool0", starts=q_star[None]).q, (T,), (dT,))[1]
    eps = 1e-4  # the re-solves stop at 1e-10: their noise in the quotient is ~1e-10/eps
    Tp = T @ jax.scipy.linalg.expm(eps * rr_hat(twist))
    Tm = T @ jax.scipy.linalg.expm(-eps * rr_hat(twist))
    fd = (
        rr.solve_ik(ur5, Tp, "tool0", starts=q_star[None]).q
        - rr.solve_ik(ur5, Tm, "tool0", starts=q_star[None]).q
    ) / (2 * eps)
    np.testing.assert_allclose(d, fd, atol=3e-6)


def test_redundant_derivative_moves_the_pose_with_the_target(panda_arm):
    """7-DoF: J_b dq = dξ (the pose follows the target), dq has no null-space component."""
    qs, T = _targets(panda_arm, "panda_hand_tcp", 1, seed=4)
    T = T[0]
    twist = jnp.array([0.0, 0.1, -0.2, 0.03, 0.0, 0.01])
    res = rr.solve_ik(panda_arm, T, "panda_hand_tcp", starts=qs[0][None] + 0.02)
    dq = jax.jvp(
        lambda T_: rr.solve_ik(panda_arm, T_, "panda_hand_tcp", starts=res.q[None]).q,
        (T,),
        (T @ rr_hat(twist),),
    )[1]
    J = rr.link_jacobian(panda_arm, panda_arm.params, res.q, "panda_hand_tcp", frame="body")
    np.testing.assert_allclose(J @ dq, twist, atol=1e-9)
    null = np.linalg.svd(np.asarray(J))[2][-1]
    assert abs(float(null @ dq)) < 1e-9


def test_bad_target_shape_names_the_argument(ur5):
    with pytest.raises(ValueError, match="target must have shape"):
        rr.solve_ik(ur5, jnp.eye(3), "tool0")


def rr_hat(twist):
    from rbx.kinematics import hat

    return hat(twist)


def test_result_does_not_depend_on_the_batch_or_the_slots(ur5):
    """One slot tries each target's starts one after the other; with more slots than
    targets, idle slots try later starts side by side: the same results."""
    _, T = _targets(ur5, "tool0", 12, seed=5)
    T = jnp.concatenate([T, jnp.eye(4)[None].at[:, :3, 3].set(2.0)])  # out of reach: every start
    wide = rr.solve_ik(ur5, T, "tool0", slots=40, n_starts=7)
    narrow = rr.solve_ik(ur5, T, "tool0", slots=1, n_starts=7)
    assert np.any(np.asarray(narrow.start[:12]) > 0)  # some target needed a later start
    assert int(narrow.status[12]) == IKStatus.UNREACHABLE
    for field in ("q", "status", "iterations", "start", "position_error"):
        np.testing.assert_array_equal(getattr(wide, field), getattr(narrow, field))
    alone = [rr.solve_ik(ur5, T[i], "tool0", n_starts=7) for i in (0, 7)]
    for k, i in enumerate((0, 7)):
        # alone, the same iterations compile to scalar code: equal up to rounding
        np.testing.assert_allclose(wide.q[i], alone[k].q, rtol=0, atol=1e-12)
        assert int(wide.iterations[i]) == int(alone[k].iterations)
        assert int(wide.start[i]) == int(alone[k].start)


def test_a_full_turn_joint_wraps_instead_of_stopping_at_its_limit(ur5):
    """Joint 1 of the UR5 spans [−2π, 2π]: the solution 0.05 seen from a start at
    2π − 0.01 is 0.05 + 2π past the limit, reached by wrapping (clipped, the start would
    stall against the limit, 2π − 0.06 rad away)."""
    q_star = jnp.array([0.05, -1.0, 1.2, -0.4, 0.8, 0.3])
    T = rr.link_pose(ur5, ur5.params, q_star, "tool0")
    q0 = q_star.at[0].set(2 * jnp.pi - 0.01) + jnp.array([0, 0.02, -0.02, 0.02, 0.02, 0.02])
    res = rr.solve_ik(ur5, T, "tool0", starts=q0[None])
    assert int(res.status) == IKStatus.CONVERGED
    assert int(res.iterations) < 15
    assert abs(float(res.q[0]) - 0.05) < 1e-9


def test_wrapping_only_where_a_full_turn_fits():
    from rbx.robots._ik import _wrappable

    text = SHIPPED["panda"].read_text()
    assert not _wrappable(rr.load_urdf(text)).any()  # the Panda's ranges are below 2π
    assert _wrappable(rr.load_urdf(SHIPPED["ur5"])).all()


def test_float32_keeps_its_dtype(ur5):
    params = jax.tree_util.tree_map(lambda x: jnp.asarray(x, jnp.float32), ur5.params)
    q = jnp.asarray([0.3, -1.1, 1.4, -0.2, 0.9, 0.4], jnp.float32)
    T = rr.link_pose(ur5, params, q, "tool0")
    res = rr.solve_ik(ur5, T.astype(jnp.float32), "tool0", position_tol=1e-4, rotation_tol=1e-4)
    assert res.q.dtype == jnp.float32 and res.position_error.dtype == jnp.float32
    assert int(res.status) == IKStatus.CONVERGED


@pytest.mark.parametrize(
    ("option", "value"), [("n_starts", -1), ("max_iters", 0), ("slots", 0), ("nearest", 2000)]
)
def test_bad_options_name_the_option(ur5, option, value):
    with pytest.raises(ValueError, match=option):
        rr.solve_ik(ur5, jnp.eye(4), "tool0", **{option: value})


def test_workspace_length_is_a_length_of_the_arm(ur5):
    """Half the RMS spread of the tool's position: a fraction of the UR5's ~0.95 m reach."""
    length = rr.workspace_length(ur5, "tool0")
    assert 0.1 < length < 0.5
    assert rr.workspace_length(ur5, "base_link") == 1.0  # never moves


def test_derivative_of_a_failed_solve_is_nan_not_a_wrong_number(ur5):
    """2 m away the UR5 cannot reach: T(q) = T* does not hold, so its implicit derivative
    (≈ [0.03, 3.7, −5.8, …] here) has nothing to do with how the returned q moves
    (central differences of re-solves: ≈ [−0.27, 0.55, −1.15, …]). It is NaN, in forward and
    reverse mode, while a converged target of the same batch keeps its derivative."""
    _, T_ok = _targets(ur5, "tool0", 1, seed=3)
    far = jnp.eye(4).at[:3, 3].set(jnp.array([2.0, 0.0, 0.5]))
    T = jnp.stack([T_ok[0], far])
    solve = jax.jit(lambda T_: rr.solve_ik(ur5, T_, "tool0", n_starts=2, max_iters=60))
    res = solve(T)
    assert [int(s) for s in res.status] == [IKStatus.CONVERGED, IKStatus.UNREACHABLE]
    dT = jnp.zeros((2, 4, 4)).at[:, 0, 3].set(1.0)  # both targets moved along x
    dq = np.asarray(jax.jit(lambda T_, dT_: jax.jvp(lambda x: solve(x).q, (T_,), (dT_,))[1])(T, dT))
    assert np.all(np.isfinite(dq[0])) and np.all(np.isnan(dq[1]))
    eps = 1e-4
    fd = (solve(T + eps * dT).q[1] - solve(T - eps * dT).q[1]) / (2 * eps)
    assert np.all(np.isfinite(np.asarray(fd)))  # re-solves do move: a number was wrong
    grad = jax.jit(jax.grad(lambda T_: jnp.sum(solve(T_).q)))(T)
    assert np.all(np.isfinite(grad[0])) and np.all(np.isnan(grad[1]))
    # the documented way to leave the failed target out: stop its target's gradient
    ok = (res.status == IKStatus.CONVERGED)[:, None, None]
    kept = jax.jit(
        jax.grad(lambda T_: jnp.sum(solve(jnp.where(ok, T_, jax.lax.stop_gradient(T_))).q))
    )(T)
    np.testing.assert_allclose(kept[0], grad[0], rtol=1e-12)
    assert np.all(kept[1] == 0)


def _sheared(T, amount):
    S = jnp.eye(4).at[0, 1].set(amount)
    return T @ S


def test_a_target_that_is_not_a_rigid_transform_is_refused(ur5):
    """A sheared, scaled or reflected rotation block or a bottom row other than [0, 0, 0, 1]
    cannot be reached by any q (the solve would stop 0.05–0.1 away and once called that
    CONVERGED): eagerly a ValueError naming the batch index and the fault, under jit the
    status INVALID_INPUT (with the valid targets of the batch unaffected)."""
    _, T = _targets(ur5, "tool0", 2, seed=6)
    cases = {
        "not orthonormal": _sheared(T[1], 0.1),
        "not orthonormal.*scaled": T[1].at[:3, :3].multiply(1.05),
        "reflection": T[1].at[:3, 0].multiply(-1.0),
        "bottom row": T[1].at[3, 0].set(0.01),
    }
    solve = jax.jit(lambda T_: rr.solve_ik(ur5, T_, "tool0"))
    rounded = jnp.round(T[0] * 1e9) / 1e9  # within the tolerance (1e-6 in float64): a pose
    for match, bad in cases.items():
        batch = jnp.stack([rounded, bad])
        with pytest.raises(ValueError, match=rf"solve_ik: target\[1\] is not a rigid.*{match}"):
            rr.solve_ik(ur5, batch, "tool0")
        res = solve(batch)
        assert [int(s) for s in res.status] == [IKStatus.CONVERGED, IKStatus.INVALID_INPUT]
    with pytest.raises(ValueError, match=r"solve_ik: target is not a rigid"):
        rr.solve_ik(ur5, _sheared(T[0], 0.1), "tool0")
