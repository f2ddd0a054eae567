"""Pose IK for any :class:`Robot`: batched, multi-start, joint limits, implicit derivative.

For a target pose T* of a link, each start runs Levenberg–Marquardt on the
weighted body-frame pose error

    r(q) = W log(T(q)⁻¹ T*) ∈ ℝ⁶  (rows (ω, v)),  W = diag(ℓ, ℓ, ℓ, 1, 1, 1),
    step  Δq = (J̃ᵀ J̃ + λ 𝟙)⁻¹ J̃ᵀ r,  J̃ = W J_b

(J_b the link's body Jacobian; ℓ [m] the link's workspace length,
:func:`workspace_length`, so a radian of rotation error weighs as much as ℓ metres
of position error). A step is accepted only if ‖r‖ decreases; λ shrinks
threefold after a success and grows fourfold after a failure. After a step, a
coordinate whose limits span at least 2π and that turns revolute joints only (by
whole multiples) wraps by ∓2π when it leaves them (the same pose); every other one
is clipped to its limits. Joints at a limit that the gradient J̃ᵀr pushes outward
are held for that step (their columns dropped, an active set), so clipping them
does not spoil the step of the others. The damping λ makes every step the
regularised least-squares one, so redundant arms (n > 6) need no special case.
Convergence is judged on the pose itself: ‖p(q) − p*‖ ≤ ``position_tol`` [m]
and the rotation angle of R(q)ᵀR* ≤ ``rotation_tol`` [rad].

Starts are tried in turn until one converges. A start ends after ``max_iters``
iterations or when it stalls: λ beyond 1e8, a step that no longer moves q, or less
than a halving of ‖r‖² over 6 iterations (the mark of a start stuck at a joint
limit, where most failed starts end). The order: first the ``nearest``
configurations of a table of random ones within the limits (``table_size``, drawn
once per robot and link) whose link poses are nearest the target in
d = ‖p − p*‖² + ℓ² ‖R − R*‖²_F, then the shared ``starts`` (by default the middle
of the limits, then uniform within them).

A batch of targets runs in one ``lax.while_loop`` over a fixed number of slots
(``slots``): a slot whose target is done takes the next target from the queue, so
the cost is the sum of the iterations the targets need, not the batch size times
the slowest one. The result of a target does not depend on the batch it was
solved in, nor on ``slots`` (alone, up to rounding: scalar code).

``status`` says honestly how it ended (``IKStatus``): if no start converged, the
start with the smallest error is returned, as a LOCAL_MINIMUM if it stalled (the
target may still be reachable) or MAX_ITERS if it ran out of iterations; UNREACHABLE
is reported only when the target position lies outside a ball that contains the
link's position for every configuration within the limits
(:func:`rbx.kinematics.reach_ball` of the link's chain), so it is proven out of
reach; a target or start that is not finite is INVALID_INPUT, and so is a target
that is not a rigid transform (RᵀR = I and bottom row [0, 0, 0, 1] within
max(1e-6, 1000 ε), det R > 0): a concrete one raises ``ValueError`` naming its
batch index and what is wrong, a traced one (under ``jit``/``vmap``) gets the status.

The solution's derivative with respect to the target is defined by the
implicit-function theorem at T(q*) = T*: J_b(q*) dq = vee(T*⁻¹ dT*), solved in the
least-squares, minimum-norm sense over the joints that are not at a limit. That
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

from ..core import eager_jit
from ..core.internal import ldl_solve_scalars
from ..kinematics import IKStatus, inverse_transform, log_se3, reach_ball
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


class RobotIKResult(NamedTuple):
    """Outcome of :func:`solve_ik` for one target (batch with ``jax.vmap`` or pass many targets).

    Attributes:
        q: joint coordinates, shape ``(n,)``.
        status: :class:`rbx.kinematics.IKStatus` (int32): CONVERGED, MAX_ITERS,
            LOCAL_MINIMUM (stalled at a stationary point above tolerance),
            UNREACHABLE (outside the link's reach ball, proven out of reach) or
            INVALID_INPUT (a non-finite target or start, or, under ``jit``, a target
            that is not a rigid transform).
        position_error: ‖p(q) − p*‖ [m].
        rotation_error: rotation angle of R(q)ᵀ R* [rad].
        iterations: iterations used over all starts tried.
        start: index of the returned start in the order tried (the nearest table
            configurations first, then ``starts``).
    """

    q: jax.Array
    status: jax.Array
    position_error: jax.Array
    rotation_error: jax.Array
    iterations: jax.Array
    start: jax.Array


def _pose_and_jacobian(robot, q, link):
    R, p, axis = body_frames(robot, q)
    S = screw_axes(robot, p, axis, q)
    T = _pose_matrix(*_link_pose_tuples(robot, R, p, link), q.dtype)
    J = _jacobian_matrix(robot, R, p, S, link, "space", q.dtype)
    return T, sp.body_jacobian(J, T[:3, :3], T[:3, 3])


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


def _nearest_starts(robot, link, targets, count, size, seed):
    """The ``count`` table configurations whose link poses are nearest each target,
    d = ‖p − p*‖² + ℓ² ‖R − R*‖²_F, shape ``(B, count, n)``."""
    q, T = _seed_table(robot, link, size, seed)
    w = workspace_length(robot, link) ** 2
    dtype = targets.dtype
    feat = np.concatenate([T[:, :3, 3], np.sqrt(w) * T[:, :3, :3].reshape(-1, 9)], 1)
    norms, feat = jnp.asarray(np.sum(feat**2, 1), dtype), jnp.asarray(feat.T, dtype)

    def picks(chunk):  # (c, 4, 4) → (c, count) table rows; chunks keep d in cache
        tf = jnp.concatenate([chunk[:, :3, 3], np.sqrt(w) * chunk[:, :3, :3].reshape(-1, 9)], 1)
        d = norms[None, :] - 2.0 * tf @ feat
        d = jnp.where(jnp.isnan(d), jnp.inf, d)
        cols, out = jnp.arange(d.shape[1]), []
        for _ in range(count):  # repeated argmin: lax.top_k is far slower on the CPU
            out.append(jnp.argmin(d, axis=1))
            d = jnp.where(cols[None, :] == out[-1][:, None], jnp.inf, d)
        return jnp.stack(out, 1)

    B, c = targets.shape[0], min(256, targets.shape[0])
    pad = -B % c
    padded = jnp.concatenate([targets, jnp.broadcast_to(targets[-1:], (pad, 4, 4))])
    rows = jax.lax.map(picks, padded.reshape(-1, c, 4, 4)).reshape(-1, count)[:B]
    return jnp.asarray(q, dtype)[rows]


# LM damping: first value, floor, and the value past which a start has stalled
_LAMBDA0, _LAMBDA_MIN, _LAMBDA_MAX = 1e-3, 1e-12, 1e8
# every _CHECK iterations a start must have cut ‖W r‖² by the factor _PROGRESS, or it has stalled
_CHECK, _PROGRESS = 6, 0.5


def _spd_solve(A, b):
    """A x = b for the small SPD normal matrix of a step (unrolled L D Lᵀ)."""
    n = b.shape[0]
    return jnp.stack(ldl_solve_scalars([[A[i, j] for j in range(n)] for i in range(n)], list(b)))


class _Slot(NamedTuple):
    """One target being solved: its index, the start in use and the accepted iterate."""

    index: jax.Array  # target index (B: an empty slot)
    start: jax.Array  # index of the start in use
    k: jax.Array  # iterations of this start
    iterations: jax.Array  # iterations over all starts
    q: jax.Array  # accepted iterate (n,)
    r: jax.Array  # its residual (6,)
    J: jax.Array  # its body Jacobian (6, n)
    dp: jax.Array
    lam: jax.Array
    checkpoint: jax.Array  # ‖r‖² at the last progress check
    candidate: jax.Array  # q to evaluate next (n,)
    fresh: jax.Array  # the candidate is a new start: accept it unconditionally
    best_q: jax.Array
    best_dp: jax.Array
    best_dr: jax.Array
    best_start: jax.Array
    best_stalled: jax.Array
    converged: jax.Array
    done: jax.Array


class _Problem(NamedTuple):
    robot: Robot
    link: int
    lo: jax.Array
    hi: jax.Array
    wrap: jax.Array
    length: float  # ℓ [m]: the rotation rows of r and J_b are scaled by it
    max_iters: int
    position_tol: float
    rotation_tol: float


def _residual(pb, q, target):
    T, J = _pose_and_jacobian(pb.robot, q, pb.link)
    r = log_se3(inverse_transform(T) @ target)
    W = jnp.concatenate([jnp.full(3, pb.length, r.dtype), jnp.ones(3, r.dtype)])
    return r * W, J * W[:, None], jnp.linalg.norm(T[:3, 3] - target[:3, 3])


def _empty_slot(n, dtype):
    z = lambda *s: jnp.zeros(s, dtype)
    i0 = jnp.int32(0)
    return _Slot(
        i0, i0, i0, i0, z(n), z(6), z(6, n), z(), z(), z(), z(n), jnp.bool_(True), z(n),
        jnp.asarray(jnp.inf, dtype), jnp.asarray(jnp.inf, dtype), i0, jnp.bool_(False),
        jnp.bool_(False), jnp.bool_(True),
    )  # fmt: skip


def _load(index, first_start):
    """The slot set up for target ``index`` at its first start."""
    e = _empty_slot(first_start.shape[0], first_start.dtype)
    return e._replace(index=index, candidate=first_start, done=jnp.bool_(False))


def _step(pb, slot, target, start_of):
    """One LM iteration of one slot (evaluate the candidate, accept or not, next candidate)."""
    n = slot.q.shape[0]
    dtype = slot.q.dtype
    rc, Jc, dpc = _residual(pb, slot.candidate, target)
    accept = slot.fresh | (rc @ rc < slot.r @ slot.r)
    q, r, J, dp = jax.tree_util.tree_map(
        lambda a, b: jnp.where(accept, a, b),
        (slot.candidate, rc, Jc, dpc),
        (slot.q, slot.r, slot.J, slot.dp),
    )
    lam = jnp.where(
        slot.fresh,
        _LAMBDA0,
        jnp.where(accept, jnp.maximum(slot.lam / 3.0, _LAMBDA_MIN), slot.lam * 4.0),
    ).astype(dtype)
    dr = jnp.linalg.norm(r[:3]) / pb.length  # the rotation angle of R(q)ᵀR*
    converged = (dp <= pb.position_tol) & (dr <= pb.rotation_tol)
    g = J.T @ r
    held = ((q <= pb.lo) & (g < 0)) | ((q >= pb.hi) & (g > 0))
    Jf = J * ~held[None, :]
    dq = _spd_solve(Jf.T @ Jf + lam * jnp.eye(n, dtype=dtype), Jf.T @ r)
    q_new = q + dq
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
    stalled = (lam > _LAMBDA_MAX) | ~(jnp.max(jnp.abs(q_new - q)) >= 1e-15) | slow
    end = converged | stalled | (k >= pb.max_iters)
    err = dp + dr
    better = end & (converged | (err < slot.best_dp + slot.best_dr))
    best = jax.tree_util.tree_map(
        lambda a, b: jnp.where(better, a, b),
        (q, dp, dr, slot.start, stalled & ~converged),
        (slot.best_q, slot.best_dp, slot.best_dr, slot.best_start, slot.best_stalled),
    )
    restart = end & ~converged
    start = slot.start + restart.astype(jnp.int32)
    nxt, exhausted = start_of(slot.index, start)
    return _Slot(
        slot.index, start, k, slot.iterations + 1, q, r, J, dp, lam,
        jnp.where(check, e2, slot.checkpoint), jnp.where(restart, nxt, q_new), restart,
        *best, converged, converged | (restart & exhausted),
    )  # fmt: skip


def _select(mask, a, b):
    return jax.tree_util.tree_map(
        lambda x, y: jnp.where(jnp.reshape(mask, mask.shape + (1,) * (x.ndim - 1)), x, y), a, b
    )


def _run_slots(pb, targets, start_of, slots):
    """Solve every target through ``slots`` slots fed from a queue (see the module docstring).

    Returns the per-target best q, dp, dr, start, stalled flag, converged flag and
    iteration count."""
    B, n = targets.shape[0], pb.lo.shape[0]
    dtype = targets.dtype
    # one row per target, (q, dp, dr, start, stalled, converged, iterations): a single
    # scatter per iteration
    out = jnp.zeros((B, n + 6), dtype)
    vstep = jax.vmap(lambda s, T: _step(pb, s, T, start_of))
    vload = jax.vmap(lambda i: _load(i, start_of(i, jnp.int32(0))[0]))

    def advance(carry):
        sl, nxt, out = carry
        active = sl.index < B
        new = vstep(sl, targets[jnp.minimum(sl.index, B - 1)])
        sl = _select(active, new, sl)
        finished = active & sl.done
        w = jnp.where(finished, sl.index, B)
        extra = (
            sl.best_dp,
            sl.best_dr,
            sl.best_start,
            sl.best_stalled,
            sl.converged,
            sl.iterations,
        )
        row = jnp.concatenate([sl.best_q, jnp.stack([x.astype(dtype) for x in extra], 1)], 1)
        out = out.at[w].set(row, mode="drop")
        # finished slots take the next targets of the queue, in order
        rank = jnp.cumsum(finished).astype(jnp.int32) - 1
        take = finished & (nxt + rank < B)
        loaded = vload(jnp.where(take, nxt + rank, 0).astype(jnp.int32))
        sl = _select(take, loaded, sl)
        sl = sl._replace(index=jnp.where(finished & ~take, B, sl.index).astype(jnp.int32))
        return sl, (nxt + jnp.sum(finished)).astype(jnp.int32), out

    C = min(slots, B)

    def busy(carry):
        return jnp.any(carry[0].index < B)

    carry = (vload(jnp.arange(C, dtype=jnp.int32)), jnp.int32(C), out)
    out = jax.lax.while_loop(busy, advance, carry)[2]
    q, (dp, dr, start, stalled, converged, iterations) = out[:, :n], out[:, n:].T
    as_int = lambda x: jnp.round(x).astype(jnp.int32)
    return q, dp, dr, as_int(start), stalled > 0.5, converged > 0.5, as_int(iterations)


def _solve_batch(pb, targets, nearest_q, shared, slots):
    """Multi-start LM for a batch of targets ``(B, 4, 4)``; starts: ``nearest_q`` ``(B, K, n)``
    per target, then ``shared`` ``(S, n)``."""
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
        return q, s >= K + S

    q, dp, dr, start, stalled, converged, iterations = _run_slots(pb, targets, start_of, slots)
    centre, radius = link_reach_ball(pb.robot, pb.link)
    gap = jnp.linalg.norm(targets[:, :3, 3] - jnp.asarray(centre, targets.dtype), axis=1)
    out_of_reach = gap > radius + pb.position_tol
    finite = jnp.all(jnp.isfinite(targets), axis=(1, 2)) & jnp.all(jnp.isfinite(q), axis=1)
    finite = finite & is_rigid_transform(targets)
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
    return RobotIKResult(q, status, dp, dr, iterations, start)


def solve_ik(
    robot: Robot,
    target,
    link,
    *,
    starts=None,
    n_starts: int = 63,
    nearest: int | None = None,
    table_size: int = 1024,
    max_iters: int = 30,
    position_tol: float = 1e-10,
    rotation_tol: float = 1e-10,
    slots: int = 64,
    seed: int = 0,
) -> RobotIKResult:
    """Joint coordinates that put ``link`` at the pose ``target`` (see module docstring).

    Args:
        target: T* ∈ SE(3), shape ``(4, 4)``, or a batch ``(B, 4, 4)``: RᵀR = I and
            bottom row [0, 0, 0, 1] within max(1e-6, 1000 ε), det R = +1.
        link: link name or index.
        starts: shared start configurations ``(S, n)``, tried after the nearest table
            configurations (default :func:`default_starts` with ``n_starts`` and ``seed``).
        nearest: how many of the table configurations nearest each target are tried
            first (default 1, or 0 when ``starts`` is given).
        table_size: configurations in the table (drawn once per robot and link, cached).
        max_iters: iteration cap per start.
        position_tol, rotation_tol: convergence tolerances [m], [rad].
        slots: targets iterated side by side in a batch (a throughput setting; the
            result does not depend on it).

    Returns:
        :class:`RobotIKResult` (fields with a leading batch axis for a batch of
        targets). Differentiable with respect to ``target`` (implicit function
        theorem at the solution): ``jax.jacfwd(lambda T: solve_ik(...).q)``; the
        derivative is NaN for every target whose status is not CONVERGED.

    Raises:
        ValueError: a bad shape or option, or a concrete finite target that is not a
            rigid transform (naming its batch index and what is wrong).
    """
    require_fixed_base(robot, "rbx.robots.solve_ik")
    target = jnp.asarray(target)
    if target.shape[-2:] != (4, 4) or target.ndim not in (2, 3):
        raise ValueError(f"target must have shape (4, 4) or (B, 4, 4), got {target.shape}")
    if not jnp.issubdtype(target.dtype, jnp.floating):
        target = target.astype(jnp.result_type(float))
    check_rigid_targets("solve_ik", "target", target)
    if nearest is None:
        nearest = 1 if starts is None else 0
    for name, value, low in (
        ("n_starts", n_starts, 0), ("nearest", nearest, 0), ("table_size", table_size, 1),
        ("max_iters", max_iters, 1), ("slots", slots, 1),
    ):  # fmt: skip
        if not isinstance(value, (int, np.integer)) or value < low:
            raise ValueError(f"{name} must be an integer >= {low}, got {value!r}")
    if nearest > table_size:
        raise ValueError(f"nearest must be <= table_size ({table_size}), got {nearest}")
    i = robot.link_index(link)
    if starts is None:
        starts = default_starts(robot, n_starts, seed=seed, dtype=target.dtype)
    starts = jnp.asarray(starts, target.dtype).reshape(-1, robot.n_q)
    if nearest + starts.shape[0] == 0:
        raise ValueError("no starts: give starts, n_starts >= 1 or nearest >= 1")
    T = target if target.ndim == 3 else target[None]
    res = _solve(
        robot,
        T,
        starts,
        link=i,
        nearest=int(nearest),
        table_size=int(table_size),
        seed=int(seed),
        max_iters=int(max_iters),
        position_tol=float(position_tol),
        rotation_tol=float(rotation_tol),
        slots=int(slots),
        single=target.ndim == 2,
    )
    return res


@eager_jit(
    static_argnames=(
        "link", "nearest", "table_size", "seed", "max_iters", "position_tol", "rotation_tol",
        "slots", "single",
    )
)  # fmt: skip
def _solve(
    robot,
    T,
    starts,
    *,
    link,
    nearest,
    table_size,
    seed,
    max_iters,
    position_tol,
    rotation_tol,
    slots,
    single,
):
    """:func:`solve_ik` of a batch ``(B, 4, 4)`` after its checks (``single``: return the
    one target's result without the batch axis): one executable per robot, link,
    options, batch size and dtype."""
    pb = _Problem(
        robot,
        link,
        jnp.asarray(robot.limits.lower, T.dtype),
        jnp.asarray(robot.limits.upper, T.dtype),
        jnp.asarray(_wrappable(robot)),
        workspace_length(robot, link),
        max_iters,
        position_tol,
        rotation_tol,
    )
    res = _differentiable_solve(pb, starts, (nearest, table_size, seed + 7919), slots, T)
    return jax.tree_util.tree_map(lambda x: x[0], res) if single else res


def _differentiable_solve(pb, starts, table, slots, targets):
    """The batch solve with the implicit derivative (module docstring) as a custom JVP.

    The arrays of ``pb`` and the starts are arguments, not closure values: under
    ``jit`` they are traced, and a rule closing over them would leak those tracers
    into a derivative taken after tracing (``jax.jvp`` of a jitted solve)."""
    count, size, seed = table

    @jax.custom_jvp
    def q_of(T, arrays):
        lo, hi, wrap, shared = arrays
        p = pb._replace(lo=lo, hi=hi, wrap=wrap)
        if count:
            near = _nearest_starts(p.robot, p.link, T, count, size, seed)
        else:
            near = jnp.zeros((T.shape[0], 0, lo.shape[0]), T.dtype)
        return _solve_batch(p, T, near, shared, slots)

    @q_of.defjvp
    def q_of_jvp(primals, tangents):
        (T, arrays), (dT, _) = primals, tangents
        lo, hi = arrays[0], arrays[1]
        res = q_of(T, arrays)

        def dq_of(q, T, dT):
            _, J = _pose_and_jacobian(pb.robot, q, pb.link)
            free = (q > lo + 1e-9) & (q < hi - 1e-9)
            Jf = J * free[None, :]
            return jnp.linalg.pinv(Jf) @ _vee_body(inverse_transform(T) @ dT)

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

    return q_of(targets, (pb.lo, pb.hi, pb.wrap, starts))


def _vee_body(X):
    """(ω, v) of a 4×4 matrix T⁻¹ dT (ω from its skew part)."""
    W = 0.5 * (X[:3, :3] - X[:3, :3].T)
    return jnp.stack([W[2, 1], W[0, 2], W[1, 0], X[0, 3], X[1, 3], X[2, 3]])
