"""Inverse kinematics for any product-of-exponentials chain.

Two solvers, both single-target (batch with ``jax.vmap``; under ``vmap`` the
``lax.while_loop`` runs until every target in the batch has stopped, each one
frozen once it has):

- :func:`ik_dls`: damped least squares / Levenberg–Marquardt with an active
  set for the joint limits, a tolerance, an iteration cap and a per-target
  :class:`IKStatus`. Position targets ``(3,)`` or pose targets ``(4, 4)``.
- :func:`ik_optax`: any optax optimiser on any differentiable cost, e.g.
  :func:`position_posture_cost` (position error plus a posture term),
  projected onto the joint limits after every step.
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import jax
import jax.numpy as jnp

from ..core._linalg import cholesky_solve
from ._lie import (
    _mm,
    body_screws,
    exp_se3,
    fk_space,
    hat,
    inverse_transform,
    jacobian_body,
    log_se3,
    point_position,
)


class IKStatus(enum.IntEnum):
    """Per-target outcome of :func:`ik_dls` (stored as int32 in :class:`IKResult`).

    CONVERGED: error ≤ tol.
    MAX_ITERS: the iteration cap was hit before the tolerance.
    UNREACHABLE: stopped at a stationary point of ½‖r‖² (within the joint
        limits) with error > tol: the target is out of reach (from this start)
        and ``q`` is the closest reachable configuration found.
    """

    CONVERGED = 0
    MAX_ITERS = 1
    UNREACHABLE = 2


class IKResult(NamedTuple):
    """Result of one IK solve.

    Attributes:
        q: joint coordinates, shape ``(n,)``.
        status: :class:`IKStatus` value, int32 scalar.
        error: final residual norm: ‖p* − p(q)‖ [m] for position targets,
            ‖log(T(q)⁻¹ T*)‖ (ω and v stacked) for pose targets.
        iterations: residual/Jacobian evaluations used, int32 scalar.
    """

    q: jax.Array
    status: jax.Array
    error: jax.Array
    iterations: jax.Array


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
    """(q ↦ (r, J), q ↦ r) with r = p* − p(q) and J = ∂p/∂q."""

    def f(q):
        T, Js = _fk_and_space_jacobian(screws, M_home, q)
        p = T[:3, 3] if point is None else _mm(T[:3, :3], point) + T[:3, 3]
        J = Js[3:] - _mm(hat(p), Js[:3])  # ṗ = v_s + ω_s × p
        return target - p, J

    def value(q):
        return target - point_position(screws, M_home, q, point=point)

    return f, value


def _pose_residual(screws, M_home, target):
    """(q ↦ (r, J_b), q ↦ r) with r = log(T(q)⁻¹ T*) (body frame)."""
    B = body_screws(screws, M_home)

    def value(q):
        return log_se3(_mm(inverse_transform(fk_space(screws, M_home, q)), target))

    def f(q):
        return value(q), jacobian_body(B, q)

    return f, value


class _State(NamedTuple):
    q: jax.Array  # (n,)
    r: jax.Array  # (m,) residual
    J: jax.Array  # (m, n) ∂(prediction)/∂q, so the Gauss–Newton step solves J dq = r
    err: jax.Array  # () ‖r‖
    mu: jax.Array  # () LM damping factor
    it: jax.Array  # () int32
    status: jax.Array  # () int32, −1 while running


def _clip(q, lower, upper):
    if lower is not None:
        q = jnp.maximum(q, lower)
    if upper is not None:
        q = jnp.minimum(q, upper)
    return q


def _free_mask(q, g, lower, upper):
    """1 for joints free to move along the descent direction g, 0 for those pinned at a limit."""
    free = jnp.ones_like(q)
    if lower is not None:
        free = jnp.where((q <= lower) & (g < 0), 0.0, free)
    if upper is not None:
        free = jnp.where((q >= upper) & (g > 0), 0.0, free)
    return free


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
    mu0=1e-2,
    damping_floor=1e-12,
    stationary_tol=None,
    newton_switch=1e-2,
):
    """Levenberg–Marquardt (damped least squares) IK of one target, with joint limits.

    Each iteration solves, on the joints not pinned at a limit (active set A),

        (J_Fᵀ J_F + λ I) Δq = J_Fᵀ r,   λ = μ ‖r‖² + λ_floor,   q ← clip(q + Δq)

    (λ ∝ ‖r‖² gives quadratic convergence to zero-residual solutions even at
    singular J, Yamashita–Fukushima). A step is accepted only if ‖r‖ decreases
    (then μ ← μ/4), otherwise μ ← 8μ. When an accepted step reduces ‖r‖ by
    less than ``newton_switch``·‖r‖ (Gauss–Newton's linear rate at a non-zero
    residual, i.e. an out-of-reach target), the target continues with damped
    Newton steps (∇²f + λI)Δq = −∇f on f = ½‖r‖² (Hessian by autodiff).
    It stops with CONVERGED when ‖r‖ ≤ tol, UNREACHABLE when the projected
    gradient g = P(Jᵀr) is negligible,
    ‖g‖ ≤ stationary_tol · ‖J‖_F ‖r‖ (a stationary point: the target is out
    of reach and q is the closest reachable point), MAX_ITERS at the cap.

    Args:
        screws: space-frame screw axes, shape ``(n, 6)`` (ω, v).
        M_home: home pose, shape ``(4, 4)``.
        target: a point p* ``(3,)`` [m] (position IK of ``point``) or a pose
            T* ``(4, 4)`` (residual log(T(q)⁻¹T*) in the body frame, body Jacobian).
        q0: initial guess, shape ``(n,)`` (clipped to the limits).
        lower, upper: joint limits, shape ``(n,)`` or None (±inf allowed).
        point: for position targets, the point in end-effector coordinates
            ``(3,)`` [m]; default the frame origin.
        tol: convergence tolerance on ‖r‖; default max(1e-10, 100 ε) (1e-10 in
            float64, 1.2e-5 in float32).
        max_iters: cap on residual/Jacobian evaluations (the initial one included);
            ``tol`` and ``max_iters`` may be traced values.
        mu0: initial LM factor μ; damping_floor: λ_floor.
        stationary_tol: relative projected-gradient threshold for UNREACHABLE;
            default 10 √ε (1.5e-7 in float64). ‖r‖ is stationary at the closest
            point, so its rounding (ε‖r‖) bounds how small the gradient can get.
        newton_switch: relative error decrease below which an accepted LM step
            hands the target to Newton's method on ½‖r‖² (exact Hessian by
            autodiff), which converges quadratically also at a non-zero residual.

    Returns:
        :class:`IKResult`.
    """
    q0 = jnp.asarray(q0)
    dtype = q0.dtype
    screws = jnp.asarray(screws, dtype)
    M_home = jnp.asarray(M_home, dtype)
    target = jnp.asarray(target, dtype)
    lower = None if lower is None else jnp.asarray(lower, dtype)
    upper = None if upper is None else jnp.asarray(upper, dtype)
    if target.shape == (3,):
        residual, residual_value = _position_residual(
            screws, M_home, target, None if point is None else jnp.asarray(point, dtype)
        )
    elif target.shape == (4, 4):
        residual, residual_value = _pose_residual(screws, M_home, target)
    else:
        raise ValueError(f"target must have shape (3,) or (4, 4), got {target.shape}")
    n = q0.shape[0]
    eye = jnp.eye(n, dtype=dtype)
    if tol is None:
        tol = max(1e-10, 100 * float(jnp.finfo(dtype).eps))
    if stationary_tol is None:
        stationary_tol = 10 * float(jnp.finfo(dtype).eps) ** 0.5

    def status_of(q, r, J, err, it):
        g = _mm(J.T, r)
        g_proj = g * _free_mask(q, g, lower, upper)
        scale = jnp.sqrt(jnp.sum(J * J)) * err
        stationary = jnp.linalg.norm(g_proj) <= stationary_tol * scale
        return jnp.where(
            err <= tol,
            IKStatus.CONVERGED,
            jnp.where(
                stationary, IKStatus.UNREACHABLE, jnp.where(it >= max_iters, IKStatus.MAX_ITERS, -1)
            ),
        ).astype(jnp.int32)

    q = _clip(q0, lower, upper)
    r, J = residual(q)
    err = jnp.linalg.norm(r)
    it = jnp.asarray(1, jnp.int32)
    init = _State(q, r, J, err, jnp.asarray(mu0, dtype), it, status_of(q, r, J, err, it))

    _NEWTON = -2  # status of a target handed from the LM loop to the Newton loop

    def cond_lm(s):
        return s.status == -1

    def body_lm(s):
        g = _mm(s.J.T, s.r)
        free = _free_mask(s.q, g, lower, upper)
        Jf = s.J * free[None, :]
        lam = s.mu * s.err**2 + damping_floor
        dq = cholesky_solve(_mm(Jf.T, Jf) + lam * eye, g * free)
        q_try = _clip(s.q + dq, lower, upper)
        r_try, J_try = residual(q_try)
        err_try = jnp.linalg.norm(r_try)
        accept = err_try < s.err
        q = jnp.where(accept, q_try, s.q)
        r = jnp.where(accept, r_try, s.r)
        J = jnp.where(accept, J_try, s.J)
        err = jnp.where(accept, err_try, s.err)
        mu = jnp.where(accept, jnp.maximum(s.mu / 4, 1e-8), jnp.minimum(s.mu * 8, 1e12))
        it = s.it + 1
        status = status_of(q, r, J, err, it)
        # Gauss–Newton is only linearly convergent at a non-zero residual (target out of
        # reach): an accepted step that gains < newton_switch · ‖r‖ hands over to Newton.
        # (only for near Gauss–Newton steps: a short, heavily damped step is slow anyway)
        gauss_newton = lam <= 1e-6 * jnp.sum(Jf * Jf)
        slow = accept & gauss_newton & (s.err - err_try < newton_switch * s.err)
        status = jnp.where((status == -1) & slow, _NEWTON, status)
        return _State(q, r, J, err, mu.astype(dtype), it, status)

    # Newton on f(q) = ½‖r(q)‖² with the exact Hessian (autodiff), for the rare targets
    # that the LM loop found to converge slowly; when no target in a batch needs it the
    # loop body never runs.
    def objective(q):
        r_ = residual_value(q)
        return 0.5 * jnp.sum(r_ * r_)

    hessian = jax.jacfwd(jax.grad(objective))

    def cond_newton(s):
        return s.status == _NEWTON

    def body_newton(s):
        g = _mm(s.J.T, s.r)  # −∇f
        free = _free_mask(s.q, g, lower, upper)
        H = hessian(s.q) * free[:, None] * free[None, :] + jnp.diag(1.0 - free)
        lam = s.mu * jnp.linalg.norm(g * free) + damping_floor
        dq = cholesky_solve(H + lam * eye, g * free)
        ok = jnp.all(jnp.isfinite(dq))
        q_try = _clip(s.q + jnp.where(ok, dq, 0.0), lower, upper)
        r_try, J_try = residual(q_try)
        err_try = jnp.linalg.norm(r_try)
        accept = ok & (err_try < s.err)
        q = jnp.where(accept, q_try, s.q)
        r = jnp.where(accept, r_try, s.r)
        J = jnp.where(accept, J_try, s.J)
        err = jnp.where(accept, err_try, s.err)
        mu_up = jnp.minimum(jnp.maximum(s.mu, 1e-3) * 8, 1e12)
        mu = jnp.where(accept, jnp.maximum(s.mu / 4, 1e-8), mu_up)
        it = s.it + 1
        status = status_of(q, r, J, err, it)
        status = jnp.where(status == -1, _NEWTON, status)
        return _State(q, r, J, err, mu.astype(dtype), it, status)

    out = jax.lax.while_loop(cond_lm, body_lm, init)
    out = jax.lax.while_loop(cond_newton, body_newton, out._replace(mu=jnp.asarray(1e-8, dtype)))
    return IKResult(out.q, out.status, out.err, out.it)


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
        :class:`IKResult` with a leading batch axis.
    """
    targets = jnp.asarray(targets)
    q0 = jnp.asarray(q0)
    if q0.ndim == 1:
        q0 = jnp.broadcast_to(q0, (targets.shape[0], q0.shape[0]))
    return jax.lax.map(
        lambda a: ik_dls(screws, M_home, a[0], a[1], **options),
        (targets, q0),
        batch_size=min(batch_size, targets.shape[0]),
    )


def position_posture_cost(screws, M_home, target, *, q_rest, posture_weight=1e-3, point=None):
    """A cost for :func:`ik_optax`: c(q) = ‖p(q) − p*‖² + w ‖q − q_rest‖².

    Args:
        screws ``(n, 6)``, M_home ``(4, 4)``, target p* ``(3,)`` [m],
        q_rest: preferred posture ``(n,)``; posture_weight: w [m²/unit²];
        point: point in end-effector coordinates ``(3,)``.

    Returns:
        ``cost(q) -> scalar``.
    """

    def cost(q):
        T, _ = _fk_and_space_jacobian(jnp.asarray(screws, q.dtype), jnp.asarray(M_home, q.dtype), q)
        p = T[:3, 3] if point is None else T[:3, :3] @ jnp.asarray(point, q.dtype) + T[:3, 3]
        e = p - jnp.asarray(target, q.dtype)
        d = q - jnp.asarray(q_rest, q.dtype)
        return e @ e + posture_weight * (d @ d)

    return cost


def ik_optax(cost, q0, optimizer, *, steps=200, lower=None, upper=None):
    """Minimise a generic IK cost c(q) with an optax optimiser, projected onto the joint limits.

        u, s ← optimizer.update(∇c(q), s, q);  q ← clip(q + u, lower, upper)

    run for a fixed number of steps in one ``lax.scan`` (batch with ``vmap``).

    Args:
        cost: differentiable ``cost(q) -> scalar``, e.g. :func:`position_posture_cost`.
        q0: initial guess, shape ``(n,)``.
        optimizer: an ``optax.GradientTransformation`` (e.g. ``optax.adam(1e-2)``).
        steps: number of updates (static).
        lower, upper: joint limits ``(n,)`` or None.

    Returns:
        (q ``(n,)``, cost history ``(steps,)``).
    """
    import optax

    q0 = jnp.asarray(q0)
    lo = None if lower is None else jnp.asarray(lower, q0.dtype)
    hi = None if upper is None else jnp.asarray(upper, q0.dtype)
    value_and_grad = jax.value_and_grad(cost)

    def step(carry, _):
        q, state = carry
        c, g = value_and_grad(q)
        updates, state = optimizer.update(g, state, q)
        q = _clip(optax.apply_updates(q, updates), lo, hi)
        return (q, state), c

    q_init = _clip(q0, lo, hi)
    (q, _), history = jax.lax.scan(step, (q_init, optimizer.init(q_init)), None, length=steps)
    return q, history
