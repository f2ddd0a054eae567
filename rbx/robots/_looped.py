"""Recursive dynamics looped inside XLA: O(n) articulated-body forward dynamics.

The unrolled recursions of :mod:`rbx.robots._recursive` write every body's
arithmetic into the graph, which is fastest for a handful of joints but
compiles in time that grows quickly with the number of bodies. Here each
pass is one ``lax.scan`` over the bodies in depth-first order (parents
before children); the parent's quantities are read from, and sums scattered
into, arrays indexed by body, so the compiled program has the same size for
any tree. Everything is in world coordinates with the conventions of
:mod:`rbx.robots._recursive`: twists V = (ω, v) with v the velocity of the
point at the world origin, S_b the world screw axis of body b, the spatial
inertia about the world origin

    𝕀 = [[I_O, [h]×], [[h]×ᵀ, m 𝟙]]   (h the first moment, I_O about the origin),

motion cross product (ω, v) × (ω', v') = (ω × ω', ω × v' + v × ω') and force
cross product (ω, v) ×* (n, f) = (ω × n + v × f, ω × f).

**Articulated-body algorithm** (Featherstone), with θ̇_b, θ̈_b the joint rates
and a_b the rotor inertia (armature):

1. out, V_b = V_p + S_b θ̇_b, c_b = V_b × S_b θ̇_b, 𝕀ᴬ_b = 𝕀_b,
   pᴬ_b = V_b ×* 𝕀_b V_b;
2. in, U_b = 𝕀ᴬ_b S_b, D_b = S_b·U_b + a_b, u_b = τ_b − S_b·pᴬ_b, then
   𝕀ᴬ_p += 𝕀ᴬ_b − U_b U_bᵀ / D_b and pᴬ_p += pᴬ_b + (𝕀ᴬ_b − U_b U_bᵀ/D_b) c_b + U_b u_b / D_b;
3. out, A'_b = A_p + c_b, θ̈_b = (u_b − U_b·A'_b) / D_b, A_b = A'_b + S_b θ̈_b,

with A_base = (0, −g) (gravity as a base acceleration). Cost O(n) in the
number of bodies.

**Floating base.** The base body 0 then moves with world twist V_0 = X v_b, where
v_b = (ν, ω) is its velocity in the base frame (Pinocchio's order) and
X = [[0, R], [R, [p]× R]] (:func:`rbx.robots._spatial.free_flyer_columns`); its six
columns are the base's screw axes, carried by every body (Ẋ v_b = V_0 × V_0 = 0, so
A_0 = X v̇_b + (0, −g)). In the base's own velocity coordinates the equations of motion
do not depend on where the base is but through gravity, so the dynamics place the base at
the world origin (X = [[0, 1], [1, 0]]) and take gravity in its frame, g_b = Rᵀ g. The
base's inertia 𝕀_0 joins the sums: Newton–Euler returns the
base wrench Xᵀ F_0 with F_0 = 𝕀_0 A_0 + V_0 ×* 𝕀_0 V_0 + Σ_children F; the composite
algorithm gives M_bb = Xᵀ 𝕀ᶜ_0 X and M_bj = Xᵀ 𝕀ᶜ_j S_j; the articulated-body algorithm
starts its inward pass with 𝕀ᴬ_0 = 𝕀_0, pᴬ_0 = V_0 ×* 𝕀_0 V_0, solves the base's equation
𝕀ᴬ_0 A'_0 + pᴬ_0 = X⁻ᵀ τ_b for the gravity-shifted A'_0 (one 6×6 Cholesky solve), runs the
outward pass from it and returns v̇_b = X⁻¹ (A'_0 + (0, g)) (Featherstone, *Rigid Body
Dynamics Algorithms*, §7.3 and §9.4). A mimic joint couples two bodies' accelerations, which the
articulated-body recursion cannot express; for such robots
:func:`looped_forward_dynamics` solves M q̈ = τ + Q − h with M from the
looped composite-rigid-body algorithm and h from the looped Newton–Euler pass
(exact, O(n²) + O(n³) for the solve).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..core import cholesky_solve, eager_entry, sincos
from ..core.internal import lapack_cholesky_solve
from ..kinematics import free_flyer_rotation
from ..kinematics.internal import from_twist, to_twist
from . import _spatial as sp
from ._lagrangian import (
    joint_friction_force,
    joint_spring_torque,
    split_configuration,
    split_velocity,
    to_coordinates,
    with_base,
)
from ._model import Robot, RobotParams, body_inertias

METHODS = ("auto", "unrolled", "looped")
UNROLLED_MAX_BODIES = 9  # "auto" unrolls dynamics and kinematics up to this many moving bodies
EAGER_LOOPED_MIN_BODIES = 3  # an eager call of "auto" loops from this many moving bodies


def uses_loops(robot: Robot, method: str) -> bool:
    """Whether ``method`` resolves to the looped path.

    ``"auto"`` under a caller's ``jit`` or ``vmap`` (code that runs many times
    or on many states): unrolled up to ``UNROLLED_MAX_BODIES`` moving bodies,
    looped beyond. The unrolled (fenced) code runs several times faster on a
    batch, but its compile time grows with the bodies; the loops compile in
    about a second at any size. An eager call (concrete arguments,
    :func:`rbx.core.eager_entry`) of ``"auto"`` loops from
    ``EAGER_LOOPED_MIN_BODIES`` bodies: it waits for the compile, and for one
    state the loops also run faster than the unrolled code (fewer kernels).
    Under ``"auto"``, forward dynamics differentiates its implicit equation ID = τ with
    the looped Newton–Euler passes in every case
    (:func:`rbx.robots.recursive_forward_dynamics`).
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if method != "auto":
        return method == "looped"
    nb = len(robot.bodies) - 1
    if eager_entry() and nb >= EAGER_LOOPED_MIN_BODIES:
        return True
    return nb > UNROLLED_MAX_BODIES


def _zero_like(q):
    """A zero that depends on q, so that loop carries built from it vary like q
    (under ``shard_map`` a constant initial carry would not)."""
    return 0.0 * q[0]


def _static_tree(robot: Robot, dtype):
    """Per-body constants of :attr:`Robot.topology`, stacked over the moving bodies, as
    arrays of ``dtype`` (parents as NumPy indices)."""
    t = robot.topology
    return {
        "parent": t.parent[1:].astype(np.int32),
        "R0": jnp.asarray(t.origin_rotation, dtype),
        "p0": jnp.asarray(t.origin_position, dtype),
        "axis": jnp.asarray(t.axis, dtype),
        "revolute": jnp.asarray(t.revolute, dtype),
    }


def _joint_values(robot: Robot, x):
    """θ-like quantity per moving body from coordinates: mult · x[coord] (no offset)."""
    t = robot.topology
    return x[t.coordinate] * jnp.asarray(t.multiplier, x.dtype)


def _frame_pass(robot: Robot, q, *, base_pose: bool = True):
    """The one walk down the tree: world rotation R_b, origin p_b and screw axis S_b of
    every body, in one scan (S stacked over the moving bodies, body b at index b − 1;
    R ``(B, 3, 3)`` and p ``(B, 3)`` over all bodies, the base at index 0; q the whole
    configuration, a floating base's pose first; ``base_pose=False``: a floating base at
    the world origin)."""
    dt = q.dtype
    base, qj = split_configuration(robot, q)
    tree = _static_tree(robot, dt)
    nb = len(robot.bodies)
    offset = jnp.asarray(robot.topology.offset, dt)
    theta = _joint_values(robot, qj) + offset
    s, c = sincos(theta)
    xs = (tree["parent"], tree["R0"], tree["p0"], tree["axis"], tree["revolute"])
    xs = xs + (theta, s, c, jnp.arange(1, nb))
    z = _zero_like(q)
    at_origin = base is None or not base_pose
    R_base, p_base = (jnp.eye(3, dtype=dt), jnp.zeros(3, dt)) if at_origin else base
    init = (
        (jnp.zeros((nb, 3, 3), dt) + z).at[0].set(R_base),
        (jnp.zeros((nb, 3), dt) + z).at[0].set(p_base),
    )

    def step(carry, x):
        Rs, ps = carry
        par, R0, p0, a, rev, th, sn, cs, b = x
        R, p, aw = sp.child_frame(Rs[par], ps[par], R0, p0, a, th, rev, cos=cs, sin=sn)
        return (Rs.at[b].set(R), ps.at[b].set(p)), sp.screw(p, aw, rev)

    (Rs, ps), S = jax.lax.scan(step, init, xs)
    return tree, S, Rs, ps


def _kinematic_pass(robot: Robot, params: RobotParams, q, qd, *, base_pose: bool = False):
    """World poses, screw axes S_b, twists V_b = Σ_{j on the path to b} S_j θ̇_j,
    velocity-product accelerations c_b = V_b × S_b θ̇_b and world inertias of every
    moving body (stacked over bodies, body b at index b − 1): the frames from
    :func:`_frame_pass`, the rest vectorised over the bodies (the ancestor sum as a
    product with the static ancestor mask). The last item is ``None`` for a fixed base,
    else the floating base's (X, V_0, 𝕀_0) (module docstring). A floating base is at the
    world origin unless ``base_pose`` (the dynamics take gravity in its frame,
    :func:`_gravity`)."""
    tree, S, Rs, ps = _frame_pass(robot, q, base_pose=base_pose)
    mass, h, I = body_inertias(robot, params)
    vb, qdj = split_velocity(robot, qd)
    rate = _joint_values(robot, qdj)
    Sd = S * rate[:, None]
    V = jnp.asarray(robot.topology.ancestor_mask, q.dtype) @ Sd
    base = None
    if vb is not None:
        X = sp.free_flyer_columns(Rs[0], ps[0])
        V0 = X @ vb.astype(q.dtype)
        V = V + V0
        base = (X, V0, sp.world_inertia(mass[0], h[0], I[0], Rs[0], ps[0]))
    cvel = jax.vmap(sp.motion_cross)(V, Sd)
    In = jax.vmap(sp.world_inertia)(mass[1:], h[1:], I[1:], Rs[1:], ps[1:])
    return tree, (S, V, cvel, In), (Rs, ps), base


def _gravity(robot: Robot, params: RobotParams, q):
    """Gravity [m/s²] ``(3,)`` in the frame of the dynamics passes: the world's for a fixed
    base, the floating base's g_b = Rᵀ g (the passes place the base at the origin)."""
    g = params.gravity.astype(q.dtype)
    if robot.floating_base:
        return free_flyer_rotation(q[:7]).T @ g
    return g


def _aba(robot: Robot, params: RobotParams, q, qd, tau_theta, tau_base=None):
    """The articulated-body algorithm (module docstring) for robots without mimic joints:
    the joint accelerations θ̈ ``(n_m,)`` and the floating base's v̇_b ``(6,)`` (``None``
    for a fixed base; ``tau_base`` its applied wrench (f, n) in the base frame)."""
    dt = q.dtype
    tree, (S, V, cvel, In), (Rs, ps), base = _kinematic_pass(robot, params, q, qd)
    nb = len(robot.bodies)
    pA0 = jax.vmap(lambda V, In: sp.force_cross(V, In @ V))(V, In)
    arm = params.armature
    parent = tree["parent"]
    IA = jnp.zeros((nb, 6, 6), dt).at[1:].set(In)
    pA = jnp.zeros((nb, 6), dt).at[1:].set(pA0)
    if base is not None:
        _, V0, In0 = base
        IA, pA = IA.at[0].set(In0), pA.at[0].set(sp.force_cross(V0, In0 @ V0))

    def inward(carry, x):
        IA, pA = carry
        b, par, Sb, cb, ab, tb = x
        Ib, pb = IA[b], pA[b]
        U = Ib @ Sb
        D = Sb @ U + ab
        u = tb - Sb @ pb
        Ia = Ib - jnp.outer(U, U) / D
        pa = pb + Ia @ cb + U * (u / D)
        # the base (index 0) collects the root bodies' terms (read back if it floats)
        return (IA.at[par].add(Ia), pA.at[par].add(pa)), (U, D, u)

    bodies = jnp.arange(1, nb)
    xs = (bodies, parent, S, cvel, arm, tau_theta)
    (IA, pA), (U, D, u) = jax.lax.scan(inward, (IA, pA), xs, reverse=True)
    g = _gravity(robot, params, q)
    A0 = jnp.zeros((nb, 6), dt) + _zero_like(q)
    if base is None:
        A0 = A0.at[0, 3:].set(-g)
    else:  # the base's equation 𝕀ᴬ_0 A'_0 + pᴬ_0 = X⁻ᵀ τ_b, A'_0 shifted by gravity
        F0 = sp.wrench_to_world(Rs[0], ps[0], to_twist(tau_base.astype(dt)))
        A0 = A0.at[0].set(cholesky_solve(IA[0], F0 - pA[0]))  # 6×6: unrolled L D Lᵀ

    def outward(A, x):
        b, par, Sb, cb, Ub, Db, ub = x
        Ap = A[par] + cb
        acc = (ub - Ub @ Ap) / Db
        return A.at[b].set(Ap + Sb * acc), acc

    _, acc = jax.lax.scan(outward, A0, (bodies, parent, S, cvel, U, D, u))
    if base is None:
        return acc, None
    A_true = A0[0] + jnp.concatenate([jnp.zeros(3, dt), g])
    return acc, from_twist(sp.to_body(Rs[0], ps[0], A_true))


def _newton_euler_outward(robot: Robot, params: RobotParams, q, qd, qdd, *, gravity, passed):
    """The outward Newton–Euler pass: spatial accelerations A_b = A_p + c_b + S_b θ̈_b
    (A_base = X v̇_b + (0, −g), X v̇_b = 0 for a fixed base) and body wrenches
    F_b = 𝕀_b A_b + V_b ×* 𝕀_b V_b, ``(n_m, 6)`` each, with the kinematic pass they used
    and the floating base's own wrench F_0 (``None`` for a fixed base)."""
    dt = q.dtype
    passed = passed or _kinematic_pass(robot, params, q, qd)
    tree, (S, V, cvel, In), _, base = passed
    nb = len(robot.bodies)
    ab, qddj = split_velocity(robot, qdd)
    acc = _joint_values(robot, qddj)
    g = _gravity(robot, params, q) if gravity else jnp.zeros(3, dt)
    A_root = jnp.concatenate([jnp.zeros(3, dt), -g])
    F0 = None
    if base is not None:
        X, V0, In0 = base
        A_root = A_root + X @ ab.astype(dt)
        F0 = In0 @ A_root + sp.force_cross(V0, In0 @ V0)
    A0 = (jnp.zeros((nb, 6), dt) + _zero_like(q)).at[0].set(A_root)

    def outward(A, x):
        b, par, Sb, cb, Vb, Ib, ab = x
        Ab = A[par] + cb + Sb * ab
        F = Ib @ Ab + sp.force_cross(Vb, Ib @ Vb)
        return A.at[b].set(Ab), (Ab, F)

    xs = (jnp.arange(1, nb), tree["parent"], S, cvel, V, In, acc)
    _, (A, F) = jax.lax.scan(outward, A0, xs)
    return passed, A, F, F0


def _rnea_theta(robot: Robot, params: RobotParams, q, qd, qdd, *, gravity=True, passed=None):
    """Looped Newton–Euler: joint-space forces S_b·F_b (+ a_b θ̈_b) per moving body, and the
    floating base's wrench Xᵀ (F_0 + Σ_children F) (f, n) in the base frame (``None`` for a
    fixed base); ``passed``: the kinematic pass at (q, q̇), if already made."""
    dt = q.dtype
    passed, _, F, F0 = _newton_euler_outward(
        robot, params, q, qd, qdd, gravity=gravity, passed=passed
    )
    tree, (S, *_), _, base = passed
    nb = len(robot.bodies)
    bodies = jnp.arange(1, nb)
    Fs = jnp.zeros((nb, 6), dt).at[1:].set(F)

    def inward(Fs, x):
        b, par, Sb = x
        Fb = Fs[b]
        return Fs.at[par].add(Fb), Sb @ Fb

    Fs, t = jax.lax.scan(inward, Fs, (bodies, tree["parent"], S), reverse=True)
    t = t + params.armature * _joint_values(robot, split_velocity(robot, qdd)[1])
    if base is None:
        return t, None
    return t, base[0].T @ (Fs[0] + F0)


def newton_euler_motion(robot: Robot, params: RobotParams, q, qd, qdd):
    """What the Newton–Euler wrenches act on, for the regressor (fixed bases; a floating
    base would sit at the origin, as in every dynamics pass): the world pose (R_b, p_b),
    screw axis S_b, twist V_b and spatial acceleration A_b (gravity included) of every
    moving body, stacked ``(n_m, …)``; F_b = 𝕀_b A_b + V_b ×* 𝕀_b V_b is linear in 𝕀_b."""
    passed, A, _, _ = _newton_euler_outward(robot, params, q, qd, qdd, gravity=True, passed=None)
    _, (S, V, _, _), (Rs, ps), _ = passed
    return Rs[1:], ps[1:], S, V, A


def _crba_theta(robot: Robot, params: RobotParams, q, *, passed=None):
    """Looped composite-rigid-body algorithm over the moving bodies, ``(n_m, n_m)``:
    M_θ[i, j] = S_j · 𝕀ᶜ_i S_i for j an ancestor of i (or i), symmetric; with a floating
    base also its rows (M_bb ``(6, 6)``, M_bθ ``(6, n_m)``) (``None`` for a fixed base).
    ``passed``: a kinematic pass at q, any q̇ (S and 𝕀 do not depend on it)."""
    dt = q.dtype
    if passed is None:
        passed = _kinematic_pass(robot, params, q, jnp.zeros(robot.n_v, dt))
    tree, (S, _, _, In), _, base = passed
    nb = len(robot.bodies)
    Ic = jnp.zeros((nb, 6, 6), dt).at[1:].set(In)
    if base is not None:
        Ic = Ic.at[0].set(base[2])

    def inward(Ic, x):
        b, par = x
        return Ic.at[par].add(Ic[b]), Ic[b]

    Ic_all, Ic = jax.lax.scan(inward, Ic, (jnp.arange(1, nb), tree["parent"]), reverse=True)
    F = jnp.einsum("bij,bj->bi", Ic, S)
    A = jnp.asarray(robot.topology.ancestor_mask, dt)
    G = (F @ S.T) * A  # G[i, j] = S_j · F_i on and below the diagonal of the tree order
    lower = G + G.T - jnp.diag(jnp.diag(G))
    M = lower + jnp.diag(params.armature)
    if base is None:
        return M, None
    X = base[0]
    return M, (X.T @ Ic_all[0] @ X, X.T @ F.T)


def _mimic_matrix(robot: Robot, dtype):
    return jnp.asarray(robot.mimic_matrix(), dtype)


def looped_mass_matrix(robot: Robot, params: RobotParams, q):
    """M(q) by the looped composite-rigid-body algorithm, shape ``(n_v, n_v)``: M = Eᵀ M_θ E
    (a floating base's rows and columns first)."""
    q = jnp.asarray(q)
    return _assemble_mass_matrix(robot, q, *_crba_theta(robot, params, q))


def _assemble_mass_matrix(robot: Robot, q, M_theta, base_rows):
    E = _mimic_matrix(robot, q.dtype)
    M = E.T @ M_theta @ E
    if base_rows is None:
        return M
    Mbb, Mbt = base_rows
    B = Mbt @ E
    return jnp.block([[Mbb, B], [B.T, M]])


def looped_inverse_dynamics(robot: Robot, params: RobotParams, q, qd, qdd):
    """Rigid-body τ = M q̈ + C q̇ + G by the looped Newton–Euler passes, shape ``(n_v,)``
    (no joint damping or friction, as :func:`rbx.robots.rnea`; a floating base's wrench
    (f, n) in its frame first)."""
    q, qd, qdd = jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd)
    t, tb = _rnea_theta(robot, params, q, qd, qdd)
    return with_base(robot, to_coordinates(robot, t), tb)


def has_mimic(robot: Robot) -> bool:
    """Whether a coordinate drives several bodies or one with a multiplier ≠ 1 (a
    constant offset θ₀, an MJCF ``ref`` say, leaves the articulated-body recursion exact)."""
    return (
        bool(np.any(robot.topology.multiplier != 1.0))
        or len(set(robot.topology.coordinate.tolist())) != robot.topology.n_moving
    )


def looped_forward_dynamics(robot: Robot, params: RobotParams, q, qd, tau):
    """Joint accelerations q̈ from M q̈ = τ + Q_nc − h(q, q̇), shape ``(n,)``.

    The articulated-body algorithm (module docstring) when every moving joint
    owns its coordinate; with mimic joints, the looped CRBA and Newton–Euler
    passes and a Cholesky solve (LAPACK). Q_nc is the joint damping and Coulomb friction;
    the joint springs' force −∂V_s/∂q is added to it (V_s in the potential energy).
    """
    q, qd = jnp.asarray(q), jnp.asarray(qd)
    tau = jnp.broadcast_to(jnp.asarray(tau, qd.dtype), qd.shape)
    Q = joint_friction_force(robot, params, q, qd) - joint_spring_torque(robot, params, q)
    if not has_mimic(robot):
        order = robot.topology.coordinate
        tau_base, tau_joints = split_velocity(robot, tau + Q)
        acc, base_acc = _aba(robot, params, q, qd, tau_joints[order], tau_base)
        joints = jnp.zeros(robot.n_joints, qd.dtype).at[order].set(acc)
        return with_base(robot, joints, base_acc)
    passed = _kinematic_pass(robot, params, q, qd)  # one pass for M and h
    M = _assemble_mass_matrix(robot, q, *_crba_theta(robot, params, q, passed=passed))
    t, tb = _rnea_theta(robot, params, q, qd, jnp.zeros_like(qd), passed=passed)
    h = with_base(robot, to_coordinates(robot, t), tb)
    return lapack_cholesky_solve(M, tau + Q - h)


def _link_frames(robot: Robot, Rs, ps):
    """World (R, p) of every link from its body's pose and the fixed body → link offset."""
    off = np.asarray(robot.link_offset)
    b = np.asarray(robot.link_body)
    R = jnp.einsum("lij,ljk->lik", Rs[b], jnp.asarray(off[:, :3, :3], Rs.dtype))
    p = ps[b] + jnp.einsum("lij,lj->li", Rs[b], jnp.asarray(off[:, :3, 3], ps.dtype))
    return R, p


def looped_link_poses(robot: Robot, params: RobotParams, q):
    """World pose of every link, ``(L, 4, 4)``, from one looped kinematic pass."""
    q = jnp.asarray(q)
    _, _, Rs, ps = _frame_pass(robot, q)
    R, p = _link_frames(robot, Rs, ps)
    L = len(robot.link_names)
    bottom = jnp.broadcast_to(jnp.asarray([0, 0, 0, 1], q.dtype), (L, 1, 4))
    return jnp.concatenate([jnp.concatenate([R, p[:, :, None]], -1), bottom], -2)


def looped_link_jacobians(robot: Robot, params: RobotParams, q, *, frame: str = "space"):
    """Jacobians of every link, ``(L, 6, n)``, rows (ω, v): J_s = Σ over the link's
    ancestor bodies of S_b into column coordinate(b) × multiplier(b); the body
    Jacobian J_b = Ad_{T⁻¹} J_s in the link's frame."""
    if frame not in ("space", "body"):
        raise ValueError(f"frame must be one of ('space', 'body'), got {frame!r}")
    q = jnp.asarray(q)
    _, S, Rs, ps = _frame_pass(robot, q)
    mask = robot.topology.link_mask  # (L, n_m): moving body j + 1 carries link l
    cols = jnp.asarray(mask, q.dtype)[:, :, None] * S[None]  # (L, n_m, 6)
    J = jnp.einsum("lbr,bk->lrk", cols, _mimic_matrix(robot, q.dtype))
    if robot.floating_base:  # every link rides on the base's six columns
        X = sp.free_flyer_columns(Rs[0], ps[0])
        J = jnp.concatenate([jnp.broadcast_to(X, (J.shape[0], 6, 6)), J], axis=-1)
    if frame == "space":
        return J
    return sp.body_jacobian(J, *_link_frames(robot, Rs, ps))
