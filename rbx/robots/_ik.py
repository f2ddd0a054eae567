"""Pose IK for any :class:`Robot`: batched, multi-start, joint limits, implicit derivative.

For a target pose T* of a link, each start runs Levenberg–Marquardt on the
weighted body-frame pose error

    r(q) = W log(T(q)⁻¹ T*) ∈ ℝ⁶  (rows (ω, v)),  W = diag(ℓ, ℓ, ℓ, 1, 1, 1),
    step  Δq = (J̃ᵀ J̃ + λ 𝟙)⁻¹ J̃ᵀ r,  J̃ = W J_b,  λ = μ‖r‖² + 10⁻¹²

(J_b the link's body Jacobian, which differs from the exact −∂r/∂q = J_l(r)⁻¹ J_b
by O(‖r‖) and so keeps the quadratic convergence; ℓ [m] the link's workspace
length, :func:`workspace_length`, so a radian of rotation error weighs as much as
ℓ metres of position error): rbx's one Levenberg–Marquardt step,
:func:`rbx.core.damped_step` with the residual law. A step is accepted only if
‖r‖ decreases; μ follows :func:`rbx.core.lm_damping`. After a step, a
coordinate whose limits span at least 2π and that turns revolute joints only (by
whole multiples) wraps by ∓2π when it leaves them (the same pose); every other one
is clipped to its limits. Joints at a limit that the gradient J̃ᵀr pushes outward
are held for that step (their columns dropped, an active set,
:func:`rbx.core.held_at_bounds`), so clipping them does not spoil the step of the
others. The damping makes every step the regularised least-squares one, so
redundant arms (n > 6) need no special case. Convergence is judged on the pose
itself: ‖p(q) − p*‖ ≤ ``position_tol`` [m] and the rotation angle of R(q)ᵀR* ≤
``rotation_tol`` [rad].

Several links are solved together by stacking their rows, each link's scaled by its
weight w_l; a link's target may ask for its pose (the six rows above), its position
only (r = p* − p(q), J = R J_b,v, exact) or its orientation only (r = ℓ log(R(q)ᵀR*),
J = ℓ J_b,ω), and converges on what it asks.

Starts are tried in turn until one converges. A start ends after ``max_iters``
iterations or when it stalls: μ beyond 1e8, a step that no longer moves q, or less
than a halving of ‖r‖² over 6 iterations (the mark of a start stuck at a joint
limit, where most failed starts end). The order: first the ``nearest``
configurations of a table of random ones within the limits (``table_size``, drawn
once per robot) whose link poses are nearest the target in
d = Σ_l w_l² (‖p − p*‖² + ℓ² ‖R − R*‖²_F) (the terms each link asks for), then the
shared ``starts`` (by default the middle of the limits, then uniform within them).

A batch of targets runs in one ``lax.while_loop`` over a fixed number of slots
(``slots``), each iterating one start of one target: a slot whose start ended goes
on with its target's next start, or takes the next target from the queue, so the
cost is the sum of the iterations the targets need, not the batch size times the
slowest one; once the queue is empty, idle slots try the later starts of the
targets still being solved side by side, so a target that needs many starts does
not leave the batch waiting on one slot. A target's result is the lowest start
that converged (after every lower start has ended), else its start with the
smallest error: the result of trying its starts one after the other. So it does
not depend on the batch it was solved in, nor on ``slots`` (alone, up to
rounding: scalar code).

``status`` says honestly how it ended (``IKStatus``): if no start converged, the
start with the smallest error is returned, as a LOCAL_MINIMUM if it stalled (the
target may still be reachable) or MAX_ITERS if it ran out of iterations; UNREACHABLE
is reported only when a target position lies outside a ball that contains its
link's position for every configuration within the limits
(:func:`rbx.kinematics.reach_ball` of the link's chain), so it is proven out of
reach; a target or start that is not finite is INVALID_INPUT, and so is a target
that is not a rigid transform (RᵀR = I and bottom row [0, 0, 0, 1] within
max(1e-6, 1000 ε), det R > 0): a concrete one raises ``ValueError`` naming its
batch index and what is wrong, a traced one (under ``jit``/``vmap``) gets the status.

The solution's derivative with respect to the target is defined by the
implicit-function theorem at T(q*) = T*: J_b(q*) dq = vee(T*⁻¹ dT*) (for several
links, the stacked rows of what each asks, weighted), solved in the least-squares,
minimum-norm sense over the joints that are not at a limit. That
equation holds only where the solve converged: for a target with any other status
the derivative of ``q`` is NaN, in forward and in reverse mode (whatever a loss does
with that target's ``q``), so that a gradient through a failed solve cannot pass
for a real one. To leave failed targets out of a gradient, stop the gradient of
their targets (``jnp.where(converged, T, jax.lax.stop_gradient(T))`` with the
status of a first solve) or drop them from the batch.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core import cholesky_solve, damped_step, eager_jit, held_at_bounds, lm_damping
from ..kinematics import IKResult, IKStatus, inverse_transform, log_se3, log_so3, reach_ball
from ..kinematics.internal import check_rigid_targets, is_rigid_transform
from . import _spatial as sp
from ._kinematics import (
    _jacobian_matrix,
    _link_pose_tuples,
    _pose_matrix,
    body_frames,
    host_link_poses,
    screw_axes,
)
from ._model import PRISMATIC, Robot, require_fixed_base

RobotIKResult = IKResult
"""The result of :func:`solve_ik`: :class:`rbx.kinematics.IKResult` (the one result type of
pose IK in rbx). ``error`` is the norm of the weighted stacked residual;
``position_error`` and ``rotation_error`` are per target (and per link for a
sequence of links); ``iterations`` counts the starts up to the returned one (all
starts when none converged), as if tried one after the other; a later start tried
side by side in an idle slot is not counted; ``start`` indexes the order tried (the
nearest table configurations first, then ``starts``). Statuses: CONVERGED,
MAX_ITERS, LOCAL_MINIMUM (stalled at a stationary point above tolerance),
UNREACHABLE (outside a link's reach ball, proven out of reach) or INVALID_INPUT (a
non-finite target or start, or, under ``jit``, a target that is not a rigid
transform)."""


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
    t = robot.topology
    R, p = t.home_rotation, t.home_position  # body poses at q = 0
    path = list(reversed(t.path[robot.link_body[link]]))  # base first
    b, off = robot.link_body[link], np.asarray(robot.link_offset[link])
    M = np.eye(4)
    M[:3, :3], M[:3, 3] = R[b] @ off[:3, :3], p[b] + R[b] @ off[:3, 3]
    if not path:  # a link welded to the base never moves
        return M[:3, 3], 0.0
    moving = np.asarray(path) - 1
    k, mult = t.coordinate[moving], t.multiplier[moving]
    with np.errstate(invalid="ignore"):  # 0 · inf of a zero multiplier
        ends = np.nan_to_num(
            mult[:, None] * np.stack([robot.limits.lower[k], robot.limits.upper[k]], 1)
        )
    centre, radius = reach_ball(  # in NumPy: NumPy inputs
        t.home_screw[moving], M, lower=ends.min(1), upper=ends.max(1)
    )
    return np.asarray(centre, float), float(radius)


def default_starts(robot: Robot, count: int, *, seed: int = 0, dtype=jnp.float64) -> jax.Array:
    """``count`` start configurations: the middle of the limits, then uniform within them.

    Unbounded coordinates are drawn in [−π, π]. Shape ``(count, n)``.
    """
    starts, lo, hi = _uniform_configurations(robot, count, seed)
    if count:
        starts[0] = 0.5 * (lo + hi)
    return jnp.asarray(starts, dtype)


def _uniform_configurations(robot: Robot, count: int, seed: int):
    """(``count`` configurations uniform within the limits, lower, upper) in NumPy float64."""
    lo = np.where(np.isfinite(robot.limits.lower), robot.limits.lower, -np.pi)
    hi = np.where(np.isfinite(robot.limits.upper), robot.limits.upper, np.pi)
    return np.random.default_rng(seed).uniform(lo, hi, (count, robot.n_q)), lo, hi


def _wrappable(robot: Robot) -> np.ndarray:
    """Coordinates whose limits span ≥ 2π and that turn only revolute joints by whole
    multiples: q_k ± 2π gives the same pose, so a step past a limit wraps instead of clipping."""
    lo, hi = robot.limits.lower, robot.limits.upper
    out = np.zeros(robot.n_q, bool)
    for k in range(robot.n_q):
        bodies = [b for b in robot.bodies[1:] if b.coordinate == k]
        out[k] = (
            np.isfinite(hi[k] - lo[k])
            and hi[k] - lo[k] >= 2 * np.pi
            and all(b.kind != PRISMATIC and float(b.multiplier).is_integer() for b in bodies)
        )
    return out


@functools.lru_cache(maxsize=64)
def _seed_table(robot: Robot, link: int, size: int, seed: int):
    """``size`` configurations uniform within the limits and their link poses (NumPy)."""
    q = _uniform_configurations(robot, size, seed)[0]
    return q, host_link_poses(robot, q)[:, link]


def workspace_length(robot: Robot, link) -> float:
    """ℓ [m]: half the RMS distance of the link's origin from its mean over configurations
    uniform within the limits (512 of them, seed 0); 1 for a link that never moves.

    :func:`solve_ik` weighs rotation errors [rad] by ℓ against position errors [m].
    """
    p = _seed_table(robot, robot.link_index(link), 512, 0)[1][:, :3, 3]
    spread = float(np.sqrt(np.mean(np.sum((p - p.mean(0)) ** 2, 1))))
    return 0.5 * spread if spread > 1e-9 else 1.0


def _pose_features(T, kind, ell, w):
    """The entries of link poses ``(…, 4, 4)`` compared by the start table:
    w (p, ℓR) for a pose, w p for a position, w ℓR for an orientation ``(…, 12 | 3 | 9)``."""
    p, R = T[..., :3, 3], ell * T[..., :3, :3].reshape(T.shape[:-2] + (9,))
    parts = {"pose": [p, R], "position": [p], "orientation": [R]}[kind]
    return w * jnp.concatenate(parts, -1)


def _nearest_starts(pb, targets, count, size, seed):
    """The ``count`` table configurations whose link poses are nearest each target
    ``(B, L, 4, 4)``, d = Σ_l w_l² (‖p_l − p_l*‖² + ℓ_l² ‖R_l − R_l*‖²_F) over what each
    link's target asks, shape ``(B, count, n)``."""
    robot, dtype = pb.robot, targets.dtype
    q = _seed_table(robot, pb.links[0], size, seed)[0]  # the same q for every link
    links = list(enumerate(zip(pb.links, pb.kinds, pb.lengths, strict=True)))
    feat = jnp.concatenate(
        [
            _pose_features(
                jnp.asarray(_seed_table(robot, x, size, seed)[1], dtype), k, ell, pb.weights[l]
            )
            for l, (x, k, ell) in links
        ],
        1,
    )
    norms, feat = jnp.sum(feat**2, 1), feat.T

    def picks(chunk):  # (c, L, 4, 4) → (c, count) table rows; chunks keep d in cache
        tf = jnp.concatenate(
            [_pose_features(chunk[:, l], k, ell, pb.weights[l]) for l, (_, k, ell) in links], 1
        )
        d = norms[None, :] - 2.0 * tf @ feat
        d = jnp.where(jnp.isnan(d), jnp.inf, d)
        cols, out = jnp.arange(d.shape[1]), []
        for _ in range(count):  # repeated argmin: lax.top_k is far slower on the CPU
            out.append(jnp.argmin(d, axis=1))
            d = jnp.where(cols[None, :] == out[-1][:, None], jnp.inf, d)
        return jnp.stack(out, 1)

    B, c = targets.shape[0], min(256, targets.shape[0])
    pad = -B % c
    padded = jnp.concatenate([targets, jnp.broadcast_to(targets[-1:], (pad,) + targets.shape[1:])])
    chunks = padded.reshape((-1, c) + targets.shape[1:])
    rows = jax.lax.map(picks, chunks).reshape(-1, count)[:B]
    return jnp.asarray(q, dtype)[rows]


# the LM damping factor μ past which a start has stalled
_MU_STALL = 1e8
# every _CHECK iterations a start must have cut ‖W r‖² by the factor _PROGRESS, or it has stalled
_CHECK, _PROGRESS = 6, 0.5
# up to this many joints the step's normal equations are solved by the unrolled L D Lᵀ
_UNROLL_MAX = 12


class _Slot(NamedTuple):
    """One start of one target being iterated: the live entry it works for, the start and
    the accepted iterate."""

    live: jax.Array  # index of the live entry (C: an empty slot)
    start: jax.Array  # index of the start in use
    k: jax.Array  # iterations of this start
    q: jax.Array  # accepted iterate (n,)
    r: jax.Array  # its residual (m,)
    J: jax.Array  # its Jacobian (m, n)
    dp: jax.Array  # its position errors (L,)
    dr: jax.Array  # its rotation errors (L,)
    lam: jax.Array
    checkpoint: jax.Array  # ‖r‖² at the last progress check
    candidate: jax.Array  # q to evaluate next (n,)
    fresh: jax.Array  # the candidate is a new start: accept it unconditionally
    posture: jax.Array  # the targets were met: now moving toward the posture
    jump: jax.Array  # the candidate follows a posture step: accept it unconditionally
    kp: jax.Array  # iterations toward the posture
    q_ok: jax.Array  # the last iterate that met the targets (n,)
    dp_ok: jax.Array  # its position errors (L,)
    dr_ok: jax.Array  # its rotation errors (L,)


class _Live(NamedTuple):
    """The targets being solved (one entry each, as many entries as slots)."""

    target: jax.Array  # target index (B: a free entry)
    next_start: jax.Array  # the next start to hand out
    converged: jax.Array  # the lowest start that converged (S: none yet)
    best_err: jax.Array  # the smallest dp + dr of a start that did not converge
    best_start: jax.Array  # its start (S: none)
    row: jax.Array  # (q, dp (L,), dr (L,), ‖r‖, stalled) of the start to return
    iterations: jax.Array  # (S,) iterations of each start that ended


class _Problem(NamedTuple):
    robot: Robot
    links: tuple  # link indices (L,)
    kinds: tuple  # "pose", "position" or "orientation" per link
    weights: jax.Array  # residual weight per link (L,)
    lo: jax.Array
    hi: jax.Array
    wrap: jax.Array
    lengths: tuple  # ℓ [m] per link: its rotation rows are scaled by it
    max_iters: int
    position_tol: float
    rotation_tol: float
    rest: jax.Array | None  # the posture q_rest (n,), or None
    rest_weight: jax.Array | None  # its weights (n,)
    posture_tol: float
    posture_iters: int


_ROWS = {"pose": 6, "position": 3, "orientation": 3}


def _residual(pb, q, targets):
    """(r ``(m,)``, J ``(m, n)`` with J ≈ −∂r/∂q, position errors ``(L,)`` [m], rotation
    errors ``(L,)`` [rad]) of the stacked link residuals (module docstring) at q for the
    targets ``(L, 4, 4)``."""
    robot, dtype = pb.robot, q.dtype
    R, p, axis = body_frames(robot, q)
    S = screw_axes(robot, p, axis, q)
    rs, Js, dps, drs = [], [], [], []
    for l, (link, kind) in enumerate(zip(pb.links, pb.kinds, strict=True)):
        T = _pose_matrix(*_link_pose_tuples(robot, R, p, link), dtype)
        Jb = sp.body_jacobian(
            _jacobian_matrix(robot, R, p, S, link, "space", dtype), T[:3, :3], T[:3, 3]
        )
        Tt, ell, w = targets[l], pb.lengths[l], pb.weights[l]
        dps.append(jnp.linalg.norm(T[:3, 3] - Tt[:3, 3]))
        if kind == "pose":
            r = log_se3(inverse_transform(T) @ Tt)
            W = jnp.concatenate([jnp.full(3, ell, dtype), jnp.ones(3, dtype)])
            rs.append(w * W * r), Js.append((w * W)[:, None] * Jb)
            drs.append(jnp.linalg.norm(r[:3]))
        elif kind == "position":  # r = p* − p, ṗ = R v_b: J = R J_b,v exactly
            rs.append(w * (Tt[:3, 3] - T[:3, 3])), Js.append(w * (T[:3, :3] @ Jb[3:]))
            drs.append(jnp.linalg.norm(log_so3(T[:3, :3].T @ Tt[:3, :3])))
        else:  # orientation: r = ℓ log(Rᵀ R*)
            omega = log_so3(T[:3, :3].T @ Tt[:3, :3])
            rs.append(w * ell * omega), Js.append(w * ell * Jb[:3])
            drs.append(jnp.linalg.norm(omega))
    return jnp.concatenate(rs), jnp.concatenate(Js), jnp.stack(dps), jnp.stack(drs)


def _fresh_slot(live, start, q0, m, L):
    """A slot set up to evaluate the start ``q0`` (start ``start`` of live entry ``live``)."""
    n, dtype = q0.shape[0], q0.dtype
    z = lambda *s: jnp.zeros(s, dtype)
    i0 = jnp.int32(0)
    return _Slot(
        live, start, i0, z(n), z(m), z(m, n), z(L), z(L), z(), z(), q0, jnp.bool_(True),
        jnp.bool_(False), jnp.bool_(False), i0, z(n), z(L), z(L),
    )  # fmt: skip


def _converged(pb, dp, dr):
    """Whether every link is within the tolerances of what its target asks."""
    ok = [
        ((dp[l] <= pb.position_tol) | (kind == "orientation"))
        & ((dr[l] <= pb.rotation_tol) | (kind == "position"))
        for l, kind in enumerate(pb.kinds)
    ]
    return jnp.all(jnp.stack(ok))


def _step(pb, slot, target):
    """One iteration of one slot (evaluate the candidate, accept or not, next candidate).

    Returns the slot and whether its start ended, converged or stalled."""
    n = slot.q.shape[0]
    rc, Jc, dpc, drc = _residual(pb, slot.candidate, target)
    accept = slot.fresh | slot.jump | (rc @ rc < slot.r @ slot.r)
    q, r, J, dp, dr = jax.tree_util.tree_map(
        lambda a, b: jnp.where(accept, a, b),
        (slot.candidate, rc, Jc, dpc, drc),
        (slot.q, slot.r, slot.J, slot.dp, slot.dr),
    )
    lam = lm_damping(slot.lam, accept, law="residual", fresh=slot.fresh | slot.jump)
    converged = _converged(pb, dp, dr)
    held = held_at_bounds(q, J.T @ r, pb.lo, pb.hi)
    q_new = q + damped_step(J, r, lam, law="residual", held=held, unroll=n <= _UNROLL_MAX)
    q_new = jnp.where(
        pb.wrap & (q_new > pb.hi),
        q_new - 2 * jnp.pi,
        jnp.where(pb.wrap & (q_new < pb.lo), q_new + 2 * jnp.pi, q_new),
    )
    q_new = jnp.clip(q_new, pb.lo, pb.hi)
    k = jnp.where(slot.fresh, 0, slot.k + 1)
    e2 = r @ r
    check = k % _CHECK == 0
    slow = check & (k > 0) & (e2 > _PROGRESS * slot.checkpoint)
    stalled = (lam > _MU_STALL) | ~(jnp.max(jnp.abs(q_new - q)) >= 1e-15) | slow
    end = converged | stalled | (k >= pb.max_iters)
    new = _Slot(
        slot.live, slot.start, k, q, r, J, dp, dr, lam,
        jnp.where(check, e2, slot.checkpoint), q_new, jnp.bool_(False),
        slot.posture, jnp.bool_(False), slot.kp, slot.q_ok, slot.dp_ok, slot.dr_ok,
    )  # fmt: skip
    if pb.rest is None:
        return new, end, converged, stalled & ~converged
    return _posture_step(pb, slot, new, converged, stalled, lam > _MU_STALL, end)


def _posture_projection(pb, q, r, J):
    """The posture iteration's step δ = (J_FᵀJ_F + ε𝟙)⁻¹ (J_Fᵀ r + ε g_F), g = W (q_rest − q),
    ε = 10⁻⁹ tr(J_FᵀJ_F)/n + 10⁻¹²: the Gauss–Newton correction of the targets plus
    ε(J_FᵀJ_F + ε𝟙)⁻¹ g, the posture gradient projected onto the null space of J_F (a
    factor ε/(σ² + ε) on each singular direction of J_F). F: the joints not held at a
    limit that g pushes outward. Returns (δ, ε(J_FᵀJ_F + ε𝟙)⁻¹ g_F)."""
    n = q.shape[0]
    g = pb.rest_weight * (pb.rest - q)
    free = ~held_at_bounds(q, g, pb.lo, pb.hi)
    Jf = J * free[None, :]
    A = Jf.T @ Jf
    eps = 1e-9 * jnp.trace(A) / n + 1e-12
    A = A + eps * jnp.eye(n, dtype=A.dtype)
    null = eps * cholesky_solve(A, g * free)
    return cholesky_solve(A, Jf.T @ r) + null, null


_POSTURE_STEP_MAX = 0.1  # [rad or m]: the largest posture step per joint


def _posture_step(pb, slot, new, converged, stalled, damped_out, end):
    """The slot after one iteration with a posture (see :func:`solve_ik`).

    Until the targets are met, the LM iteration of :func:`_step`. Then, from each
    iterate that meets them, a posture step (the null-space part of
    :func:`_posture_projection`, scaled to at most ``_POSTURE_STEP_MAX`` per joint, plus
    the Gauss–Newton correction), its result accepted unconditionally, then LM
    iterations until the targets are met again. An iterate that meets the targets with
    a lower posture cost Σ W (q − q_rest)² than the last one kept is kept; the start
    ends when the targets are met with a posture step ≤ ``posture_tol``, after
    ``posture_iters`` such iterations, or when the LM cannot meet the targets again
    after a posture step (μ beyond its stall value); it returns the iterate kept."""
    phase = slot.posture | converged
    cost = lambda q: jnp.sum(pb.rest_weight * (q - pb.rest) ** 2)  # noqa: E731
    better = converged & (~slot.posture | (cost(new.q) <= cost(slot.q_ok)))
    keep = lambda a, b: jnp.where(better, a, b)  # noqa: E731
    q_ok, dp_ok, dr_ok = keep(new.q, slot.q_ok), keep(new.dp, slot.dp_ok), keep(new.dr, slot.dr_ok)
    delta, null = _posture_projection(pb, new.q, new.r, new.J)
    size = jnp.max(jnp.abs(null))
    scaled = null * jnp.minimum(1.0, _POSTURE_STEP_MAX / jnp.maximum(size, 1e-300))
    kp = jnp.where(slot.posture, slot.kp + 1, 0)
    settled = converged & (size <= pb.posture_tol)
    lost = slot.posture & ~converged & damped_out
    done = phase & (settled | (kp >= pb.posture_iters) | lost)
    end = jnp.where(phase, done, end)
    jump = phase & converged
    candidate = jnp.where(
        jump, jnp.clip(new.q + delta - null + scaled, pb.lo, pb.hi), new.candidate
    )
    out = new._replace(
        candidate=candidate, posture=phase, jump=jump, kp=kp, q_ok=q_ok, dp_ok=dp_ok,
        dr_ok=dr_ok,
    )  # fmt: skip
    # a start that ends after meeting the targets returns the iterate kept
    fin = phase & end
    out = out._replace(
        q=jnp.where(fin, q_ok, out.q),
        dp=jnp.where(fin, dp_ok, out.dp),
        dr=jnp.where(fin, dr_ok, out.dr),
    )
    return out, end, phase, stalled & ~phase


def _select(mask, a, b):
    return jax.tree_util.tree_map(
        lambda x, y: jnp.where(jnp.reshape(mask, mask.shape + (1,) * (x.ndim - 1)), x, y), a, b
    )


def _first(mask, size):
    """Indices of the first ``size`` True entries of ``mask`` (padded with len(mask)), and
    how many there are (at most ``size``)."""
    idx = jnp.nonzero(mask, size=size, fill_value=mask.shape[0])[0].astype(jnp.int32)
    return idx, jnp.minimum(jnp.sum(mask), size).astype(jnp.int32)


def _run_slots(pb, targets, start_of, n_starts, slots):
    """Solve every target through ``slots`` slots (see the module docstring).

    Each slot iterates one start of one target. A target's starts are handed out in
    order; the target ends when a start has converged and every lower start has ended
    (it returns the lowest start that converged), or when every start has ended (it
    returns the one with the smallest error, the lowest start on a tie). So its result
    is that of trying its starts one after the other, whatever the scheduling: a slot
    whose start ended continues its target with the next start; free slots take new
    targets from the queue and, once it is empty, the next starts of targets still
    being solved (side by side; a start above one that converged is dropped). The
    iterations reported are those of the starts up to the returned one (all starts
    when none converged), as if tried one after the other.

    Returns the per-target best q, dp, dr, ‖r‖, start, stalled flag, converged flag
    and iteration count."""
    B, n, S = targets.shape[0], pb.lo.shape[0], n_starts
    L = len(pb.links)
    m = sum(_ROWS[k] for k in pb.kinds)
    C = min(slots, B)
    dtype = targets.dtype
    i32 = lambda x: jnp.asarray(x, jnp.int32)
    ar = jnp.arange(C, dtype=jnp.int32)
    vstep = jax.vmap(lambda s, T: _step(pb, s, T))
    vfresh = jax.vmap(lambda live, t, s: _fresh_slot(live, s, start_of(t, s), m, L))
    # one row per target: (q, dp (L,), dr (L,), ‖r‖, stalled, start, converged, iterations)
    out = jnp.zeros((B, n + 2 * L + 5), dtype)

    def assign(sl, lv, nxt):
        """Free slots take: (A) the next start of a live target with no slot running,
        (B) new targets from the queue, (C) once it is empty, further starts of live
        targets, side by side."""
        free = sl.live >= C
        rank = i32(jnp.cumsum(free) - 1)
        limit = jnp.minimum(lv.converged, S)
        running = jnp.zeros(C, jnp.int32).at[jnp.where(free, C, sl.live)].add(1, mode="drop")
        # (A)
        want, m1 = _first((lv.target < B) & (lv.next_start < limit) & (running == 0), C)
        a = free & (rank < m1)
        a_live = want[jnp.clip(rank, 0, C - 1)]
        # (B)
        empty, m_empty = _first(lv.target >= B, C)
        r2 = rank - m1
        b = free & (r2 >= 0) & (r2 < m_empty) & (nxt + r2 < B)
        b_live = empty[jnp.clip(r2, 0, C - 1)]
        count_b = i32(jnp.sum(b))
        new_target = jnp.where(b, nxt + r2, B)
        lv = lv._replace(
            target=lv.target.at[jnp.where(b, b_live, C)].set(new_target, mode="drop"),
            next_start=lv.next_start.at[jnp.where(b, b_live, C)].set(0, mode="drop"),
        )
        nxt = nxt + count_b
        live = jnp.where(a, a_live, jnp.where(b, b_live, C))
        start = jnp.where(a | b, lv.next_start[jnp.clip(live, 0, C - 1)], 0)
        lv = lv._replace(next_start=lv.next_start.at[live].add(1, mode="drop"))
        # (C)
        limit = jnp.minimum(lv.converged, S)
        spec, m3 = _first((lv.target < B) & (lv.next_start < limit), C)
        r3 = r2 - count_b
        c_live = spec[jnp.clip(r3 % jnp.maximum(m3, 1), 0, C - 1)]
        c_start = lv.next_start[jnp.clip(c_live, 0, C - 1)] + r3 // jnp.maximum(m3, 1)
        c = free & ~a & ~b & (r3 >= 0) & (m3 > 0) & (nxt >= B)
        c = c & (c_start < limit[jnp.clip(c_live, 0, C - 1)])
        lv = lv._replace(
            next_start=lv.next_start.at[jnp.where(c, c_live, C)].max(c_start + 1, mode="drop")
        )
        live = jnp.where(c, c_live, live)
        start = jnp.where(c, c_start, start)
        took = a | b | c
        t = lv.target[jnp.clip(live, 0, C - 1)]
        loaded = vfresh(i32(jnp.where(took, live, C)), jnp.minimum(t, B - 1), start)
        return _select(took, loaded, sl), lv, nxt

    def advance(carry):
        sl, lv, nxt, out = carry
        active = sl.live < C
        li = jnp.clip(sl.live, 0, C - 1)
        new, end, conv, stalled = vstep(sl, targets[jnp.minimum(lv.target[li], B - 1)])
        sl = _select(active, new, sl)
        end, conv = active & end, active & end & conv
        ended = jnp.where(end, sl.live, C)
        iters = lv.iterations.at[ended, sl.start].set(sl.k + 1, mode="drop")
        # a converged start: the lowest one wins
        conv_new = lv.converged.at[jnp.where(conv, sl.live, C)].min(sl.start, mode="drop")
        win_c = conv & (sl.start == conv_new[li]) & (sl.start < lv.converged[li])
        # a start that did not converge: the smallest error wins, then the lowest start
        err = jnp.sum(sl.dp, 1) + jnp.sum(sl.dr, 1)
        nc = end & ~conv
        be, bs = lv.best_err[li], lv.best_start[li]
        beats = nc & ((err < be) | ((err == be) & (sl.start < bs)))
        be_new = lv.best_err.at[jnp.where(beats, sl.live, C)].min(err, mode="drop")
        tie = beats & (err == be_new[li])
        bs_base = jnp.where(be_new < lv.best_err, S, lv.best_start)
        bs_new = bs_base.at[jnp.where(tie, sl.live, C)].min(sl.start, mode="drop")
        win_n = tie & (sl.start == bs_new[li]) & (conv_new[li] >= S)
        norm = jnp.linalg.norm(sl.r, axis=1)
        row = jnp.concatenate([sl.q, sl.dp, sl.dr, jnp.stack([norm, stalled.astype(dtype)], 1)], 1)
        rows = lv.row.at[jnp.where(win_c | win_n, sl.live, C)].set(row, mode="drop")
        # slots whose start ended, or that run a start above one that converged, are freed
        running = active & ~end & (sl.start < conv_new[li])
        sl = sl._replace(live=jnp.where(running, sl.live, C).astype(jnp.int32))
        rl = jnp.where(running, sl.live, C)
        low = jnp.full(C, S, jnp.int32).at[rl].min(sl.start, mode="drop")
        count = jnp.zeros(C, jnp.int32).at[rl].add(1, mode="drop")
        finished = (lv.target < B) & (
            ((conv_new < S) & (low > conv_new)) | ((lv.next_start >= S) & (count == 0))
        )
        converged = conv_new < S
        start = jnp.where(converged, conv_new, jnp.where(bs_new < S, bs_new, 0))
        used = jnp.sum(
            jnp.where(~converged[:, None] | (jnp.arange(S) <= start[:, None]), iters, 0), 1
        )
        extra = jnp.stack([start, converged, used], 1).astype(dtype)
        res = jnp.concatenate([rows, extra], 1)
        out = out.at[jnp.where(finished, lv.target, B)].set(res, mode="drop")
        lv = _select(
            finished, blank, _Live(lv.target, lv.next_start, conv_new, be_new, bs_new, rows, iters)
        )
        sl, lv, nxt = assign(sl, lv, nxt)
        return sl, lv, nxt, out

    blank = _Live(
        jnp.full(C, B, jnp.int32), jnp.zeros(C, jnp.int32), jnp.full(C, S, jnp.int32),
        jnp.full(C, jnp.inf, dtype), jnp.full(C, S, jnp.int32),
        jnp.zeros((C, n + 2 * L + 2), dtype), jnp.zeros((C, S), jnp.int32),
    )  # fmt: skip
    empty = jax.vmap(lambda i: _fresh_slot(C, jnp.int32(0), jnp.zeros(n, dtype), m, L))(ar)
    sl, lv, nxt = assign(empty, blank, jnp.int32(0))
    out = jax.lax.while_loop(lambda c: jnp.any(c[0].live < C), advance, (sl, lv, nxt, out))[3]
    q, dp, dr = out[:, :n], out[:, n : n + L], out[:, n + L : n + 2 * L]
    norm, stalled, start, converged, iterations = out[:, n + 2 * L :].T
    as_int = lambda x: jnp.round(x).astype(jnp.int32)
    return q, dp, dr, norm, as_int(start), stalled > 0.5, converged > 0.5, as_int(iterations)


def _solve_batch(pb, targets, nearest_q, shared, slots):
    """Multi-start LM for a batch of targets ``(B, L, 4, 4)``; starts: ``nearest_q``
    ``(B, K, n)`` per target, then ``shared`` ``(S, n)``."""
    B = targets.shape[0]
    K, S = nearest_q.shape[1], shared.shape[0]

    def start_of(i, s):
        i = jnp.minimum(i, B - 1)
        if K == 0:
            q = shared[jnp.clip(s, 0, S - 1)]
        elif S == 0:
            q = nearest_q[i, jnp.clip(s, 0, K - 1)]
        else:
            q = jnp.where(
                s < K, nearest_q[i, jnp.clip(s, 0, K - 1)], shared[jnp.clip(s - K, 0, S - 1)]
            )
        return q

    q, dp, dr, norm, start, stalled, converged, iterations = _run_slots(
        pb, targets, start_of, K + S, slots
    )
    out_of_reach = jnp.zeros(targets.shape[0], bool)
    for l, (link, kind) in enumerate(zip(pb.links, pb.kinds, strict=True)):
        if kind == "orientation":
            continue
        centre, radius = link_reach_ball(pb.robot, link)
        gap = jnp.linalg.norm(targets[:, l, :3, 3] - jnp.asarray(centre, targets.dtype), axis=1)
        out_of_reach = out_of_reach | (gap > radius + pb.position_tol)
    finite = jnp.all(jnp.isfinite(targets), axis=(1, 2, 3)) & jnp.all(jnp.isfinite(q), axis=1)
    finite = finite & jnp.all(is_rigid_transform(targets), axis=1)
    status = jnp.where(
        converged,
        IKStatus.CONVERGED,
        jnp.where(
            out_of_reach,
            IKStatus.UNREACHABLE,
            jnp.where(stalled, IKStatus.LOCAL_MINIMUM, IKStatus.MAX_ITERS),
        ),
    )
    status = jnp.where(finite, status, IKStatus.INVALID_INPUT).astype(jnp.int32)
    return IKResult(q, status, norm, iterations, dp, dr, start)


KINDS = ("pose", "position", "orientation")


def solve_ik(
    robot: Robot,
    target,
    link,
    *,
    kind="pose",
    weights=None,
    posture=None,
    posture_weight=1.0,
    posture_tol: float = 1e-8,
    posture_iters: int = 50,
    starts=None,
    n_starts: int = 63,
    nearest: int | None = None,
    table_size: int = 1024,
    max_iters: int = 30,
    position_tol: float = 1e-10,
    rotation_tol: float = 1e-10,
    slots: int = 128,
    seed: int = 0,
) -> RobotIKResult:
    """Joint coordinates that put ``link`` at ``target`` (see module docstring).

    Args:
        target: T* ∈ SE(3), shape ``(4, 4)``, or a batch ``(B, 4, 4)``; with several
            links, one per link: ``(L, 4, 4)`` or ``(B, L, 4, 4)``. RᵀR = I and bottom
            row [0, 0, 0, 1] within max(1e-6, 1000 ε), det R = +1 (a position target
            reads only T*[:3, 3], an orientation target only T*[:3, :3]).
        link: link name or index, or a sequence of L of them (solved together).
        kind: what each link's target asks: ``"pose"``, ``"position"`` or
            ``"orientation"``; one for all links or a sequence of L.
        weights: a positive weight per link (default 1 each) multiplying its residual
            rows (a link's share of the cost ∝ weight²): where the targets cannot all
            be met, the better-weighted ones are met more closely. Traced (new
            weights do not compile again).
        posture: q_rest ``(n,)``: of the configurations that meet the targets, move to
            one nearest q_rest (a redundant arm's null space): after a start has met
            the targets it iterates δ = (J_FᵀJ_F + ε𝟙)⁻¹(J_Fᵀr + ε W(q_rest − q)), the
            targets' Gauss–Newton correction plus the posture gradient projected on
            the null space of J (ε = 10⁻⁹ tr(JᵀJ)/n + 10⁻¹²), until the targets are met
            with |δ| ≤ ``posture_tol`` [rad or m] or ``posture_iters`` have run, and
            returns its last iterate that met the targets (a local optimum of the
            posture within the start's branch of solutions). q_rest is the first start
            (then the shared ``starts``; ``nearest`` defaults to 0).
        posture_weight: W, a scalar or ``(n,)`` of non-negative weights per joint.
        starts: shared start configurations ``(S, n)``, tried after the nearest table
            configurations (default :func:`default_starts` with ``n_starts`` and ``seed``).
        nearest: how many of the table configurations nearest each target are tried
            first (default 1, or 0 when ``starts`` or ``posture`` is given).
        table_size: configurations in the table (drawn once per robot, cached).
        max_iters: iteration cap per start.
        position_tol, rotation_tol: convergence tolerances [m], [rad].
        slots: starts iterated side by side in a batch (a throughput setting; the
            result does not depend on it).

    Returns:
        :class:`RobotIKResult` (fields with a leading batch axis for a batch of
        targets; ``position_error`` and ``rotation_error`` with a trailing link axis
        for a sequence of links). Differentiable with respect to ``target`` (implicit
        function theorem at the solution): ``jax.jacfwd(lambda T: solve_ik(...).q)``;
        the derivative is NaN for every target whose status is not CONVERGED.

    Raises:
        ValueError: a bad shape, kind, weight or option, or a concrete finite target
            that is not a rigid transform (naming its batch index and what is wrong).
    """
    require_fixed_base(robot, "rbx.robots.solve_ik")
    several = isinstance(link, (list, tuple))
    links = tuple(robot.link_index(x) for x in (link if several else [link]))
    L = len(links)
    if L == 0:
        raise ValueError("link: give at least one link")
    kinds = tuple(kind) if isinstance(kind, (list, tuple)) else (kind,) * L
    if len(kinds) != L or any(k not in KINDS for k in kinds):
        raise ValueError(
            f"kind must be one of {', '.join(KINDS)} or a sequence of {L} of them, got {kind!r}"
        )
    w = jnp.ones(L) if weights is None else jnp.asarray(weights).reshape(-1)
    bad = w.shape != (L,)
    if not bad and not isinstance(w, jax.core.Tracer):  # a traced weight is not checked
        bad = not np.all(np.isfinite(np.asarray(w)) & (np.asarray(w) > 0))
    if bad:
        raise ValueError(f"weights must be {L} positive finite numbers, got {weights!r}")
    target = jnp.asarray(target)
    link_axis = 1 if several else 0
    if target.shape[-2:] != (4, 4) or target.ndim - link_axis not in (2, 3):
        want = "(L, 4, 4) or (B, L, 4, 4)" if several else "(4, 4) or (B, 4, 4)"
        raise ValueError(f"target must have shape {want}, got {target.shape}")
    if several and target.shape[-3] != L:
        raise ValueError(f"target has {target.shape[-3]} poses for {L} links: {target.shape}")
    if not jnp.issubdtype(target.dtype, jnp.floating):
        target = target.astype(jnp.result_type(float))
    single = target.ndim - link_axis == 2
    T = target if several else target[..., None, :, :]
    T = T[None] if single else T
    for l in range(L):
        name = f"target[..., {l}, :, :]" if several else "target"
        check_rigid_targets("solve_ik", name, T[0, l] if single else T[:, l])
    if nearest is None:
        nearest = 1 if starts is None and posture is None else 0
    for name, value, low in (
        ("n_starts", n_starts, 0), ("nearest", nearest, 0), ("table_size", table_size, 1),
        ("max_iters", max_iters, 1), ("slots", slots, 1), ("posture_iters", posture_iters, 1),
    ):  # fmt: skip
        if not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    if nearest > table_size:
        raise ValueError(f"nearest must be <= table_size ({table_size}), got {nearest}")
    if starts is None:
        starts = default_starts(robot, n_starts, seed=seed, dtype=target.dtype)
    starts = jnp.asarray(starts, target.dtype).reshape(-1, robot.n_q)
    rest = rest_weight = None
    if posture is not None:
        rest = jnp.asarray(posture, target.dtype)
        if rest.shape != (robot.n_q,):
            raise ValueError(f"posture must have shape ({robot.n_q},), got {rest.shape}")
        rest_weight = jnp.broadcast_to(jnp.asarray(posture_weight, target.dtype), rest.shape)
        concrete = not isinstance(rest_weight, jax.core.Tracer)
        if concrete and not np.all(np.isfinite(rest_weight) & (np.asarray(rest_weight) >= 0)):
            raise ValueError(f"posture_weight must be >= 0 and finite, got {posture_weight!r}")
        lo, hi = robot.limits.lower, robot.limits.upper
        starts = jnp.concatenate([jnp.clip(rest, lo, hi)[None], starts])
    if not (isinstance(posture_tol, (int, float)) and posture_tol > 0):
        raise ValueError(f"posture_tol must be a number > 0, got {posture_tol!r}")
    if nearest + starts.shape[0] == 0:
        raise ValueError("no starts: give starts, n_starts >= 1 or nearest >= 1")
    res = _solve(
        robot,
        T,
        starts,
        rest,
        rest_weight,
        jnp.asarray(w, target.dtype),
        links=links,
        kinds=kinds,
        nearest=int(nearest),
        table_size=int(table_size),
        seed=int(seed),
        max_iters=int(max_iters),
        position_tol=float(position_tol),
        rotation_tol=float(rotation_tol),
        slots=int(slots),
        posture_tol=float(posture_tol),
        posture_iters=int(posture_iters),
    )
    if not several:
        res = res._replace(
            position_error=res.position_error[:, 0], rotation_error=res.rotation_error[:, 0]
        )
    return jax.tree_util.tree_map(lambda x: x[0], res) if single else res


@eager_jit(
    static_argnames=(
        "links", "kinds", "nearest", "table_size", "seed", "max_iters",
        "position_tol", "rotation_tol", "slots", "posture_tol", "posture_iters",
    )
)  # fmt: skip
def _solve(
    robot,
    T,
    starts,
    rest,
    rest_weight,
    weights,
    *,
    links,
    kinds,
    nearest,
    table_size,
    seed,
    max_iters,
    position_tol,
    rotation_tol,
    slots,
    posture_tol,
    posture_iters,
):
    """:func:`solve_ik` of a batch ``(B, L, 4, 4)`` after its checks: one executable per
    robot, links, kinds, options, batch size and dtype."""
    pb = _Problem(
        robot,
        links,
        kinds,
        weights,
        jnp.asarray(robot.limits.lower, T.dtype),
        jnp.asarray(robot.limits.upper, T.dtype),
        jnp.asarray(_wrappable(robot)),
        tuple(workspace_length(robot, x) for x in links),
        max_iters,
        position_tol,
        rotation_tol,
        rest,
        rest_weight,
        posture_tol,
        posture_iters,
    )
    return _differentiable_solve(pb, starts, (nearest, table_size, seed + 7919), slots, T)


def _differentiable_solve(pb, starts, table, slots, targets):
    """The batch solve with the implicit derivative (module docstring) as a custom JVP.

    The arrays of ``pb`` and the starts are arguments, not closure values: under
    ``jit`` they are traced, and a rule closing over them would leak those tracers
    into a derivative taken after tracing (``jax.jvp`` of a jitted solve)."""
    count, size, seed = table

    @jax.custom_jvp
    def q_of(T, arrays):
        lo, hi, wrap, shared, rest, rest_weight, weights = arrays
        p = pb._replace(
            lo=lo, hi=hi, wrap=wrap, rest=rest, rest_weight=rest_weight, weights=weights
        )
        if count:
            near = _nearest_starts(p, T, count, size, seed)
        else:
            near = jnp.zeros((T.shape[0], 0, lo.shape[0]), T.dtype)
        return _solve_batch(p, T, near, shared, slots)

    @q_of.defjvp
    def q_of_jvp(primals, tangents):
        (T, arrays), (dT, _) = primals, tangents
        lo, hi, wrap, _, rest, rest_weight, weights = arrays
        p = pb._replace(
            lo=lo, hi=hi, wrap=wrap, rest=rest, rest_weight=rest_weight, weights=weights
        )
        res = q_of(T, arrays)

        def dq_of(q, T, dT):
            # at T(q) = T*: J dq = d(target rows), per link (J of the stacked residual)
            _, J, _, _ = _residual(p, q, T)
            rhs = []
            for l, kind in enumerate(p.kinds):
                w, ell = p.weights[l], p.lengths[l]
                twist = _vee_body(inverse_transform(T[l]) @ dT[l])
                if kind == "pose":
                    W = jnp.concatenate([jnp.full(3, ell, q.dtype), jnp.ones(3, q.dtype)])
                    rhs.append(w * W * twist)
                elif kind == "position":
                    rhs.append(w * dT[l, :3, 3])
                else:
                    rhs.append(w * ell * twist[:3])
            free = (q > lo + 1e-9) & (q < hi - 1e-9)
            rhs = jnp.concatenate(rhs)
            if p.rest is not None:
                # and the posture's stationarity N(q) = ε(JᵀJ + ε𝟙)⁻¹ W (q_rest − q) = 0,
                # which does not depend on T*: ∂N/∂q dq = 0
                def null(q_):
                    r_, J_, _, _ = _residual(p, q_, T)
                    return _posture_projection(p, q_, r_, J_)[1]

                J = jnp.concatenate([J, jax.jacfwd(null)(q)])
                rhs = jnp.concatenate([rhs, jnp.zeros(q.shape, q.dtype)])
            return jnp.linalg.pinv(J * free[None, :]) @ rhs

        zeros = jax.tree_util.tree_map(
            lambda x: (
                jnp.zeros_like(x)
                if jnp.issubdtype(x.dtype, jnp.floating)
                else np.zeros(x.shape, jax.dtypes.float0)
            ),
            res,
        )
        # T(q) = T* holds only where the solve converged: elsewhere the derivative is NaN
        # (a factor, so the tangent stays linear in dT and reverse mode transposes it)
        ok = (res.status == IKStatus.CONVERGED)[:, None]
        mask = jnp.where(ok, 1.0, jnp.nan).astype(res.q.dtype)
        return res, zeros._replace(q=mask * jax.vmap(dq_of)(res.q, T, dT))

    arrays = (pb.lo, pb.hi, pb.wrap, starts, pb.rest, pb.rest_weight, pb.weights)
    return q_of(targets, arrays)


def _vee_body(X):
    """(ω, v) of a 4×4 matrix T⁻¹ dT (ω from its skew part)."""
    W = 0.5 * (X[:3, :3] - X[:3, :3].T)
    return jnp.stack([W[2, 1], W[0, 2], W[1, 0], X[0, 3], X[1, 3], X[2, 3]])
