"""Pose IK for any :class:`Robot`: batched, multi-start, joint limits, implicit derivative.

For a target pose T* of a link, each start runs Levenberg–Marquardt on the
body-frame pose error

    r(q) = log(T(q)⁻¹ T*) ∈ ℝ⁶  (rows (ω, v)),   step  Δq = (J_bᵀ J_b + λ 𝟙)⁻¹ J_bᵀ r

(J_b the link's body Jacobian; a step is accepted only if ‖r‖ decreases, λ
shrinks after a success and grows after a failure), with q projected onto the
joint limits after every step. Joints at a limit that the step would push
outward are held for that step (their columns of J_b dropped, an active set),
so clipping them does not spoil the step of the others. The damping λ makes every step the
regularised least-squares one, so redundant arms (n > 6) need no special case.
Convergence is judged on the pose itself: ‖p(q) − p*‖ ≤ ``position_tol`` [m]
and the rotation angle of R(q)ᵀR* ≤ ``rotation_tol`` [rad].

Of several starts per target the converged one with the smallest error is
returned; ``status`` says honestly how it ended (``IKStatus``): a start that
stalls above tolerance is a LOCAL_MINIMUM (the target may still be reachable);
UNREACHABLE is reported only when the target position lies outside a ball that
contains the link's position for every configuration within the limits
(:func:`rbx.kinematics.reach_ball` of the link's chain), so it is proven out of
reach; a target or start that is not finite is INVALID_INPUT. The solution's
derivative with respect to the target is defined by the implicit-function
theorem at T(q*) = T*: J_b(q*) dq = vee(T*⁻¹ dT*), solved in the least-squares,
minimum-norm sense over the joints that are not at a limit.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..kinematics._ik import IKStatus, reach_ball
from ..kinematics._lie import inverse_transform, log_se3, log_so3
from ._kinematics import (
    _jacobian_tuples,
    _link_pose_tuples,
    _pose_matrix,
    _stack_jacobian,
    body_frames,
    screw_axes,
)
from ._model import PRISMATIC, Robot


class RobotIKResult(NamedTuple):
    """Outcome of :func:`solve_ik` for one target (batch with ``jax.vmap`` or pass many targets).

    Attributes:
        q: joint coordinates, shape ``(n,)``.
        status: :class:`rbx.kinematics.IKStatus` (int32): CONVERGED, MAX_ITERS,
            LOCAL_MINIMUM (stalled at a stationary point above tolerance),
            UNREACHABLE (outside the link's reach ball, proven out of reach) or
            INVALID_INPUT (a non-finite target or start).
        position_error: ‖p(q) − p*‖ [m].
        rotation_error: rotation angle of R(q)ᵀ R* [rad].
        iterations: iterations used by the returned start.
        start: index of the start that was returned.
    """

    q: jax.Array
    status: jax.Array
    position_error: jax.Array
    rotation_error: jax.Array
    iterations: jax.Array
    start: jax.Array


def _pose_and_jacobian(robot, q, link):
    R, p, axis = body_frames(robot, q)
    S = screw_axes(robot, p, axis)
    T = _pose_matrix(*_link_pose_tuples(robot, R, p, link), q.dtype)
    J = _stack_jacobian(_jacobian_tuples(robot, R, p, S, link, "body"), q.dtype)
    return T, J


def _errors(T, target):
    dp = jnp.linalg.norm(T[:3, 3] - target[:3, 3])
    dr = jnp.linalg.norm(log_so3(T[:3, :3].T @ target[:3, :3]))
    return dp, dr


def _solve_one(robot, link, target, q0, lo, hi, max_iters, position_tol, rotation_tol):
    n = robot.n_q
    eye = jnp.eye(n, dtype=q0.dtype)

    def residual(q):
        T, J = _pose_and_jacobian(robot, q, link)
        return log_se3(inverse_transform(T) @ target), J, T

    def done_flags(T):
        dp, dr = _errors(T, target)
        return (dp <= position_tol) & (dr <= rotation_tol)

    r0, J0, T0 = residual(q0)

    def cond(c):
        q, r, J, T, lam, it, conv, stall = c
        return (it < max_iters) & ~conv & ~stall

    def body(c):
        q, r, J, T, lam, it, conv, stall = c
        dq = jnp.linalg.solve(J.T @ J + lam * eye, J.T @ r)
        # joints at a limit that the step pushes outward are held (active set), so
        # the step of the others is not spoilt by clipping
        held = ((q <= lo) & (dq < 0)) | ((q >= hi) & (dq > 0))
        Jf = J * ~held[None, :]
        dq = jnp.linalg.solve(Jf.T @ Jf + lam * eye, Jf.T @ r)
        q_new = jnp.clip(q + dq, lo, hi)
        r_new, J_new, T_new = residual(q_new)
        better = r_new @ r_new < r @ r
        q, r, J, T = jax.tree_util.tree_map(
            lambda a, b: jnp.where(better, a, b), (q_new, r_new, J_new, T_new), (q, r, J, T)
        )
        lam = jnp.where(better, jnp.maximum(lam / 3.0, 1e-12), lam * 4.0)
        stall = (lam > 1e8) | (jnp.max(jnp.abs(q_new - c[0])) < 1e-15) & ~better
        return q, r, J, T, lam, it + 1, done_flags(T), stall

    init = (q0, r0, J0, T0, jnp.asarray(1e-3, q0.dtype), jnp.int32(0), done_flags(T0), False)
    q, r, J, T, lam, it, conv, stall = jax.lax.while_loop(cond, body, init)
    dp, dr = _errors(T, target)
    status = jnp.where(
        conv, IKStatus.CONVERGED, jnp.where(stall, IKStatus.LOCAL_MINIMUM, IKStatus.MAX_ITERS)
    )
    return q, status.astype(jnp.int32), dp, dr, it


@functools.lru_cache(maxsize=64)
def link_reach_ball(robot: Robot, link: int):
    """(centre ``(3,)`` [m], radius [m]) of a ball holding the link's origin for every q in limits.

    The chain from the base to the link as a product of exponentials at q = 0,
    p(q) = Π_b exp([S_b] δ_b) M p₀ with δ_b = multiplier_b · q_k (each body's
    motion from its pose at q = 0, δ_b ∈ multiplier_b · [lower_k, upper_k]),
    bounded by :func:`rbx.kinematics.reach_ball` (infinite with an unlimited
    prismatic joint on the chain). Computed on the host (also while tracing), cached.
    """
    return _reach_ball(robot, link)


def _reach_ball(robot: Robot, link: int):
    R, p, screws = [np.eye(3)], [np.zeros(3)], [None]
    for body in robot.bodies[1:]:  # body poses and world screw axes at q = 0 (NumPy)
        Ro = R[body.parent] @ body.origin[:3, :3]
        po = p[body.parent] + R[body.parent] @ body.origin[:3, 3]
        a = np.asarray(body.axis, float)
        aw = Ro @ a
        if body.kind == PRISMATIC:
            R.append(Ro)
            p.append(po + body.offset * aw)
            screws.append(np.concatenate([np.zeros(3), aw]))
        else:
            K = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
            c, sn = np.cos(body.offset), np.sin(body.offset)
            R.append(Ro @ (c * np.eye(3) + sn * K + (1 - c) * np.outer(a, a)))
            p.append(po)
            screws.append(np.concatenate([aw, np.cross(po, aw)]))
    path, b = [], robot.link_body[link]
    while b > 0:
        path.append(b)
        b = robot.bodies[b].parent
    path.reverse()
    b, off = robot.link_body[link], np.asarray(robot.link_offset[link])
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R[b] @ off[:3, :3], p[b] + R[b] @ off[:3, 3]
    if not path:  # a link welded to the base never moves
        return M[:3, 3], 0.0
    k = np.asarray([robot.bodies[b].coordinate for b in path])
    mult = np.asarray([robot.bodies[b].multiplier for b in path])
    with np.errstate(invalid="ignore"):  # 0 · inf of a zero multiplier
        ends = np.nan_to_num(
            mult[:, None] * np.stack([robot.limits.lower[k], robot.limits.upper[k]], 1)
        )
    with jax.ensure_compile_time_eval():
        centre, radius = reach_ball(
            jnp.asarray(np.stack([screws[b] for b in path]), jnp.float64),
            jnp.asarray(M, jnp.float64),
            lower=jnp.asarray(ends.min(1), jnp.float64),
            upper=jnp.asarray(ends.max(1), jnp.float64),
        )
    return np.asarray(centre, float), float(radius)


def default_starts(robot: Robot, count: int, *, seed: int = 0, dtype=jnp.float64) -> jax.Array:
    """``count`` start configurations: the middle of the limits, then uniform within them.

    Unbounded coordinates are drawn in [−π, π]. Shape ``(count, n)``.
    """
    lo = np.where(np.isfinite(robot.limits.lower), robot.limits.lower, -np.pi)
    hi = np.where(np.isfinite(robot.limits.upper), robot.limits.upper, np.pi)
    rng = np.random.default_rng(seed)
    starts = rng.uniform(lo, hi, (count, robot.n_q))
    starts[0] = 0.5 * (lo + hi)
    return jnp.asarray(starts, dtype)


def _solve_multi(robot, link, target, starts, max_iters, position_tol, rotation_tol):
    lo = jnp.asarray(robot.limits.lower, target.dtype)
    hi = jnp.asarray(robot.limits.upper, target.dtype)
    solve = lambda q0: _solve_one(
        robot, link, target, q0, lo, hi, max_iters, position_tol, rotation_tol
    )
    q, status, dp, dr, it = jax.vmap(solve)(starts)
    score = jnp.where(status == IKStatus.CONVERGED, 0.0, 1.0) * 1e6 + dp + dr
    best = jnp.argmin(jnp.where(jnp.isnan(score), jnp.inf, score))
    centre, radius = link_reach_ball(robot, link)
    gap = jnp.linalg.norm(target[:3, 3] - jnp.asarray(centre, target.dtype))
    out_of_reach = gap > radius + position_tol
    finite = jnp.all(jnp.isfinite(target)) & jnp.all(jnp.isfinite(starts[best]))
    status = jnp.where(
        status[best] == IKStatus.CONVERGED,
        IKStatus.CONVERGED,
        jnp.where(out_of_reach, IKStatus.UNREACHABLE, status[best]),
    )
    status = jnp.where(finite, status, IKStatus.INVALID_INPUT).astype(jnp.int32)
    return RobotIKResult(q[best], status, dp[best], dr[best], it[best], best.astype(jnp.int32))


def solve_ik(
    robot: Robot,
    target,
    link,
    *,
    starts=None,
    n_starts: int = 8,
    max_iters: int = 100,
    position_tol: float = 1e-10,
    rotation_tol: float = 1e-10,
    seed: int = 0,
) -> RobotIKResult:
    """Joint coordinates that put ``link`` at the pose ``target`` (see module docstring).

    Args:
        target: T* ∈ SE(3), shape ``(4, 4)``, or a batch ``(B, 4, 4)``.
        link: link name or index.
        starts: start configurations ``(S, n)`` (default :func:`default_starts`
            with ``n_starts`` and ``seed``), shared by every target.
        max_iters: iteration cap per start.
        position_tol, rotation_tol: convergence tolerances [m], [rad].

    Returns:
        :class:`RobotIKResult` (fields with a leading batch axis for a batch of
        targets). Differentiable with respect to ``target`` (implicit function
        theorem at the solution): ``jax.jacfwd(lambda T: solve_ik(...).q)``.
    """
    target = jnp.asarray(target)
    if target.shape[-2:] != (4, 4) or target.ndim not in (2, 3):
        raise ValueError(f"target must have shape (4, 4) or (B, 4, 4), got {target.shape}")
    i = robot.link_index(link)
    if starts is None:
        starts = default_starts(robot, n_starts, seed=seed, dtype=target.dtype)
    starts = jnp.asarray(starts, target.dtype).reshape(-1, robot.n_q)
    opts = (max_iters, position_tol, rotation_tol)
    one = lambda T: _differentiable_solve(robot, i, starts, opts, T)
    return jax.vmap(one)(target) if target.ndim == 3 else one(target)


def _differentiable_solve(robot, link, starts, opts, target):
    @jax.custom_jvp
    def q_of(T):
        return _solve_multi(robot, link, T, starts, *opts)

    @q_of.defjvp
    def q_of_jvp(primals, tangents):
        (T,), (dT,) = primals, tangents
        res = q_of(T)
        _, J = _pose_and_jacobian(robot, res.q, link)
        lo = jnp.asarray(robot.limits.lower, T.dtype)
        hi = jnp.asarray(robot.limits.upper, T.dtype)
        free = (res.q > lo + 1e-9) & (res.q < hi - 1e-9)
        Jf = J * free[None, :]
        dxi = _vee_body(inverse_transform(T) @ dT)
        dq = jnp.linalg.pinv(Jf) @ dxi
        zeros = jax.tree_util.tree_map(
            lambda x: (
                jnp.zeros_like(x)
                if jnp.issubdtype(x.dtype, jnp.floating)
                else np.zeros(x.shape, jax.dtypes.float0)
            ),
            res,
        )
        return res, zeros._replace(q=dq)

    return q_of(target)


def _vee_body(X):
    """(ω, v) of a 4×4 matrix T⁻¹ dT (ω from its skew part)."""
    W = 0.5 * (X[:3, :3] - X[:3, :3].T)
    return jnp.stack([W[2, 1], W[0, 2], W[1, 0], X[0, 3], X[1, 3], X[2, 3]])
