"""Batched IK (damped least squares with restarts, optax variant) on the RRP leg and the UR5."""

import jax
import jax.numpy as jnp
import modern_robotics as mr
import numpy as np
import optax
import pytest
import scipy.linalg
from _kinematics_chains import UR5_HOME, UR5_SCREWS

import rbx
from rbx import kinematics as screw
from rbx.systems import rrp_leg as leg

LO = np.array(leg.DEFAULT_LOWER)
HI = np.array(leg.DEFAULT_UPPER)
Q0 = 0.5 * (LO + HI)


def _leg_ik(p, point, max_iters):
    return rbx.kinematics.ik_dls(
        leg.screws, leg.M_home, p, Q0, lower=LO, upper=HI, point=point, max_iters=max_iters
    )


# one compiled solver for all leg tests (the point offset and the cap are traced)
_SOLVE_ONE = jax.jit(_leg_ik)
_SOLVE = jax.jit(jax.vmap(_leg_ik, in_axes=(0, None, None)))
ORIGIN = np.zeros(3)


_PAD = 2048  # every batch is padded to this size so that _SOLVE compiles once


def _solve_leg(P, point=ORIGIN, max_iters=30):
    P = np.asarray(P)
    padded = np.concatenate([P, np.broadcast_to(P[:1], (_PAD - len(P), 3))])
    res = _SOLVE(padded, point, max_iters)
    return jax.tree_util.tree_map(lambda x: x[: len(P)], res)


def test_leg_batch_converges_within_limits():
    Q = np.asarray(leg.sample_joints(jax.random.PRNGKey(0), _PAD))
    P = np.asarray(jax.vmap(leg.fk)(Q))
    res = _solve_leg(P)
    status = np.asarray(res.status)
    assert np.mean(status == rbx.kinematics.IKStatus.CONVERGED) >= 0.999
    q = np.asarray(res.q)
    err = np.linalg.norm(np.asarray(jax.vmap(leg.fk)(q)) - P, axis=1)
    assert np.all(err[status == 0] <= 1e-10)
    np.testing.assert_allclose(np.asarray(res.error)[status == 0], err[status == 0], atol=1e-15)
    np.testing.assert_array_equal(res.position_error, res.error)  # a point: the same distance
    assert np.all(np.isnan(np.asarray(res.rotation_error)))  # no rotation asked
    assert np.all((q >= LO) & (q <= HI))
    assert np.asarray(res.iterations).max() <= 30
    # FK(IK(x)) = x and, within these limits, IK is unique: it matches the analytic solution
    sols, valid = jax.vmap(lambda p: leg.ik_analytic(p, lower=LO, upper=HI))(P[:200])
    best = np.where(np.asarray(valid), np.abs(np.asarray(sols) - q[:200, None]).max(-1), np.inf)
    assert np.all(best.min(1) < 1e-8)


def test_out_of_reach_targets_statuses_and_closest_point():
    """Beyond the reach ball (‖p‖ > q3,max = 1): UNREACHABLE, proven, no restarts. Inside the
    inner sphere (‖p‖ < q3,min = 0.2) the generic bound proves nothing: LOCAL_MINIMUM after all
    restarts. For this leg both stationary points are the radial projections (closest points)."""
    d = np.array([[0.3, -0.4, 0.8], [0.1, 0.2, 0.9], [-0.5, 0.1, 0.5]])
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    P = np.concatenate([1.5 * d, 0.1 * d])
    res = _solve_leg(P)
    S = rbx.kinematics.IKStatus
    np.testing.assert_array_equal(
        np.asarray(res.status), [S.UNREACHABLE] * 3 + [S.LOCAL_MINIMUM] * 3
    )
    closest = np.concatenate([1.0 * d, 0.2 * d])
    np.testing.assert_allclose(np.asarray(jax.vmap(leg.fk)(res.q)), closest, atol=1e-7)
    np.testing.assert_allclose(np.asarray(res.error), [0.5] * 3 + [0.1] * 3, atol=1e-7)
    it = np.asarray(res.iterations)
    assert it[:3].max() < 30  # proven out of reach: one start only
    assert it[3:].min() > 30  # not proven: the restarts ran


def test_reach_ball_of_the_leg_is_its_outer_sphere():
    c, rho = rbx.kinematics.reach_ball(leg.screws, leg.M_home, lower=LO, upper=HI)
    np.testing.assert_allclose(c, 0.0, atol=1e-15)
    np.testing.assert_allclose(rho, 1.0, rtol=1e-15)
    # the bound holds for every sampled configuration, with and without a tool offset
    r = np.array([0.0, 0.05, 0.1])
    c, rho = rbx.kinematics.reach_ball(leg.screws, leg.M_home, lower=LO, upper=HI, point=r)
    np.testing.assert_allclose(rho, 1.0 + np.linalg.norm(r), rtol=1e-15)
    Q = np.asarray(leg.sample_joints(jax.random.PRNGKey(9), 500))
    P = jax.vmap(lambda q: screw.point_position(leg.screws, leg.M_home, q, point=r))(Q)
    assert np.linalg.norm(np.asarray(P) - np.asarray(c), axis=1).max() <= float(rho)
    # UR5 (revolute only): the ball contains random configurations; no limits needed
    c, rho = rbx.kinematics.reach_ball(UR5_SCREWS, UR5_HOME)
    Q = np.random.default_rng(0).uniform(-np.pi, np.pi, (500, 6))
    P = jax.vmap(lambda q: screw.point_position(UR5_SCREWS, UR5_HOME, q))(Q)
    assert np.linalg.norm(np.asarray(P) - np.asarray(c), axis=1).max() <= float(rho)
    # an unlimited prismatic joint reaches everywhere
    assert np.isinf(rbx.kinematics.reach_ball(leg.screws, leg.M_home)[1])


def test_iteration_cap_is_reported():
    p = np.asarray(leg.fk(np.array([1.2, -1.0, 0.9])))
    res = _SOLVE_ONE(p, ORIGIN, 2)
    # the cap is per start: the first start and its 4 restarts use 2 evaluations each
    assert int(res.status) == rbx.kinematics.IKStatus.MAX_ITERS and int(res.iterations) == 10


def test_batch_helper_and_vmap_match_single_solves():
    P = np.asarray(leg.sample_workspace(jax.random.PRNGKey(2), 40))
    a = _solve_leg(P)
    b = jax.jit(
        lambda P_: rbx.kinematics.ik_dls_batch(
            leg.screws, leg.M_home, P_, Q0, lower=LO, upper=HI, batch_size=16
        )
    )(P)
    np.testing.assert_allclose(a.q, b.q, atol=1e-14)
    np.testing.assert_array_equal(a.status, b.status)
    for i in (0, 7):
        one = _SOLVE_ONE(P[i], ORIGIN, 30)
        np.testing.assert_allclose(one.q, a.q[i], atol=1e-14)
        assert int(one.iterations) == int(a.iterations[i])


def test_tool_point_offset_reachable_targets_all_converge():
    """With a tool offset, one start from the middle of the limits stops at a local minimum or
    a limit corner for 26 of 4096 reachable targets (0.63 %, errors 0.5 mm – 5 cm); with the
    default 4 restarts all 4096 converge (measured). Here: 2048 targets, ≥ 99.8 % asserted."""
    r = np.array([0.0, 0.05, 0.1])
    Q = np.asarray(leg.sample_joints(jax.random.PRNGKey(7), _PAD))
    P = np.asarray(jax.vmap(lambda q: screw.point_position(leg.screws, leg.M_home, q, point=r))(Q))
    res = _solve_leg(P, r)
    status = np.asarray(res.status)
    ok = status == rbx.kinematics.IKStatus.CONVERGED
    assert ok.mean() >= 0.998, np.bincount(status)
    # what is not converged is never claimed unreachable (these targets are reachable)
    assert not np.any(status == rbx.kinematics.IKStatus.UNREACHABLE)
    got = jax.vmap(lambda q: screw.point_position(leg.screws, leg.M_home, q, point=r))(res.q)
    np.testing.assert_allclose(np.asarray(got)[ok], P[ok], atol=1e-10)


# one compiled UR5 pose solver (a batch of targets and guesses) for the pose tests
_UR5_POSE = jax.jit(
    jax.vmap(lambda t, q0: screw.ik_dls(UR5_SCREWS, UR5_HOME, t, q0, max_iters=50, restarts=0))
)


def test_ur5_pose_ik_against_ikinspace():
    rng = np.random.default_rng(5)
    Qt = rng.uniform(-2, 2, size=(8, 6))
    Q0s = Qt + rng.normal(scale=0.2, size=Qt.shape)
    T = np.stack([mr.FKinSpace(UR5_HOME, UR5_SCREWS.T, q) for q in Qt])
    res = _UR5_POSE(T, Q0s)
    assert np.all(np.asarray(res.status) == rbx.kinematics.IKStatus.CONVERGED)
    T_got = np.asarray(jax.vmap(lambda q: screw.fk_space(UR5_SCREWS, UR5_HOME, q))(res.q))
    np.testing.assert_allclose(T_got, T, atol=1e-9)
    # the pose errors of the one IK result type, against scipy's matrix logarithm
    dp = np.linalg.norm(T_got[:, :3, 3] - T[:, :3, 3], axis=1)
    dr = [
        np.linalg.norm(scipy.linalg.logm(a[:3, :3].T @ b[:3, :3])) / np.sqrt(2)
        for a, b in zip(T_got, T, strict=True)
    ]
    np.testing.assert_allclose(res.position_error, dp, rtol=0, atol=1e-15)
    np.testing.assert_allclose(res.rotation_error, dr, rtol=0, atol=1e-13)
    assert np.all(np.asarray(res.start) == 0)  # no restarts: the first start
    n_mr = 0
    for i in range(len(Qt)):
        q_mr, ok = mr.IKinSpace(UR5_SCREWS.T, UR5_HOME, T[i], Q0s[i], 1e-10, 1e-10)
        n_mr += ok
        if ok:  # both are solutions of the same pose
            np.testing.assert_allclose(mr.FKinSpace(UR5_HOME, UR5_SCREWS.T, q_mr), T[i], atol=1e-8)
    assert n_mr >= 1


@pytest.mark.slow
def test_pose_ik_out_of_reach_stops_at_a_true_stationary_point():
    """A 5-joint chain (the UR5 without its last joint) cannot reach a general 6-D pose: the
    minimum of f(q) = ½‖log(T(q)⁻¹T*)‖² is not 0. The returned q must be a stationary point of f
    (central finite differences of f, independent of the solver's Jacobian). With Jᵀr, J the
    body Jacobian, as the 'gradient' the solver stopped at ‖∇f‖ up to 2e-2."""
    S5 = UR5_SCREWS[:5]
    rng = np.random.default_rng(3)
    Qt = rng.uniform(-2, 2, size=(8, 6))
    T = np.stack([mr.FKinSpace(UR5_HOME, UR5_SCREWS.T, q) for q in Qt])
    Q0 = Qt[:, :5] + rng.normal(scale=0.1, size=(8, 5))
    solve = jax.vmap(lambda t, q: screw.ik_dls(S5, UR5_HOME, t, q, max_iters=100, restarts=0))
    res = jax.jit(solve)(T, Q0)
    np.testing.assert_array_equal(np.asarray(res.status), rbx.kinematics.IKStatus.LOCAL_MINIMUM)

    def f(q, Tt):
        Tq = mr.FKinSpace(UR5_HOME, S5.T, q)
        r = mr.se3ToVec(scipy.linalg.logm(mr.TransInv(Tq) @ Tt).real)
        return 0.5 * r @ r

    h = 1e-5
    for q, Tt, e in zip(np.asarray(res.q), T, np.asarray(res.error), strict=True):
        g = np.array([(f(q + h * u, Tt) - f(q - h * u, Tt)) / (2 * h) for u in np.eye(5)])
        assert np.abs(g).max() <= 1e-6, g
        np.testing.assert_allclose(0.5 * e**2, f(q, Tt), rtol=1e-8)
        assert e > 1e-3  # really out of reach


def test_nan_targets_integer_inputs_and_empty_batches():
    ik = rbx.kinematics
    with pytest.raises(ValueError, match="target must be finite"):
        ik.ik_dls(leg.screws, leg.M_home, np.array([np.nan, 0.0, 0.5]), Q0, lower=LO, upper=HI)
    with pytest.raises(ValueError, match="q0 must be finite"):
        ik.ik_dls(leg.screws, leg.M_home, np.array([0.1, 0.0, 0.5]), Q0 * np.nan)
    with pytest.raises(ValueError, match="targets must be finite"):
        ik.ik_dls_batch(leg.screws, leg.M_home, np.full((2, 3), np.inf), Q0)
    # under jit: a flag, never a NaN passed off as a solution
    bad = _SOLVE_ONE(np.array([np.nan, 0.0, 0.5]), ORIGIN, 30)
    assert int(bad.status) == ik.IKStatus.INVALID_INPUT
    assert np.all(np.isfinite(np.asarray(bad.q)))
    # integer arrays are converted to floats
    res = ik.ik_dls(
        np.asarray(leg.screws, int), np.eye(4, dtype=int), np.array([0, 0, 1]), [0, 0, 1]
    )
    assert res.q.dtype == jnp.result_type(float) and int(res.status) == ik.IKStatus.CONVERGED
    np.testing.assert_allclose(leg.fk(res.q), [0, 0, 1], atol=1e-10)
    # B = 0
    empty = ik.ik_dls_batch(leg.screws, leg.M_home, np.zeros((0, 3)), Q0)
    assert empty.q.shape == (0, 3) and empty.status.shape == (0,)
    with pytest.raises(ValueError, match="targets must be"):
        ik.ik_dls_batch(leg.screws, leg.M_home, np.zeros((2, 2)), Q0)


def test_optax_variant_with_posture_term():
    q_true = np.array([0.3, -0.8, 1.0, 0.2, -0.5, 0.4])
    p = np.asarray(screw.point_position(UR5_SCREWS, UR5_HOME, q_true))
    q_rest = np.zeros(6)

    @jax.jit
    def solve(w):
        cost = rbx.kinematics.position_posture_cost(
            UR5_SCREWS, UR5_HOME, p, q_rest=q_rest, posture_weight=w
        )
        lo, hi = -np.full(6, 2.0), np.full(6, 2.0)
        return rbx.kinematics.ik_optax(
            cost, q_rest, optax.adam(2e-2), steps=1500, lower=lo, upper=hi
        )

    q_small, hist = solve(1e-6)
    assert np.asarray(hist)[-1] < 1e-2 * np.asarray(hist)[0]
    err = np.linalg.norm(np.asarray(screw.point_position(UR5_SCREWS, UR5_HOME, q_small)) - p)
    assert err < 2e-3
    q_big, _ = solve(1e-1)
    # a heavier posture term keeps the solution closer to q_rest (at a larger position error)
    assert np.linalg.norm(q_big) < np.linalg.norm(q_small)
    assert np.all(np.abs(np.asarray(q_small)) <= 2.0)


def test_float32():
    P = jnp.asarray(leg.sample_workspace(jax.random.PRNGKey(3), 20), jnp.float32)
    res = jax.vmap(
        lambda p: rbx.kinematics.ik_dls(
            leg.screws, leg.M_home, p, jnp.asarray(Q0, jnp.float32), lower=LO, upper=HI
        )
    )(P)
    assert res.q.dtype == jnp.float32 and res.error.dtype == jnp.float32
    assert np.mean(np.asarray(res.status) == 0) >= 0.95
    assert np.asarray(res.error).max() < 1e-4


# the leg's Jacobian dq*/dp* by forward mode, one compilation for every test case
_JACOBIAN = jax.jit(jax.jacfwd(lambda p, mi: _SOLVE_ONE(p, ORIGIN, mi).q))


def _central_differences(p, max_iters, eps=1e-4):
    """Re-solves stop at a relative gradient of 1.5e-7: their noise in the quotient is
    ~1e-10 / eps at a solution, up to ~5e-9 / eps at the leg's stationary points (4.7e-5
    measured at eps = 1e-4 with q3 at its limit, under another XLA code generator)."""
    cols = [
        (
            _SOLVE_ONE(p + eps * u, ORIGIN, max_iters).q
            - _SOLVE_ONE(p - eps * u, ORIGIN, max_iters).q
        )
        / (2 * eps)
        for u in np.eye(3)
    ]
    return np.stack(cols, axis=1)


def test_derivative_is_the_implicit_one_where_defined_and_nan_where_not():
    """On the leg: a reachable target (CONVERGED), one beyond the reach (UNREACHABLE, the
    stationary point with q3 at its upper limit) and one inside the inner sphere
    (LOCAL_MINIMUM) have dq*/dp* equal to central differences of re-solves (forward and
    reverse mode). A solve cut off after 2 iterations (MAX_ITERS) has no solution to
    differentiate: its derivative is NaN, not the derivative of the last iterate."""
    S = rbx.kinematics.IKStatus
    d = np.array([0.3, -0.4, 0.8]) / np.linalg.norm([0.3, -0.4, 0.8])
    for p, status in [(0.8 * d, S.CONVERGED), (1.5 * d, S.UNREACHABLE), (0.1 * d, S.LOCAL_MINIMUM)]:
        assert int(_SOLVE_ONE(p, ORIGIN, 30).status) == status
        J = np.asarray(_JACOBIAN(p, 30))
        np.testing.assert_allclose(J, _central_differences(p, 30), atol=1e-4, rtol=1e-5)
        grad = jax.grad(lambda p_: jnp.sum(_SOLVE_ONE(p_, ORIGIN, 30).q))(p)
        np.testing.assert_allclose(grad, J.sum(0), atol=1e-12, rtol=1e-10)
    p = np.asarray(leg.fk(np.array([1.2, -1.0, 0.9])))
    assert int(_SOLVE_ONE(p, ORIGIN, 2).status) == S.MAX_ITERS
    assert np.all(np.isnan(np.asarray(_JACOBIAN(p, 2))))
    assert np.all(np.isfinite(_central_differences(p, 2)))  # the iterate does move


@pytest.mark.slow
def test_pose_derivative_at_a_stationary_point_matches_re_solves():
    """The 5-joint UR5 cannot reach a general pose: the derivative of the least-squares
    stationary point (exact Hessian of ½‖r‖²) against central differences of re-solves
    started at q* and stopped at a tight stationary tolerance."""
    S5 = UR5_SCREWS[:5]
    rng = np.random.default_rng(3)
    q_true = rng.uniform(-2, 2, size=6)
    T = mr.FKinSpace(UR5_HOME, UR5_SCREWS.T, q_true)
    solve = jax.jit(
        lambda t, q: screw.ik_dls(
            S5, UR5_HOME, t, q, max_iters=200, restarts=0, stationary_tol=1e-12
        )
    )
    res = solve(T, q_true[:5] + rng.normal(scale=0.1, size=5))
    assert int(res.status) == rbx.kinematics.IKStatus.LOCAL_MINIMUM and float(res.error) > 0.1
    twist = np.array([0.1, -0.2, 0.3, 0.02, 0.01, -0.03])
    dq = jax.jvp(lambda t: solve(t, res.q).q, (jnp.asarray(T),), (T @ screw.hat(twist),))[1]
    eps = 1e-4
    step = lambda s: T @ scipy.linalg.expm(s * np.asarray(screw.hat(twist)))  # noqa: E731
    fd = (solve(step(eps), res.q).q - solve(step(-eps), res.q).q) / (2 * eps)
    np.testing.assert_allclose(dq, fd, atol=1e-7)


def test_pose_target_that_is_not_a_rigid_transform_is_refused():
    """A sheared or reflected rotation block, or a bottom row other than [0, 0, 0, 1]:
    ValueError naming what is wrong (and the batch index) when concrete, INVALID_INPUT
    under jit, while a pose rounded to 1e-9 is still accepted."""
    T = mr.FKinSpace(UR5_HOME, UR5_SCREWS.T, np.array([0.3, -0.8, 1.0, 0.2, -0.5, 0.4]))
    q0 = np.array([0.3, -0.8, 1.0, 0.2, -0.5, 0.4]) + 0.05
    sheared = T @ np.array([[1, 0.1, 0, 0], [0, 1, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1.0]])
    reflected = T.copy()
    reflected[:3, 0] *= -1
    bottom = T.copy()
    bottom[3, 2] = 0.01
    cases = {"not orthonormal": sheared, "reflection": reflected, "bottom row": bottom}
    for match, bad in cases.items():
        with pytest.raises(ValueError, match=f"ik_dls: target is not a rigid.*{match}"):
            screw.ik_dls(UR5_SCREWS, UR5_HOME, bad, q0)
        with pytest.raises(ValueError, match=rf"ik_dls_batch: targets\[1\] is not.*{match}"):
            screw.ik_dls_batch(UR5_SCREWS, UR5_HOME, np.stack([T, bad]), q0)
        batch = np.stack([np.round(T, 9), bad] * 4)  # 8 targets, as _UR5_POSE was compiled
        res = _UR5_POSE(batch, np.tile(q0, (8, 1)))
        S = rbx.kinematics.IKStatus
        assert [int(s) for s in res.status] == [S.CONVERGED, S.INVALID_INPUT] * 4
        assert np.all(np.isnan(np.asarray(res.error[1::2])))
