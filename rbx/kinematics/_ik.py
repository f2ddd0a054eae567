"""Inverse kinematics for any product-of-exponentials chain.

Two solvers, both single-target (batch with ``jax.vmap``; under ``vmap`` the
``lax.while_loop`` runs until every target in the batch has stopped, each one
frozen once it has):

- :func:`ik_dls`: damped least squares / Levenberg–Marquardt with an active
  set for the joint limits, a tolerance, an iteration cap, restarts from
  deterministic random seeds and a per-target :class:`IKStatus`. Position
  targets ``(3,)`` or pose targets ``(4, 4)``.
- :func:`rbx.kinematics.ik_optax` (its own module): any optax optimiser on any
  differentiable cost, projected onto the joint limits after every step.

:func:`ik_dls` is differentiable (forward and reverse mode) by the implicit
function theorem where its result is defined by an equation, the solution
(CONVERGED) or a stationary point of ½‖r‖²; where it is neither (MAX_ITERS,
INVALID_INPUT) its derivative is NaN. :func:`ik_optax` runs a fixed number of
steps and has no status: its derivative is that of those steps (unrolled), not
of a solution.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core import cholesky_solve, damped_step, eager_jit, held_at_bounds, lm_damping
from ..core.internal import LM_DAMPING_INITIAL
from ._lie import (
    _mm,
    body_screws,
    exp_se3,
    fk_space,
    hat,
    inverse_transform,
    jacobian_body,
    left_jacobian_inverse_se3,
    log_se3,
    log_so3,
    point_position,
)
from ._reach import _safe_norm, check_rigid_targets, is_rigid_transform, reach_ball


class IKStatus(enum.IntEnum):
    """Per-target outcome of :func:`ik_dls` (stored as int32 in :class:`IKResult`).

    CONVERGED: error ≤ tol.
    MAX_ITERS: every start hit the iteration cap before the tolerance.
    LOCAL_MINIMUM: every start stopped at a stationary point of ½‖r‖² (within
        the joint limits) with error > tol. The target may still be reachable
        (a local minimum, a corner of the joint limits): ``q`` is the best
        stationary point found, not necessarily the closest reachable configuration.
    UNREACHABLE: provably out of reach: the target point lies outside a ball
        that contains every configuration within the limits (see
        :func:`reach_ball`); ``q`` is the stationary point (or last iterate) found.
    INVALID_INPUT: the target or the initial guess is not finite, or a pose target
        is not a rigid transform (under ``jit``; outside it :func:`ik_dls` raises
        ``ValueError``); ``q`` is then 0 clipped to the limits and ``error`` NaN.
    """

    CONVERGED = 0
    MAX_ITERS = 1
    LOCAL_MINIMUM = 2
    UNREACHABLE = 3
    INVALID_INPUT = 4


class IKResult(NamedTuple):
    """Result of one IK solve: of :func:`ik_dls` and of :func:`rbx.robots.solve_ik`
    (batched: each field with a leading batch axis).

    Attributes:
        q: joint coordinates, shape ``(n,)``.
        status: :class:`IKStatus` value, int32 scalar.
        error: the norm of the solver's residual at q: ‖p* − p(q)‖ [m] for
            position targets, ‖log(T(q)⁻¹ T*)‖ (ω and v stacked) for pose targets
            (:func:`ik_dls`); the weighted stacked residual of
            :func:`rbx.robots.solve_ik`.
        iterations: residual/Jacobian evaluations used over the starts, int32 scalar.
        position_error: ‖p(q) − p*‖ [m] (:func:`rbx.robots.solve_ik` with several
            links: one per link).
        rotation_error: the rotation angle of R(q)ᵀR* [rad] (NaN for a position
            target of :func:`ik_dls`, which has no R*).
        start: index of the returned start in the order tried, int32 scalar.
    """

    q: jax.Array
    status: jax.Array
    error: jax.Array
    iterations: jax.Array
    position_error: jax.Array
    rotation_error: jax.Array
    start: jax.Array


def _fk_and_space_jacobian(screws, M_home, q):
    """T(q) ``(4, 4)`` and J_s(q) ``(6, n)`` sharing the joint exponentials."""
    E = jax.vmap(exp_se3)(screws * q[:, None])
    cols = [screws[0]]
    T = E[0]
    for i in range(1, screws.shape[0]):
        R, p = T[:3, :3], T[:3, 3]
        w, v = screws[i, :3], screws[i, 3:]
        Rw = _mm(R, w)
        cols.append(jnp.concatenate([Rw, jnp.cross(p, Rw) + _mm(R, v)]))
        T = _mm(T, E[i])
    return _mm(T, M_home), jnp.stack(cols, axis=1)


def _position_residual(screws, M_home, target, point):
    """(q ↦ (r, J), q ↦ r) with r = p* − p(q) and J = ∂p/∂q = −∂r/∂q (exact)."""

    def f(q):
        T, Js = _fk_and_space_jacobian(screws, M_home, q)
        p = T[:3, 3] if point is None else _mm(T[:3, :3], point) + T[:3, 3]
        J = Js[3:] - _mm(hat(p), Js[:3])  # ṗ = v_s + ω_s × p
        return target - p, J

    def value(q):
        return target - point_position(screws, M_home, q, point=point)

    return f, value


def _pose_residual(screws, M_home, target):
    """(q ↦ (r, J), q ↦ r) with r = log(T(q)⁻¹ T*) (body frame) and J = −∂r/∂q.

    With T(q + dq) = T(q) exp([J_b dq]), r(q + dq) = log(exp(−[J_b dq]) X), X = T⁻¹T*, so

        ∂r/∂q = −J_l(r)⁻¹ J_b(q),   J_l(r)⁻¹ = ∂/∂δ log(exp([δ]) X) at δ = 0

    (J_l the left Jacobian of SE(3)), not −J_b: Jᵀr is then the exact gradient of
    ½‖r‖² also where r ≠ 0 (out-of-reach poses). J_l(r)⁻¹ in closed form
    (:func:`rbx.kinematics._lie.left_jacobian_inverse_se3`).
    """
    B = body_screws(screws, M_home)

    def value(q):
        return log_se3(_mm(inverse_transform(fk_space(screws, M_home, q)), target))

    def f(q):
        X = _mm(inverse_transform(fk_space(screws, M_home, q)), target)
        r = log_se3(X)
        return r, _mm(left_jacobian_inverse_se3(r), jacobian_body(B, q))

    return f, value


class _State(NamedTuple):
    q: jax.Array  # (n,)
    r: jax.Array  # (m,) residual
    J: jax.Array  # (m, n) ∂(prediction)/∂q = −∂r/∂q, so the Gauss–Newton step solves J dq = r
    err: jax.Array  # () ‖r‖
    mu: jax.Array  # () LM damping factor
    it: jax.Array  # () int32
    status: jax.Array  # () int32, −1 while running


_RUNNING = -1
_NEWTON = -2  # status of a target handed from the LM loop to the Newton loop
_IDLE = -3  # a lane of a batched restart that does not need the restart


def _clip(q, lower, upper):
    if lower is not None:
        q = jnp.maximum(q, lower)
    if upper is not None:
        q = jnp.minimum(q, upper)
    return q


def _free_mask(q, g, lower, upper):
    """1 for joints free to move along the descent direction g, 0 for those pinned at a limit."""
    return (~held_at_bounds(q, g, lower, upper)).astype(q.dtype)


def _as_float(x, dtype=None):
    x = jnp.asarray(x)
    if dtype is not None:
        return x.astype(dtype)
    return x if jnp.issubdtype(x.dtype, jnp.floating) else x.astype(jnp.result_type(float))


def _check_finite(name, x):
    """ValueError naming ``name`` if a concrete (non-traced) x has non-finite entries."""
    if isinstance(x, jax.core.Tracer):
        return
    x = np.asarray(x)
    if not np.all(np.isfinite(x)):
        raise ValueError(
            f"ik_dls: {name} must be finite, got {x.tolist()} "
            "(under jit a non-finite target gives status INVALID_INPUT)"
        )


def _restart_seed(key, k, q0, lower, upper):
    """Start k of the multi-start: uniform within the limits, q0 ± π where a limit is infinite."""
    lo = q0 - jnp.pi if lower is None else jnp.where(jnp.isfinite(lower), lower, q0 - jnp.pi)
    hi = q0 + jnp.pi if upper is None else jnp.where(jnp.isfinite(upper), upper, q0 + jnp.pi)
    u = jax.random.uniform(jax.random.fold_in(key, k), q0.shape, q0.dtype)
    return lo + u * (hi - lo)


def ik_dls(
    screws,
    M_home,
    target,
    q0,
    *,
    lower=None,
    upper=None,
    point=None,
    tol=None,
    max_iters=30,
    restarts=4,
    key=None,
    stationary_tol=None,
    newton_switch=1e-2,
):
    """Levenberg–Marquardt (damped least squares) IK of one target, with joint limits.

    Each iteration takes rbx's one Levenberg–Marquardt step
    (:func:`rbx.core.damped_step`) on the joints not pinned at a limit (active set F),

        (J_Fᵀ J_F + λ 𝟙) Δq = J_Fᵀ r,   λ = μ‖r‖² + 10⁻¹²,   q ← clip(q + Δq)

    with J = −∂r/∂q exact (for pose targets by autodiff of r = log(T(q)⁻¹T*), so
    Jᵀr is the gradient of ½‖r‖² on SE(3)); λ ∝ ‖r‖² gives quadratic convergence
    to zero-residual solutions even at singular J (Yamashita–Fukushima). A step is
    accepted only if ‖r‖ decreases; μ follows :func:`rbx.core.lm_damping` (μ₀ = 10⁻²,
    μ/3 after an accepted step, 4μ after a rejected one). When an accepted step
    reduces ‖r‖ by less than ``newton_switch``·‖r‖ (Gauss–Newton's linear rate at a
    non-zero residual), the target continues with damped Newton steps (∇²f + λI)Δq = −∇f on
    f = ½‖r‖² (∇²f by forward-mode autodiff of the analytic ∇f = −Jᵀr). A start
    stops when ‖r‖ ≤ tol, when the projected gradient g = P(Jᵀr) is negligible,
    ‖g‖ ≤ stationary_tol · ‖J‖_F ‖r‖
    (a stationary point), or at the cap. A start that does not converge is
    followed by up to ``restarts`` more from deterministic random seeds
    (uniform within the limits, from ``key``), unless the target is provably
    out of reach (:func:`reach_ball`); the best start is returned.

    Derivative (``jax.jvp``, ``jax.jacfwd``, ``jax.grad``) with respect to
    ``screws``, ``M_home``, ``target`` and ``point``, by the implicit function
    theorem at the returned q* (joints at a limit are held; ``q0``, the limits
    and the options get none):

    - CONVERGED, r(q*) = 0: J_F dq = ∂r/∂θ dθ, least squares, minimum norm;
    - a stationary point of f = ½‖r‖² (LOCAL_MINIMUM, and UNREACHABLE where the
      start stopped at one): ∇²_FF f dq_F = −∂(∇_F f)/∂θ dθ over the joints F not
      pinned at a limit, exact Hessian, pseudo-inverse (minimum norm where the
      point is not isolated);
    - anything else (MAX_ITERS, INVALID_INPUT, an UNREACHABLE start that ran out
      of iterations): NaN, so that a derivative of an unfinished solve cannot
      pass for one of a solution.

    Args:
        screws: space-frame screw axes, shape ``(n, 6)`` (ω, v).
        M_home: home pose, shape ``(4, 4)``.
        target: a point p* ``(3,)`` [m] (position IK of ``point``) or a pose
            T* ``(4, 4)`` (residual log(T(q)⁻¹T*) in the body frame), a rigid
            transform: RᵀR = I and bottom row [0, 0, 0, 1] within
            max(1e-6, 1000 ε), det R = +1.
        q0: initial guess, shape ``(n,)`` (clipped to the limits); integers are
            converted to the default float dtype.
        lower, upper: joint limits, shape ``(n,)`` or None (±inf allowed).
        point: for position targets, the point in end-effector coordinates
            ``(3,)`` [m]; default the frame origin.
        tol: convergence tolerance on ‖r‖; default max(1e-10, 100 ε) (1e-10 in
            float64, 1.2e-5 in float32).
        max_iters: cap on residual/Jacobian evaluations per start (the initial
            one included); ``tol`` and ``max_iters`` may be traced values.
        restarts: further starts after a start that did not converge (static int ≥ 0).
        key: ``jax.random`` key of the restart seeds; default ``PRNGKey(0)``.
        stationary_tol: relative projected-gradient threshold of a stationary
            point; default 10 √ε (1.5e-7 in float64).
        newton_switch: relative error decrease below which an accepted LM step
            hands the target to Newton's method on ½‖r‖².

    Returns:
        :class:`IKResult` (``iterations`` summed over the starts).

    Raises:
        ValueError: (outside ``jit``) non-finite ``target`` or ``q0``, a pose target
            that is not a rigid transform (saying what is wrong), or a bad shape.
    """
    _check_finite("target", target)
    _check_finite("q0", q0)
    q0 = _as_float(q0)
    dtype = q0.dtype
    screws = _as_float(screws, dtype)
    M_home = _as_float(M_home, dtype)
    target = _as_float(target, dtype)
    lower = None if lower is None else _as_float(lower, dtype)
    upper = None if upper is None else _as_float(upper, dtype)
    point = None if point is None else _as_float(point, dtype)
    if q0.ndim != 1 or screws.shape != (q0.shape[0], 6):
        raise ValueError(
            f"ik_dls: q0 must be (n,) and screws (n, 6), got {q0.shape}, {screws.shape}"
        )
    if target.shape not in ((3,), (4, 4)):
        raise ValueError(f"ik_dls: target must have shape (3,) or (4, 4), got {target.shape}")
    pose = target.shape == (4, 4)
    if pose:
        check_rigid_targets("ik_dls", "target", target)
        point = None
    if not (isinstance(restarts, int) and restarts >= 0):
        raise ValueError(f"ik_dls: restarts must be an int ≥ 0, got {restarts!r}")
    if tol is None:
        tol = max(1e-10, 100 * float(jnp.finfo(dtype).eps))
    if stationary_tol is None:
        stationary_tol = 10 * float(jnp.finfo(dtype).eps) ** 0.5
    key = jax.random.PRNGKey(0) if key is None else key
    options = (tol, max_iters, stationary_tol, newton_switch)
    diff = (screws, M_home, target, point)
    return _ik_dls(diff, (q0, lower, upper, key, options), pose=pose, restarts=restarts)


@eager_jit(static_argnames=("pose", "restarts"))
def _ik_dls(diff, rest, *, pose: bool, restarts: int) -> IKResult:
    """:func:`ik_dls` after its checks, with its derivative rule: one executable per
    target kind, restart count, shapes and dtype."""

    def residuals(diff):
        """(q ↦ (r, J), q ↦ r) of the chain and target in ``diff``."""
        screws, M_home, target, point = diff
        if pose:
            return _pose_residual(screws, M_home, target)
        return _position_residual(screws, M_home, target, point)

    # the solve as a function of what it is differentiated with respect to (the chain and
    # the target) and of the rest; every traced value is an argument, none a closure value
    @jax.custom_jvp
    def solve(diff, rest):
        return _solve_dls(residuals, diff, rest, pose, restarts)

    @solve.defjvp
    def solve_jvp(primals, tangents):
        (diff, rest), (ddiff, _) = primals, tangents
        res, stationary = solve(diff, rest)
        lower, upper = rest[1], rest[2]
        dq = _implicit_tangent(residuals, res, stationary, diff, ddiff, lower, upper)
        zero = jax.tree_util.tree_map(
            lambda x: (
                jnp.zeros_like(x)
                if jnp.issubdtype(x.dtype, jnp.floating)
                else np.zeros(x.shape, jax.dtypes.float0)
            ),
            (res, stationary),
        )
        return (res, stationary), (zero[0]._replace(q=dq), zero[1])

    res, _ = solve(diff, rest)
    return res


def _implicit_tangent(residuals, res, stationary, diff, ddiff, lower, upper):
    """dq* for a tangent ``ddiff`` of (screws, M_home, target, point) (see :func:`ik_dls`).

    CONVERGED, r(q*, θ) = 0:  J_F dq = ∂r/∂θ dθ  (least squares, minimum norm; J = −∂r/∂q)
    over the joints not at a limit. A stationary point of f = ½‖r‖² (LOCAL_MINIMUM, or
    UNREACHABLE where the start stopped there), ∇_q f(q*, θ) = 0 on the free joints F:
    ∇²_FF f dq_F = −∂(∇_F f)/∂θ dθ (pseudo-inverse: minimum norm where the point is not
    isolated), with the exact Hessian, forward-mode autodiff of ∇f = −Jᵀr. Any other
    status: NaN.
    """
    q = res.q

    def r_of(q_, d):
        return residuals(d)[1](q_)

    def g_of(q_, d):  # ∇_q f = −Jᵀ r, from the residual's exact Jacobian J = −∂r/∂q
        r_, J_ = residuals(d)[0](q_)
        return -_mm(J_.T, r_)

    r, J = residuals(diff)[0](q)  # J = −∂r/∂q, exact
    at_limit = jnp.zeros(q.shape, bool)
    if lower is not None:
        at_limit = at_limit | (q <= lower)
    if upper is not None:
        at_limit = at_limit | (q >= upper)
    held = (~at_limit).astype(q.dtype)
    r_dot = jax.jvp(lambda d: r_of(q, d), (diff,), (ddiff,))[1]
    dq_solution = jnp.linalg.pinv(J * held[None, :]) @ r_dot

    free = _free_mask(q, _mm(J.T, r), lower, upper)
    H = jax.jacfwd(g_of)(q, diff)
    H = H * free[:, None] * free[None, :] + jnp.diag(1.0 - free)
    g_dot = jax.jvp(lambda d: g_of(q, d), (diff,), (ddiff,))[1]
    dq_stationary = -(jnp.linalg.pinv(H) @ (g_dot * free))

    converged = res.status == IKStatus.CONVERGED
    defined = converged | stationary
    # a factor, not a select with a constant: the tangent stays linear in ddiff
    mask = jnp.where(defined, 1.0, jnp.nan).astype(q.dtype)
    return mask * jnp.where(converged, dq_solution, dq_stationary)


def _solve_dls(residuals, diff, rest, pose, restarts):
    """The multi-start solve of :func:`ik_dls`: (IKResult, whether q is a stationary point)."""
    screws, M_home, target, point = diff
    q0, lower, upper, key, options = rest
    tol, max_iters, stationary_tol, newton_switch = options
    dtype = q0.dtype
    residual = residuals(diff)[0]
    target_point = target[:3, 3] if pose else target
    centre, radius = reach_ball(screws, M_home, lower=lower, upper=upper, point=point)
    eps = jnp.finfo(dtype).eps
    gap = _safe_norm(target_point - centre) - radius
    out_of_reach = gap > tol + 1e3 * eps * (radius + _safe_norm(centre) + 1.0)
    invalid = ~(jnp.all(jnp.isfinite(target)) & jnp.all(jnp.isfinite(q0)))
    if pose:
        invalid = invalid | ~is_rigid_transform(target)
    solve = _attempt(
        residual,
        q0.shape[0],
        dtype,
        lower,
        upper,
        tol,
        max_iters,
        stationary_tol,
        newton_switch,
    )

    q_start = _clip(jnp.where(invalid, jnp.zeros_like(q0), q0), lower, upper)
    # one traced solve for all starts: start 0 from q0, start k ≥ 1 from seed k − 1
    r_shape, J_shape = jax.eval_shape(residual, q_start)
    none = _State(
        q_start,
        jnp.zeros(r_shape.shape, dtype),
        jnp.zeros(J_shape.shape, dtype),
        jnp.asarray(jnp.inf, dtype),
        jnp.asarray(LM_DAMPING_INITIAL["residual"], dtype),
        jnp.asarray(0, jnp.int32),
        jnp.asarray(_IDLE, jnp.int32),
    )

    def needs_start(s, k):
        first = (k == 0) & ~invalid
        again = (k <= restarts) & ~invalid & ~out_of_reach & (s.status != IKStatus.CONVERGED)
        return first | (again & (k > 0))

    def body(c):
        s, k, start = c
        active = needs_start(s, k)
        seed = jnp.where(k == 0, q_start, _restart_seed(key, k - 1, q0, lower, upper))
        t = solve(seed, active)
        better = active & ((t.status == IKStatus.CONVERGED) | (t.err < s.err))
        it = s.it + jnp.where(active, t.it, 0)
        s = jax.tree_util.tree_map(lambda a, b: jnp.where(better, a, b), t, s)
        return s._replace(it=it), k + 1, jnp.where(better, k, start)

    best, _, start = jax.lax.while_loop(
        lambda c: needs_start(c[0], c[1]), body, (none, 0, jnp.int32(0))
    )
    stationary = (best.status == _STATIONARY) & ~invalid
    status = jnp.where(best.status == _STATIONARY, IKStatus.LOCAL_MINIMUM, best.status)
    status = jnp.where(out_of_reach & (status != IKStatus.CONVERGED), IKStatus.UNREACHABLE, status)
    status = jnp.where(invalid, IKStatus.INVALID_INPUT, status).astype(jnp.int32)
    err = jnp.where(invalid, jnp.nan, best.err)
    T = fk_space(screws, M_home, best.q)
    if pose:
        dp = _safe_norm(T[:3, 3] - target[:3, 3])
        dr = _safe_norm(log_so3(_mm(T[:3, :3].T, target[:3, :3])))
    else:
        dp, dr = err, jnp.asarray(jnp.nan, dtype)
    dp, dr = jnp.where(invalid, jnp.nan, dp), jnp.where(invalid, jnp.nan, dr)
    result = IKResult(best.q, status, err, best.it, dp, dr, start.astype(jnp.int32))
    return result, stationary


_STATIONARY = 5  # internal: a start that stopped at a stationary point


def _attempt(
    residual,
    n,
    dtype,
    lower,
    upper,
    tol,
    max_iters,
    stationary_tol,
    newton_switch,
):
    """``solve(q_start, active) -> _State``: one LM start (then Newton), idle where not active.

    ``_State.mu`` is the LM damping λ, then Newton's factor μ of λ = μ‖∇f‖ + 10⁻¹²."""
    eye = jnp.eye(n, dtype=dtype)

    def status_of(q, r, J, err, it):
        g = _mm(J.T, r)
        g_proj = g * _free_mask(q, g, lower, upper)
        scale = jnp.sqrt(jnp.sum(J * J)) * err
        stationary = jnp.linalg.norm(g_proj) <= stationary_tol * scale
        return jnp.where(
            err <= tol,
            IKStatus.CONVERGED,
            jnp.where(
                stationary, _STATIONARY, jnp.where(it >= max_iters, IKStatus.MAX_ITERS, _RUNNING)
            ),
        ).astype(jnp.int32)

    def accept_step(s, q_try, damping):
        r_try, J_try = residual(q_try)
        err_try = jnp.linalg.norm(r_try)
        accept = err_try < s.err
        pick = lambda a, b: jnp.where(accept, a, b)  # noqa: E731
        mu = damping(accept)
        s_new = _State(
            pick(q_try, s.q),
            pick(r_try, s.r),
            pick(J_try, s.J),
            pick(err_try, s.err),
            mu.astype(dtype),
            s.it + 1,
            s.status,
        )
        return s_new, accept, err_try

    def body_lm(s):
        held = held_at_bounds(s.q, _mm(s.J.T, s.r), lower, upper)
        dq = damped_step(s.J, s.r, s.mu, law="residual", held=held)
        s_new, accept, err_try = accept_step(
            s, _clip(s.q + dq, lower, upper), lambda ok: lm_damping(s.mu, ok, law="residual")
        )
        status = status_of(s_new.q, s_new.r, s_new.J, s_new.err, s_new.it)
        # Gauss–Newton is only linearly convergent at a non-zero residual: an accepted
        # near-Gauss–Newton step that gains < newton_switch · ‖r‖ hands over to Newton.
        lam = s.mu * s.err**2 + 1e-12  # the step's λ
        gauss_newton = lam <= 1e-6 * jnp.sum(s.J * s.J * ~held[None, :])
        slow = accept & gauss_newton & (s.err - err_try < newton_switch * s.err)
        return s_new._replace(status=jnp.where((status == _RUNNING) & slow, _NEWTON, status))

    def gradient(q):  # ∇f = −Jᵀ r, from the residual's exact Jacobian J = −∂r/∂q
        r_, J_ = residual(q)
        return -_mm(J_.T, r_)

    hessian = jax.jacfwd(gradient)

    def body_newton(s):
        g = _mm(s.J.T, s.r)  # −∇f
        free = _free_mask(s.q, g, lower, upper)
        H = hessian(s.q) * free[:, None] * free[None, :] + jnp.diag(1.0 - free)
        lam = s.mu * jnp.linalg.norm(g * free) + 1e-12
        dq = cholesky_solve(H + lam * eye, g * free)
        ok = jnp.all(jnp.isfinite(dq))
        mu_up = jnp.minimum(jnp.maximum(s.mu, 1e-3) * 8, 1e12)
        damping = lambda accept: jnp.where(accept, jnp.maximum(s.mu / 4, 1e-8), mu_up)  # noqa: E731
        s_new, _, _ = accept_step(s, _clip(s.q + jnp.where(ok, dq, 0.0), lower, upper), damping)
        status = status_of(s_new.q, s_new.r, s_new.J, s_new.err, s_new.it)
        return s_new._replace(status=jnp.where(status == _RUNNING, _NEWTON, status))

    def solve(q, active):
        r, J = residual(q)
        err = jnp.linalg.norm(r)
        it = jnp.asarray(1, jnp.int32)
        status = jnp.where(active, status_of(q, r, J, err, it), _IDLE).astype(jnp.int32)
        s = _State(q, r, J, err, jnp.asarray(LM_DAMPING_INITIAL["residual"], dtype), it, status)
        s = jax.lax.while_loop(lambda s: s.status == _RUNNING, body_lm, s)
        s = s._replace(mu=jnp.asarray(1e-8, dtype))
        return jax.lax.while_loop(lambda s: s.status == _NEWTON, body_newton, s)

    return solve


def ik_dls_batch(screws, M_home, targets, q0, *, batch_size=32, **options):
    """:func:`ik_dls` over a batch of targets ``(B, 3)`` or ``(B, 4, 4)``.

    Runs ``jax.lax.map`` over chunks of ``batch_size`` targets, each chunk
    vmapped: a chunk's ``while_loop`` stops when its slowest target does, so
    small chunks keep a few hard targets from holding up the whole batch.

    Args:
        q0: one initial guess ``(n,)`` for all targets or one per target ``(B, n)``.
        batch_size: targets per vmapped chunk.
        **options: keyword options of :func:`ik_dls`.

    Returns:
        :class:`IKResult` with a leading batch axis (B = 0 gives empty arrays).

    Raises:
        ValueError: (outside ``jit``) non-finite targets or guesses, a pose target that
            is not a rigid transform (naming its index), bad shapes.
    """
    _check_finite("targets", targets)
    _check_finite("q0", q0)
    q0 = _as_float(q0)
    targets = _as_float(targets, q0.dtype)
    if targets.ndim not in (2, 3) or targets.shape[1:] not in ((3,), (4, 4)):
        raise ValueError(f"ik_dls_batch: targets must be (B, 3) or (B, 4, 4), got {targets.shape}")
    if targets.ndim == 3:
        check_rigid_targets("ik_dls_batch", "targets", targets)
    B = targets.shape[0]
    if q0.ndim == 1:
        q0 = jnp.broadcast_to(q0, (B, q0.shape[0]))
    if q0.shape[0] != B:
        raise ValueError(f"ik_dls_batch: q0 must be (n,) or ({B}, n), got {q0.shape}")
    if B == 0:
        n = q0.shape[1]
        return IKResult(
            jnp.zeros((0, n), q0.dtype),
            jnp.zeros((0,), jnp.int32),
            jnp.zeros((0,), q0.dtype),
            jnp.zeros((0,), jnp.int32),
            jnp.zeros((0,), q0.dtype),
            jnp.zeros((0,), q0.dtype),
            jnp.zeros((0,), jnp.int32),
        )
    return jax.lax.map(
        lambda a: ik_dls(screws, M_home, a[0], a[1], **options),
        (targets, q0),
        batch_size=min(batch_size, B),
    )
