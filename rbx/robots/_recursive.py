"""Recursive rigid-body dynamics in the world frame (Newton–Euler, composite bodies).

Everything is expressed in world coordinates, so no frame changes appear in
the recursions: with S_b the world screw axis of body b (see
:mod:`rbx.robots._kinematics`) and 𝕀_b = (m, h, I_O) its spatial inertia about
the world origin (h = m c the first moment, I_O the rotational inertia about
the origin),

    𝕀 (ω, v) = (I_O ω + h × v,  m v − h × ω)

- **CRBA**: composite inertias 𝕀ᶜ_b = Σ_{subtree} 𝕀, F_b = 𝕀ᶜ_b S_b,
  M_bj = S_j · F_b for j an ancestor of b (or b); then M = Eᵀ M_θ E + Eᵀ diag(a) E.
- **RNEA**: V_b = V_p + S_b θ̇_b, A_b = A_p + (V_b × S_b) θ̇_b + S_b θ̈_b with
  A_base = (0, −g) (gravity as a base acceleration), F_b = 𝕀_b A_b + V_b ×* 𝕀_b V_b,
  summed over subtrees, τ_θ = S_b · F_b^{subtree}; τ = Eᵀ (τ_θ + a ⊙ θ̈).
- **Forward dynamics**: M q̈ = τ + Q_nc − τ_s − h(q, q̇) with h the RNEA at q̈ = 0
  and τ_s = Eᵀ (k ⊙ (θ − θ_s)) the joint springs' torque,
  solved by an unrolled square-root-free Cholesky taken leaves first (no fill-in
  between branches).
- **Floating base**: body 0 moves with world twist V_0 = X v_b (v_b = (ν, ω) in the base
  frame, X = [[0, R], [R, [p]× R]] its six screw axes, carried by every body):
  A_0 = X v̇_b + (0, −g), the base's inertia joins the sums, its rows of M are
  M_bb = Xᵀ 𝕀ᶜ_0 X and M_bk = Xᵀ 𝕀ᶜ_b S_b, and Newton–Euler returns its wrench Xᵀ F_0.
  In the base's own velocity coordinates the equations of motion do not depend on
  where the base is but through gravity (the kinetic energy of body twists is
  invariant under moving the whole robot), so the recursions place the base at the
  world origin, where X = [[0, 1], [1, 0]] folds away, and take gravity in the base
  frame, g_b = Rᵀ g.

Every quantity is a tuple of scalars (one batch array per scalar under
``vmap``), with the model's zeros and ones folded at trace time. Each body's
pose, inertia, twist and force are fenced (:mod:`rbx.core._fence`): stored
once, where XLA:CPU would otherwise recompute the whole chain of ancestors in
every entry that reads them (3–5× the time of the fenced code). Mimic joints
enter through E (θ = E q + θ₀), so they are exact.

Beyond ``UNROLLED_MAX_BODIES`` bodies the unrolled graph takes too long to
compile; ``method="looped"`` (the default there) runs the same recursions,
and the O(n) articulated-body algorithm, as ``lax.scan`` loops
(:mod:`rbx.robots._looped`).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp

from ..core import eager_jit
from ..core.internal import fence, lapack_cholesky_solve, ldl_solve_scalars, runtime_one
from . import _scalar as s
from ._kinematics import base_screw_axes, body_frames, screw_axes
from ._lagrangian import joint_friction_force, joint_spring_torque, split_velocity
from ._looped import (
    _gravity,
    looped_forward_dynamics,
    looped_inverse_dynamics,
    looped_mass_matrix,
    uses_loops,
)
from ._model import Robot, RobotParams, body_inertias

_ZERO3 = (0.0, 0.0, 0.0)


def _world_inertias(robot: Robot, params: RobotParams, R, p, q):
    """(m, h, I_O) of each body about the world origin in world axes (index 0: the
    floating base, None for a fixed one).

    I_Oʷ = R I_O Rᵀ + m (|p|² 𝟙 − p pᵀ) + 2 (p·h_w) 𝟙 − p h_wᵀ − h_w pᵀ,  h_w = R h,
    first moment about the origin m p + h_w.
    """
    mass, h, I = body_inertias(robot, params)
    one = runtime_one(q)
    out = [None] * (not robot.floating_base)
    for b in range(len(out), len(robot.bodies)):
        m = mass[b]
        hw = s.matvec(R[b], tuple(h[b, i] for i in range(3)))
        Ib = tuple(tuple(I[b, i, j] for j in range(3)) for i in range(3))
        Iw = [list(r) for r in s.sym_sandwich(R[b], Ib)]
        pb = p[b]
        pp = s.dot(pb, pb)
        ph = s.dot(pb, hw)
        for i in range(3):
            for j in range(i, 3):
                e = s.sub(
                    s.mul(m, s.neg(s.mul(pb[i], pb[j]))),
                    s.add(s.mul(pb[i], hw[j]), s.mul(hw[i], pb[j])),
                )
                if i == j:
                    e = s.add(e, s.add(s.mul(m, pp), 2.0 * ph))
                Iw[i][j] = s.add(Iw[i][j], e)
                Iw[j][i] = Iw[i][j]
        first = s.vadd(s.vscale(m, pb), hw)
        out.append(fence((m, first, tuple(tuple(r) for r in Iw)), one))
    return out


def _apply_inertia(inertia, w, v):
    """𝕀 (ω, v) = (I_O ω + h × v, m v − h × ω)."""
    m, h, I = inertia
    return s.vadd(s.matvec(I, w), s.cross(h, v)), s.vsub(s.vscale(m, v), s.cross(h, w))


def _inertia_sum(a, b):
    return (
        s.add(a[0], b[0]),
        s.vadd(a[1], b[1]),
        tuple(
            tuple(s.add(x, y) for x, y in zip(ra, rb, strict=True))
            for ra, rb in zip(a[2], b[2], strict=True)
        ),
    )


def _geometry(robot: Robot, params: RobotParams, q):
    """World screw axes and spatial inertias of every body (index 0: None, or the floating
    base's inertia), the floating base's six screw axes (``None`` for a fixed base), and
    gravity [m/s²] as three scalars; a floating base is placed at the world origin, with
    gravity in its frame, g_b = Rᵀ g (module docstring)."""
    R, p, axis = body_frames(robot, q, base_pose=False)
    inertia = _world_inertias(robot, params, R, p, q)
    g = _gravity(robot, params, jnp.asarray(q))
    gravity = tuple(g[i] for i in range(3))
    return screw_axes(robot, p, axis, q), inertia, base_screw_axes(robot, R, p), gravity


def _pair(S, F):
    """S · F = ω · n + v · f of a motion (ω, v) and a force (n, f)."""
    return s.add(s.dot(S[0], F[0]), s.dot(S[1], F[1]))


def _mass_entries(robot: Robot, params: RobotParams, q, geometry=None):
    """M as nested lists of scalars (CRBA, see module docstring); a floating base's six
    rows and columns first: M_bb = Xᵀ 𝕀ᶜ_0 X, M_bk = Xᵀ 𝕀ᶜ_b S_b (X its screw axes)."""
    S, inertia, X, _ = geometry or _geometry(robot, params, q)
    one = runtime_one(q)
    nb = len(robot.bodies)
    comp = list(inertia)
    root = 0 if X is not None else 1  # the lowest body whose composite inertia is summed
    for b in reversed(range(1 + root, nb)):
        par = robot.bodies[b].parent
        if par >= root:
            comp[par] = fence(_inertia_sum(comp[par], comp[b]), one)
    o = 6 * (X is not None)
    n = o + robot.n_joints
    M = [[0.0] * n for _ in range(n)]
    arm = params.armature
    if X is not None:
        for j in range(6):
            F = fence(_apply_inertia(comp[0], *X[j]), one)
            for i in range(j, 6):
                M[i][j] = M[j][i] = _pair(X[i], F)
    for b in range(1, nb):
        bb = robot.bodies[b]
        F = fence(_apply_inertia(comp[b], *S[b]), one)
        k = o + bb.coordinate
        for j in robot.topology.path[b]:
            bj = robot.bodies[j]
            w = s.mul(s.const(bb.multiplier * bj.multiplier), _pair(S[j], F))
            l = o + bj.coordinate
            M[k][l] = s.add(M[k][l], w)
            if j != b:
                M[l][k] = s.add(M[l][k], w)
        M[k][k] = s.add(M[k][k], s.mul(s.const(bb.multiplier**2), arm[b - 1]))
        for i in range(o):
            w = s.mul(s.const(bb.multiplier), _pair(X[i], F))
            M[i][k] = s.add(M[i][k], w)
            M[k][i] = M[i][k]
    return M


def _rnea_entries(robot: Robot, params: RobotParams, q, qd, qdd, *, gravity=True, geometry=None):
    """τ = M q̈ + C q̇ + G as a list of scalars (RNEA, see module docstring); a floating
    base's wrench Xᵀ F_0 first, with V_0 = X v_b and A_0 = X v̇_b + (0, −g)."""
    S, inertia, X, g = geometry or _geometry(robot, params, q)
    one = runtime_one(q)
    nb = len(robot.bodies)
    A0 = (_ZERO3, tuple(s.neg(x) for x in g) if gravity else _ZERO3)
    if X is None:
        V = [(_ZERO3, _ZERO3)]
        A = [A0]
    else:
        base_qd, qd = split_velocity(robot, qd)
        base_qdd, qdd = split_velocity(robot, qdd) if qdd is not None else (None, None)
        w0, v0 = _ZERO3, _ZERO3
        aw0, av0 = A0
        for i in range(6):
            w0, v0 = (
                s.vadd(w0, s.vscale(base_qd[i], X[i][0])),
                s.vadd(v0, s.vscale(base_qd[i], X[i][1])),
            )
            if base_qdd is not None:
                aw0 = s.vadd(aw0, s.vscale(base_qdd[i], X[i][0]))
                av0 = s.vadd(av0, s.vscale(base_qdd[i], X[i][1]))
        (w0, v0), (aw0, av0) = fence(((w0, v0), (aw0, av0)), one)
        V = [(w0, v0)]
        A = [(aw0, av0)]
    F = [None]
    rates, accs = [None], [None]
    for b in range(1, nb):
        bb = robot.bodies[b]
        m = s.const(bb.multiplier)
        rd = s.mul(m, qd[bb.coordinate]) if qd is not None else 0.0
        rdd = s.mul(m, qdd[bb.coordinate]) if qdd is not None else 0.0
        rates.append(rd)
        accs.append(rdd)
        Sw, Sv = S[b]
        w0, v0 = V[bb.parent]
        w, v = s.vadd(w0, s.vscale(rd, Sw)), s.vadd(v0, s.vscale(rd, Sv))
        # (V × S) θ̇ with the motion cross product (ω, v) × (ω', v') = (ω × ω', ω × v' + v × ω')
        cw = s.cross(w, Sw)
        cv = s.vadd(s.cross(w, Sv), s.cross(v, Sw))
        aw0, av0 = A[bb.parent]
        aw = s.vadd(aw0, s.vadd(s.vscale(rd, cw), s.vscale(rdd, Sw)))
        av = s.vadd(av0, s.vadd(s.vscale(rd, cv), s.vscale(rdd, Sv)))
        (w, v), (aw, av) = fence(((w, v), (aw, av)), one)
        V.append((w, v))
        A.append((aw, av))
        F.append(fence(_body_force(inertia[b], (w, v), (aw, av), one), one))
    root = 1
    if X is not None:
        F[0] = fence(_body_force(inertia[0], V[0], A[0], one), one)
        root = 0
    for b in reversed(range(1 + root, nb)):
        par = robot.bodies[b].parent
        if par >= root:
            F[par] = fence((s.vadd(F[par][0], F[b][0]), s.vadd(F[par][1], F[b][1])), one)
    o = 6 * (X is not None)
    tau = [_pair(X[i], F[0]) for i in range(o)] + [0.0] * robot.n_joints
    arm = params.armature
    for b in range(1, nb):
        bb = robot.bodies[b]
        t = s.add(_pair(S[b], F[b]), s.mul(arm[b - 1], accs[b]))
        k = o + bb.coordinate
        tau[k] = s.add(tau[k], s.mul(s.const(bb.multiplier), t))
    return tau


def _body_force(inertia, V, A, one):
    """F = 𝕀 A + V ×* 𝕀 V, with the force cross product (ω, v) ×* (n, f) = (ω × n + v × f,
    ω × f); the momentum 𝕀 V fenced with ``one``."""
    w, v = V
    In, If = _apply_inertia(inertia, *A)
    Pn, Pf = fence(_apply_inertia(inertia, w, v), one)
    return s.vadd(In, s.vadd(s.cross(w, Pn), s.cross(v, Pf))), s.vadd(If, s.cross(w, Pf))


def _stack(entries, like):
    z = jnp.zeros_like(like[0]) if like is not None else 0.0
    return jnp.stack([jnp.asarray(x, like.dtype) + z for x in entries])


def _unrolled_value_looped_derivative(unrolled, looped):
    """f(robot, *args) with the value of ``unrolled`` and the derivative (and, under
    differentiation, the value) of ``looped``: ``jax.jvp``, ``jacfwd``, ``jacrev`` and
    ``grad`` trace the loops, whose derivatives compile in seconds where the unrolled
    graph's take minutes (the UR5's RK4 step under ``jax.jacfwd``: 8 min against 12 s)."""

    @functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
    def f(robot, *args):
        return unrolled(robot, *args)

    @f.defjvp
    def f_jvp(robot, primals, tangents):
        return jax.jvp(lambda *a: looped(robot, *a), primals, tangents)

    return f


def _unrolled_mass_matrix(robot: Robot, params: RobotParams, q):
    return jnp.stack([_stack(row, q) for row in _mass_entries(robot, params, q)])


def _unrolled_inverse_dynamics(robot: Robot, params: RobotParams, q, qd, qdd):
    return _stack(_rnea_entries(robot, params, q, qd, qdd), q)


def _unrolled_forward_dynamics(robot: Robot, params: RobotParams, q, qd, tau):
    geometry = _geometry(robot, params, q)
    M = _mass_entries(robot, params, q, geometry)
    h = _rnea_entries(robot, params, q, qd, None, geometry=geometry)
    Q = joint_friction_force(robot, params, q, qd) - joint_spring_torque(robot, params, q)
    rhs = [tau[i] + Q[i] - h[i] for i in range(robot.n_v)]
    # leaves first (coordinates reversed, a floating base last): eliminating a coordinate
    # then updates only its ancestors' entries, which are already nonzero, so the
    # factors of a branched tree stay as sparse as M (no fill-in between branches)
    order = range(robot.n_v - 1, -1, -1)
    x = ldl_solve_scalars(
        [[M[i][j] for j in order] for i in order], [rhs[i] for i in order], fence_like=q
    )
    return jnp.stack(x[::-1]).astype(qd.dtype)


_auto_mass_matrix = _unrolled_value_looped_derivative(_unrolled_mass_matrix, looped_mass_matrix)
_auto_inverse_dynamics = _unrolled_value_looped_derivative(
    _unrolled_inverse_dynamics, looped_inverse_dynamics
)


def joint_space_inverse_dynamics(rigid, robot: Robot, params: RobotParams, q, qd, qdd):
    """τ = ID_rigid(q, q̇, q̈) + τ_s(q) − Q_nc(q, q̇), shape ``(n,)``: the rigid-body inverse
    dynamics ``rigid(robot, params, q, qd, qdd)`` with the joint springs' torque and the
    joint damping and friction (what ``rbx.inverse_dynamics`` on ``robot.system`` returns)."""
    tau = rigid(robot, params, q, qd, qdd) + joint_spring_torque(robot, params, q)
    return tau - joint_friction_force(robot, params, q, qd)


def _derivative_through_inverse_dynamics(value):
    """Forward dynamics with the value of ``value`` and the derivative of the implicit
    equation ID(p, q, q̇, q̈) = τ at q̈ = FD(p, q, q̇, τ):

        dq̈ = M⁻¹ (dτ − ∂ID/∂(p, q, q̇) · (dp, dq, dq̇)),

    ID = RNEA + τ_s − Q_nc, all three looped: q̈ by the articulated-body algorithm, the
    Newton–Euler passes differentiated by ``jax.jvp`` and M by the composite-body passes,
    one Cholesky factorisation shared by every tangent of a ``jacfwd``. Newton–Euler
    differentiates more cheaply than the articulated-body recursion (Carpentier & Mansard,
    RSS 2018, compute the ABA derivatives the same way); higher orders differentiate
    this rule, whose values are looped, so they compile in seconds.
    """

    @functools.partial(jax.custom_jvp, nondiff_argnums=(0,))
    def f(robot, params, q, qd, tau):
        return value(robot, params, q, qd, tau)

    @f.defjvp
    def f_jvp(robot, primals, tangents):
        params, q, qd, tau = primals
        dparams, dq, dqd, dtau = tangents
        acc = _auto_looped_forward_dynamics(robot, params, q, qd, tau)

        def inverse(p, q_, qd_):
            return joint_space_inverse_dynamics(looped_inverse_dynamics, robot, p, q_, qd_, acc)

        _, d_id = jax.jvp(inverse, (params, q, qd), (dparams, dq, dqd))
        M = looped_mass_matrix(robot, params, q)
        return acc, lapack_cholesky_solve(M, dtau - d_id).astype(acc.dtype)

    return f


_auto_looped_forward_dynamics = _derivative_through_inverse_dynamics(looped_forward_dynamics)
_auto_forward_dynamics = _derivative_through_inverse_dynamics(_unrolled_forward_dynamics)


@eager_jit
def crba(robot: Robot, params: RobotParams, q, *, method: str = "auto"):
    """Mass matrix M(q) by the composite-rigid-body algorithm, shape ``(n, n)``.

    ``method``: ``"unrolled"`` (every body's arithmetic written out as scalars:
    the fastest on a batch of states), ``"looped"`` (``lax.scan`` over the bodies,
    :mod:`rbx.robots._looped`: compile time independent of their number, and the
    fastest for one state) or ``"auto"``: where :func:`rbx.robots._looped.uses_loops`
    unrolls (under a caller's ``jit``/``vmap``, up to ``UNROLLED_MAX_BODIES`` moving
    bodies), the unrolled value with the *looped* derivative (``jax.jvp``, ``jacfwd``,
    ``grad`` and the value they return trace the loops, whose derivatives compile in
    seconds); elsewhere (an eager call, larger trees) the loops. The paths agree to
    rounding; ``"unrolled"`` differentiates the unrolled graph.
    """
    q = jnp.asarray(q)
    if uses_loops(robot, method):
        return looped_mass_matrix(robot, params, q)
    if method == "auto":
        return _auto_mass_matrix(robot, params, q)
    return _unrolled_mass_matrix(robot, params, q)


@eager_jit
def rnea(robot: Robot, params: RobotParams, q, qd, qdd, *, method: str = "auto"):
    """Rigid-body inverse dynamics τ = M q̈ + C q̇ + G by Newton–Euler, shape ``(n,)``.

    Joint springs, damping and friction are not included (as in Pinocchio's
    ``rnea``); ``rbx.inverse_dynamics`` on ``robot.system`` returns
    τ + τ_s − Q_nc with τ_s the springs' torque. ``method`` as in :func:`crba`.
    """
    q, qd, qdd = jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd)
    if uses_loops(robot, method):
        return looped_inverse_dynamics(robot, params, q, qd, qdd)
    if method == "auto":
        return _auto_inverse_dynamics(robot, params, q, qd, qdd)
    return _unrolled_inverse_dynamics(robot, params, q, qd, qdd)


@eager_jit
def recursive_forward_dynamics(robot: Robot, params: RobotParams, q, qd, tau, *, method="auto"):
    """Joint accelerations q̈ from M q̈ = τ + Q_nc − τ_s − h, shape ``(n,)``.

    The same equation as ``rbx.forward_dynamics`` on the robot's energies,
    computed recursively; Q_nc is the joint damping and Coulomb friction, τ_s the
    joint springs' torque Eᵀ (k ⊙ (θ − θ_s)) (their part of G) and h the
    rigid-body bias (Newton–Euler at q̈ = 0). Unrolled: CRBA + Newton–Euler + an
    unrolled Cholesky, written out as scalars; looped: the O(n) articulated-body
    algorithm (the looped CRBA and a Cholesky solve when mimic joints couple
    bodies). ``method`` as in :func:`crba`, except the derivative under ``"auto"``
    (unrolled or looped value): that of the implicit equation ID(p, q, q̇, q̈) = τ,
    dq̈ = M⁻¹ (dτ − ∂ID/∂(p, q, q̇) · (dp, dq, dq̇)), by the looped Newton–Euler passes.
    """
    q, qd = jnp.asarray(q), jnp.asarray(qd)
    tau = jnp.broadcast_to(jnp.asarray(tau, qd.dtype), qd.shape)
    if method == "auto":
        if uses_loops(robot, method):
            return _auto_looped_forward_dynamics(robot, params, q, qd, tau)
        return _auto_forward_dynamics(robot, params, q, qd, tau)
    if uses_loops(robot, method):
        return looped_forward_dynamics(robot, params, q, qd, tau)
    return _unrolled_forward_dynamics(robot, params, q, qd, tau)
