"""Forward kinematics and Jacobians of every link of a :class:`Robot`.

World poses are built body by body, T_b = T_parent · origin_b · J_b(θ_b), with
the joint motion

    revolute:   J = [[c 𝟙 + s [a] + (1 − c) a aᵀ, 0], [0, 1]]   (c = cos θ, s = sin θ)
    prismatic:  J = [[𝟙, a θ], [0, 1]]

and θ_b = multiplier · q_k + offset (a plain joint has multiplier 1 and offset 0,
an MJCF joint offset −ref).
The space Jacobian of a link stacks, for each coordinate k, the world screw
axes of the bodies between it and the base that k drives:

    J_s[:, k] = Σ_b multiplier_b S_b,  S_b = (a_w, p_b × a_w) (revolute) or (0, a_w) (prismatic)

with rows (ω, v), v the velocity of the point at the world origin (as
:func:`rbx.kinematics.jacobian_space`); the body Jacobian is
J_b = Ad_{T⁻¹} J_s, in the link's own frame. A floating base's pose is q[:7] and its six
columns (first, for v = (ν, ω) in the base frame) are X = [[0, R], [R, [p]× R]] in
every link's Jacobian.
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..core import eager_jit, sincos
from ..core.internal import fence, runtime_one
from . import _scalar as s
from . import _spatial as sp
from ._lagrangian import split_configuration
from ._looped import looped_link_jacobians, looped_link_poses, uses_loops
from ._model import PRISMATIC, Robot, RobotParams
from ._topology import host_body_frames

FRAMES = ("space", "body")


def _joint_rotation(axis, c, sn):
    """c 𝟙 + s [a] + (1 − c) a aᵀ as a folded 3×3 tuple (constant axis a)."""
    a = s.const_vec(axis)
    K = ((0.0, -a[2], a[1]), (a[2], 0.0, -a[0]), (-a[1], a[0], 0.0))
    c1 = 1.0 - c
    rows = []
    for i in range(3):
        row = []
        for j in range(3):
            aa = s.const(a[i] * a[j])
            if i == j and aa == 1.0:
                row.append(1.0)
                continue
            e = s.mul(sn, K[i][j])
            if i == j:
                e = s.add(e, c)
            row.append(s.add(e, s.mul(c1, aa)))
        rows.append(tuple(row))
    return tuple(rows)


def joint_angles(robot: Robot, q):
    """θ of every moving joint as a list of scalars (θ_b = multiplier · q_k + offset)."""
    out = []
    for body in robot.bodies[1:]:
        out.append(s.add(s.mul(s.const(body.multiplier), q[body.coordinate]), s.const(body.offset)))
    return out


def body_frames(robot: Robot, q, *, base_pose: bool = True):
    """World pose (R, p) of every body, and the world joint axis a_w, as folded tuples.

    Index 0 is the base: the world frame for a fixed base, the pose q[:7] of a floating
    one (``base_pose=False``: a floating base at the world origin, R = 1 and p = 0 as
    folded constants, for quantities that do not depend on where the base is). Each
    body's values are fenced (:func:`rbx.core._fence.fence`): XLA stores them once
    instead of recomputing the chain of rotations in every entry that reads them.

    Returns:
        R: list of 3×3 tuples, p: list of 3-tuples, axis: list of 3-tuples (None for the base).
    """
    one = runtime_one(q)
    base, q = split_configuration(robot, q)
    if base is None or not base_pose:
        R = [s.const_mat(np.eye(3))]
        p = [(0.0, 0.0, 0.0)]
    else:
        Rb, pb = fence(base, one)
        R = [tuple(tuple(Rb[i, j] for j in range(3)) for i in range(3))]
        p = [tuple(pb[i] for i in range(3))]
    axis = [None]
    theta = joint_angles(robot, q)
    for b, body in enumerate(robot.bodies[1:], start=1):
        Rp, pp = R[body.parent], p[body.parent]
        Ro = s.matmul(Rp, s.const_mat(body.origin[:3, :3]))
        po = s.vadd(pp, s.matvec(Rp, s.const_vec(body.origin[:3, 3])))
        aw = s.matvec(Ro, s.const_vec(body.axis))
        th = theta[b - 1]
        if body.kind == PRISMATIC:
            R.append(Ro)
            p.append(s.vadd(po, s.vscale(th, aw)))
        else:
            sn, c = fence(sincos(th), one)
            R.append(s.matmul(Ro, _joint_rotation(body.axis, c, sn)))
            p.append(po)
        axis.append(aw)
        R[b], p[b], axis[b] = fence((R[b], p[b], axis[b]), one)
    return R, p, axis


def screw_axes(robot: Robot, p, axis, q):
    """World screw axis S_b = (ω, v) of every moving body (index 0: None); ``q`` is
    the configuration (the source of the fences' run-time 1)."""
    one = runtime_one(q)
    S = [None]
    for b, body in enumerate(robot.bodies[1:], start=1):
        a = axis[b]
        if body.kind == PRISMATIC:
            S.append(((0.0, 0.0, 0.0), a))
        else:
            S.append((a, fence(s.cross(p[b], a), one)))
    return S


def base_screw_axes(robot: Robot, R, p):
    """The six world screw axes (ω, v) of a floating base at (R[0], p[0]), one per entry of
    its velocity (ν, ω) in the base frame: (0, R e_i) for ν_i and (R e_i, p × R e_i) for ω_i
    (the columns of X = [[0, R], [R, [p]× R]]); ``None`` for a fixed base."""
    if not robot.floating_base:
        return None
    cols = [tuple(R[0][r][i] for r in range(3)) for i in range(3)]
    linear = [((0.0, 0.0, 0.0), c) for c in cols]
    return linear + [(c, s.cross(p[0], c)) for c in cols]


def host_link_poses(robot: Robot, q) -> np.ndarray:
    """World pose of every link for a batch of configurations, in NumPy float64 on the host.

    The same chain as :func:`link_poses` (:func:`rbx.robots._topology.host_body_frames`,
    vectorised over the batch, looped over the bodies in Python): no compile, for tables
    of configurations built once (IK start tables, workspace sizes).

    Args:
        q: configurations, shape ``(B, n)``.

    Returns:
        poses, shape ``(B, L, 4, 4)`` in ``robot.link_names`` order.
    """
    q = np.atleast_2d(np.asarray(q, np.float64))
    R, p, _ = host_body_frames(robot.topology, q)
    off = np.asarray(robot.link_offset)
    b = np.asarray(robot.link_body)
    Rb, pb = R[:, b], p[:, b]
    out = np.zeros((q.shape[0], len(b), 4, 4))
    out[:, :, :3, :3] = Rb @ off[:, :3, :3]
    out[:, :, :3, 3] = pb + np.einsum("blij,lj->bli", Rb, off[:, :3, 3])
    out[:, :, 3, 3] = 1.0
    return out


def _pose_matrix(R, p, dtype):
    rows = [jnp.stack([jnp.asarray(x, dtype) for x in (*R[i], p[i])]) for i in range(3)]
    rows.append(jnp.asarray([0, 0, 0, 1], dtype))
    return jnp.stack(rows)


def _link_pose_tuples(robot: Robot, R, p, link: int):
    b = robot.link_body[link]
    off = robot.link_offset[link]
    Rl = s.matmul(R[b], s.const_mat(off[:3, :3]))
    pl = s.vadd(p[b], s.matvec(R[b], s.const_vec(off[:3, 3])))
    return Rl, pl


@eager_jit
def link_poses(robot: Robot, params: RobotParams, q, *, method: str = "auto") -> jnp.ndarray:
    """World pose of every link frame, shape ``(L, 4, 4)`` in ``robot.link_names`` order.

    Args:
        q: coordinates, shape ``(n,)`` [rad or m]. ``params`` is unused (the
            geometry is static) and kept for a uniform signature.
        method: ``"unrolled"``, ``"looped"`` (one ``lax.scan`` over the bodies)
            or ``"auto"``, as in :func:`rbx.robots.crba`.
    """
    if uses_loops(robot, method):
        return looped_link_poses(robot, params, q)
    del params
    q = jnp.asarray(q)
    R, p, _ = body_frames(robot, q)
    return jnp.stack(
        [
            _pose_matrix(*_link_pose_tuples(robot, R, p, i), q.dtype)
            for i in range(len(robot.link_names))
        ]
    )


@eager_jit(static_argnames=("link",))
def link_pose(robot: Robot, params: RobotParams, q, link) -> jnp.ndarray:
    """World pose T ∈ SE(3) of one link frame (name or index), shape ``(4, 4)``.

    The path (unrolled or looped) is that of ``method="auto"`` in :func:`link_poses`.
    """
    q = jnp.asarray(q)
    i = robot.link_index(link)
    if uses_loops(robot, "auto"):
        return looped_link_poses(robot, params, q)[i]
    R, p, _ = body_frames(robot, q)
    return _pose_matrix(*_link_pose_tuples(robot, R, p, i), q.dtype)


def _space_columns(robot, S, b, base=None):
    """Columns of the space Jacobian of body b as a list (length n_v) of 6-tuples (or
    None); ``base``: the floating base's six screw axes (:func:`base_screw_axes`)."""
    o = 6 if base is not None else 0
    cols = [None] * (o + robot.n_joints)
    if base is not None:
        cols[:6] = [(*w, *v) for w, v in base]
    for j in robot.topology.path[b]:
        body = robot.bodies[j]
        m = s.const(body.multiplier)
        sw = tuple(s.mul(m, x) for x in (*S[j][0], *S[j][1]))
        k = o + body.coordinate
        if cols[k] is not None:
            sw = tuple(s.add(x, y) for x, y in zip(cols[k], sw, strict=True))
        cols[k] = sw
    return cols


def _jacobian_matrix(robot, R, p, S, link, frame, dtype):
    """The link's Jacobian ``(6, n_v)`` in ``frame``: the space columns, and for the body
    frame J_b = Ad_{T⁻¹} J_s as one array expression."""
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
    cols = _space_columns(robot, S, robot.link_body[link], base_screw_axes(robot, R, p))
    J = _stack_jacobian(cols, dtype)
    if frame == "space":
        return J
    T = _pose_matrix(*_link_pose_tuples(robot, R, p, link), dtype)
    return sp.body_jacobian(J, T[:3, :3], T[:3, 3])


def _stack_jacobian(cols, dtype):
    zero = jnp.zeros((), dtype)
    return jnp.stack(
        [
            jnp.stack([zero if c is None else jnp.asarray(c[r], dtype) for c in cols])
            for r in range(6)
        ]
    )


@eager_jit(static_argnames=("link",))
def link_jacobian(robot: Robot, params: RobotParams, q, link, *, frame: str = "space"):
    """Geometric Jacobian of a link frame, shape ``(6, n_v)``, rows (ω, v).

    ``frame="space"``: V_s = J q̇ is the link's spatial twist (v: velocity of the
    point at the world origin). ``frame="body"``: the body twist, in the link's
    frame (v: velocity of the link origin). The path (unrolled or looped) is that of
    ``method="auto"`` in :func:`link_poses`.
    """
    q = jnp.asarray(q)
    i = robot.link_index(link)
    if uses_loops(robot, "auto"):
        if frame not in FRAMES:
            raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
        return looped_link_jacobians(robot, params, q, frame=frame)[i]
    R, p, axis = body_frames(robot, q)
    S = screw_axes(robot, p, axis, q)
    return _jacobian_matrix(robot, R, p, S, i, frame, q.dtype)


@eager_jit
def link_jacobians(robot: Robot, params: RobotParams, q, *, frame: str = "space", method="auto"):
    """Jacobians of every link, shape ``(L, 6, n)`` (see :func:`link_jacobian`);
    ``method`` as in :func:`link_poses`."""
    if uses_loops(robot, method):
        return looped_link_jacobians(robot, params, q, frame=frame)
    del params
    q = jnp.asarray(q)
    R, p, axis = body_frames(robot, q)
    S = screw_axes(robot, p, axis, q)
    if frame not in FRAMES:
        raise ValueError(f"frame must be one of {FRAMES}, got {frame!r}")
    links = range(len(robot.link_names))
    J = jnp.stack([_jacobian_matrix(robot, R, p, S, i, "space", q.dtype) for i in links])
    if frame == "space":
        return J
    T = jnp.stack([_pose_matrix(*_link_pose_tuples(robot, R, p, i), q.dtype) for i in links])
    return sp.body_jacobian(J, T[:, :3, :3], T[:, :3, 3])
