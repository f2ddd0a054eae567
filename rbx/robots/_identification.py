"""Identification of a robot's inertial parameters and joint terms.

**Inertial parameters.** Each moving body b (``robot.bodies[1:]``, links merged
by fixed joints) has ten, in its own frame and Pinocchio's order
(``Inertia.toDynamicParameters``),

    π_b = [m, h_x, h_y, h_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]

with h = m c the first moment [kg·m] and I the rotational inertia about the
body-frame origin [kg·m²]. Each moving joint j adds its viscous damping d_j,
Coulomb friction f_j and armature a_j. The full vector is

    θ = [π_1, …, π_{B−1}, d, f, a],   P = 10 (B − 1) + 3 n_m entries.

**Regressor.** The motor torque is linear in θ,

    τ − τ_s(q) = M(q) q̈ + C(q, q̇) q̇ + G_g(q) + Eᵀ (d ⊙ θ̇ + f ⊙ sign θ̇) = Y(q, q̇, q̈) θ,

with G_g the gravity torque and τ_s = Eᵀ (k ⊙ (θ − θ_s)) the joint springs'
(``params.stiffness``, ``params.spring_reference``: known, not part of θ; zero
for a URDF),

and Y is built by the Newton–Euler recursion (:func:`torque_regressor`): each
body's wrench is linear in its π_b, and its Jacobian Φ_b = ∂F_b/∂π_b is taken by
forward-mode autodiff (exact), then projected onto the joint screws above it.
Y θ + τ_s equals :func:`motor_torque` (:func:`rbx.robots.rnea` plus the joint
terms and the springs).

**Base parameters.** Some columns of Y are zero or linear combinations of
others for every state (a body's mass never acts on the first joint of a
vertical axis, a child's mass regroups into its parent's inertia). From a
stacked regressor W at random states, the columns are scanned in order and a
column is kept when it is independent of those kept before it (Gram–Schmidt
with a relative tolerance); with W = [W_1 W_2] Π, W_2 = W_1 R, the base
parameters are β = K θ = θ_1 + R θ_2 and τ = Y_1 β exactly, Y_1 = Y[:, kept].

**Physical consistency.** The pseudo-inertia
J = [[½ tr(I) 𝟙 − I, h], [hᵀ, m]] (4×4) is positive definite exactly when
m > 0 and the inertia about the centre of mass has positive principal moments
obeying the strict triangle inequality (the inertia of some positive mass
density). A massless body (π = 0, a pure frame a model may carry) is
physically consistent too (:func:`is_physically_consistent`), but J = 0 has
no log-Cholesky point; :func:`log_cholesky_from_inertial` gives it the finite
point of a 1e-12 kg body (``MASSLESS_FLOOR``). Rucker & Wensing (2022)
parameterise J = U Uᵀ with

    U = e^α [[e^{d₁}, s₁₂, s₁₃, t₁], [0, e^{d₂}, s₂₃, t₂], [0, 0, e^{d₃}, t₃], [0, 0, 0, 1]],

ten unconstrained numbers z = [α, d₁, d₂, d₃, s₁₂, s₂₃, s₁₃, t₁, t₂, t₃] per
body, so every z gives a physically valid body.

**Fits.** :func:`fit_inertial_parameters` solves the equation-error least
squares of β and reports Gauss–Newton intervals
(:func:`rbx.identification.gauss_newton_uncertainty`), then refines a
physically consistent θ in the log-Cholesky coordinates (Levenberg–Marquardt)
whose base parameters K θ fit the same torques.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..core import Array, descend, least_squares
from ..identification import (
    Estimate,
    FourierCoefficients,
    confidence_interval,
    fourier_trajectory,
    gauss_newton_uncertainty,
)
from ._lagrangian import _frames, joint_spring_torque
from ._model import PRISMATIC, Robot, RobotParams, body_inertias
from ._recursive import rnea

INERTIAL_NAMES = ("m", "hx", "hy", "hz", "Ixx", "Ixy", "Iyy", "Ixz", "Iyz", "Izz")
JOINT_TERMS = ("damping", "friction", "armature")
# (i, j) of I for π entries 4..9
_I_INDEX = ((0, 0), (0, 1), (1, 1), (0, 2), (1, 2), (2, 2))


# ---------------------------------------------------------------------------
# parameter vectors


def _body_links(robot: Robot) -> list[int]:
    """Index of each moving body's first link (the child link of its joint)."""
    out = []
    for body in robot.bodies[1:]:
        out.append(robot.link_joint.index(body.joint))
    return out


def parameter_names(robot: Robot) -> tuple[str, ...]:
    """Names of θ: ``"m[link]"`` … ``"Izz[link]"`` per body (its first link), then
    ``"damping[joint]"``, ``"friction[joint]"``, ``"armature[joint]"``, length P."""
    names = []
    for li in _body_links(robot):
        names += [f"{k}[{robot.link_names[li]}]" for k in INERTIAL_NAMES]
    for term in JOINT_TERMS:
        names += [f"{term}[{j}]" for j in robot.moving_joint_names]
    return tuple(names)


def inertial_from_body(mass, h, I) -> Array:
    """π = [m, h, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz] from (m, h, I), shape ``(…, 10)``."""
    I = jnp.asarray(I)
    parts = [jnp.asarray(mass)[..., None], jnp.asarray(h)]
    parts.append(jnp.stack([I[..., i, j] for i, j in _I_INDEX], -1))
    return jnp.concatenate(parts, -1)


def body_from_inertial(pi):
    """(m ``(…,)``, h ``(…, 3)``, I ``(…, 3, 3)``) from π ``(…, 10)``."""
    pi = jnp.asarray(pi)
    m, h = pi[..., 0], pi[..., 1:4]
    xx, xy, yy, xz, yz, zz = (pi[..., 4 + k] for k in range(6))
    I = jnp.stack(
        [jnp.stack([xx, xy, xz], -1), jnp.stack([xy, yy, yz], -1), jnp.stack([xz, yz, zz], -1)],
        -2,
    )
    return m, h, I


def inertial_parameters(robot: Robot, params: RobotParams) -> Array:
    """π of every moving body (merged links, body frame, about its origin), ``(B − 1, 10)``."""
    mass, h, I = body_inertias(robot, params)
    return inertial_from_body(mass[1:], h[1:], I[1:])


def joint_parameters(params: RobotParams) -> Array:
    """[d, f, a] of every moving joint, ``(n_m, 3)`` (damping, Coulomb friction, armature)."""
    return jnp.stack([params.damping, params.friction, params.armature], -1)


def parameter_vector(robot: Robot, params: RobotParams) -> Array:
    """θ = [π_1, …, π_{B−1}, d, f, a], shape ``(P,)`` (see module docstring)."""
    return jnp.concatenate(
        [
            inertial_parameters(robot, params).reshape(-1),
            params.damping,
            params.friction,
            params.armature,
        ]
    )


def with_inertial_parameters(robot: Robot, params: RobotParams, pi, joint=None) -> RobotParams:
    """params with body b's inertia π_b placed on its first link (the others of the body
    set to zero), and optionally the joint terms ``joint`` ``(n_m, 3)`` = [d, f, a].

    Inverse of :func:`inertial_parameters` (and :func:`joint_parameters`): the link
    gets m, c = h/m and I_c = I − m (|c|² 𝟙 − c cᵀ) (c = 0, I_c = I where m = 0).
    The base body's links keep their values (they never move).
    """
    pi = jnp.asarray(pi, params.com.dtype)
    m, h, I = body_from_inertial(pi)
    pos = m > 0
    ms = jnp.where(pos, m, 1.0)
    c = jnp.where(pos[:, None], h / ms[:, None], 0.0)
    eye = jnp.eye(3, dtype=pi.dtype)
    Ic = I - m[:, None, None] * (
        jnp.sum(c * c, -1)[:, None, None] * eye - c[:, :, None] * c[:, None, :]
    )
    seg = np.asarray(robot.link_body)
    moving = seg > 0
    mass = jnp.where(moving, 0.0, params.mass)
    com = jnp.where(moving[:, None], 0.0, params.com)
    inertia = jnp.where(moving[:, None, None], 0.0, params.inertia)
    first = np.asarray(_body_links(robot))
    mass = mass.at[first].set(m)
    com = com.at[first].set(c)
    inertia = inertia.at[first].set(Ic)
    out = params.replace(mass=mass, com=com, inertia=inertia)
    if joint is not None:
        joint = jnp.asarray(joint, pi.dtype)
        out = out.replace(damping=joint[:, 0], friction=joint[:, 1], armature=joint[:, 2])
    return out


def params_from_vector(robot: Robot, params: RobotParams, theta) -> RobotParams:
    """params with every inertial and joint number taken from θ ``(P,)``."""
    nb = len(robot.bodies) - 1
    theta = jnp.asarray(theta)
    pi = theta[: 10 * nb].reshape(nb, 10)
    joint = theta[10 * nb :].reshape(3, nb).T
    return with_inertial_parameters(robot, params, pi, joint)


# ---------------------------------------------------------------------------
# regressor


def motor_torque(robot: Robot, params: RobotParams, q, qd, qdd) -> Array:
    """τ = M q̈ + C q̇ + G + Eᵀ (d ⊙ θ̇ + f ⊙ sign θ̇) [N·m or N], shape ``(n,)``.

    The torque a motor applies along (q, q̇, q̈): :func:`rbx.robots.rnea`
    (armature included) plus the joint damping and Coulomb friction it overcomes
    and the joint springs' torque τ_s = Eᵀ (k ⊙ (θ − θ_s)) it holds (G includes it).
    """
    tau = rnea(robot, params, q, qd, qdd)
    E = jnp.asarray(robot.mimic_matrix(), tau.dtype)
    rate = E @ jnp.asarray(qd, tau.dtype)
    spring = joint_spring_torque(robot, params, jnp.asarray(q, tau.dtype))
    return tau + E.T @ (params.damping * rate + params.friction * jnp.sign(rate)) + spring


def _body_wrench(pi, w, v, dw, dv):
    """F = 𝕀 A + V ×* 𝕀 V in the body frame for π ``(10,)``: (n, f) stacked, ``(6,)``.

    𝕀 (ω, v) = (I ω + h × v, m v − h × ω) (momentum about the body origin).
    """
    m, h, I = body_from_inertial(pi)
    Lw = I @ w + jnp.cross(h, v)
    Lv = m * v - jnp.cross(h, w)
    n = I @ dw + jnp.cross(h, dv) + jnp.cross(w, Lw) + jnp.cross(v, Lv)
    f = m * dv - jnp.cross(h, dw) + jnp.cross(w, Lv)
    return jnp.concatenate([n, f])


def _to_body(R, p, w, v):
    """A twist (or spatial acceleration) at the world origin, in the body frame (R, p)."""
    return R.T @ w, R.T @ (v + jnp.cross(w, p))


def torque_regressor(robot: Robot, params: RobotParams, q, qd, qdd) -> Array:
    """Y(q, q̇, q̈) with τ = Y θ + τ_s (see :func:`motor_torque`; τ_s the joint
    springs' torque, known, not in θ), shape ``(n, P)``.

    Recursive Newton–Euler: world twists V_b = V_p + S_b θ̇_b and spatial
    accelerations A_b = A_p + (V_b × S_b) θ̇_b + S_b θ̈_b (A_base = (0, −g)),
    taken to each body's frame; the body wrench F_b = 𝕀_b A_b + V_b ×* 𝕀_b V_b is
    linear in π_b, F_b = Φ_b π_b with Φ_b = ∂F_b/∂π_b (forward-mode autodiff,
    exact), and τ_k = Σ_{b ⪰ k} S_k⁽ᵇ⁾ · Φ_b π_b over the bodies b at or below
    joint k, S_k⁽ᵇ⁾ the screw of k in b's frame; the joint terms add
    θ̈, θ̇ and sign θ̇ columns, all mapped by Eᵀ. Only ``params.gravity`` is used.
    Batch over states with ``jax.vmap``; :func:`stacked_regressor` does it jitted.
    """
    q = jnp.asarray(q)
    dt = jnp.result_type(q, qd, qdd, params.gravity)
    q, qd, qdd = (jnp.asarray(x, dt) for x in (q, qd, qdd))
    R, p, axis = _frames(robot, q)
    nb = len(robot.bodies) - 1
    z3 = jnp.zeros(3, dt)
    V, A, S = [(z3, z3)], [(z3, -jnp.asarray(params.gravity, dt))], [None]
    rd, rdd = [None], [None]
    for b, body in enumerate(robot.bodies[1:], start=1):
        rd.append(body.multiplier * qd[body.coordinate])
        rdd.append(body.multiplier * qdd[body.coordinate])
        if body.kind == PRISMATIC:
            Sw, Sv = z3, axis[b]
        else:
            Sw, Sv = axis[b], jnp.cross(p[b], axis[b])
        S.append((Sw, Sv))
        (w0, v0), (a0, b0) = V[body.parent], A[body.parent]
        w, v = w0 + rd[b] * Sw, v0 + rd[b] * Sv
        V.append((w, v))
        A.append(
            (
                a0 + rd[b] * jnp.cross(w, Sw) + rdd[b] * Sw,
                b0 + rd[b] * (jnp.cross(w, Sv) + jnp.cross(v, Sw)) + rdd[b] * Sv,
            )
        )
    zero = jnp.zeros(10, dt)
    blocks = [[zero] * nb for _ in range(robot.n_q)]
    joint = [[jnp.zeros(3 * nb, dt)] for _ in range(robot.n_q)]
    pi0 = jnp.asarray([1.0, 0, 0, 0, 1, 0, 1, 0, 0, 1], dt)
    for b, body in enumerate(robot.bodies[1:], start=1):
        args = _to_body(R[b], p[b], *V[b]) + _to_body(R[b], p[b], *A[b])
        Phi = jax.jacfwd(_body_wrench)(pi0, *args)  # (6, 10): exact, F is linear in π
        k = b
        while k > 0:
            Sk = jnp.concatenate(_to_body(R[b], p[b], *S[k]))
            kb = robot.bodies[k]
            blocks[kb.coordinate][b - 1] = blocks[kb.coordinate][b - 1] + kb.multiplier * (Sk @ Phi)
            k = kb.parent
        unit = np.zeros((3, 3 * nb))
        unit[[0, 1, 2], [b - 1, nb + b - 1, 2 * nb + b - 1]] = body.multiplier
        terms = jnp.stack([rd[b], jnp.sign(rd[b]), rdd[b]]) @ jnp.asarray(unit, dt)
        joint[body.coordinate].append(terms)
    return jnp.stack([jnp.concatenate(blocks[c] + [sum(joint[c])]) for c in range(robot.n_q)])


@functools.lru_cache(maxsize=32)
def _batched_regressor(robot: Robot):
    return jax.jit(
        jax.vmap(
            lambda P, q, qd, qdd: torque_regressor(robot, P, q, qd, qdd), in_axes=(None, 0, 0, 0)
        )
    )


def stacked_regressor(robot: Robot, params: RobotParams, q, qd, qdd) -> Array:
    """Y at T states ``(T, n)`` each, stacked to ``(T·n, P)`` (rows: state-major), jitted."""
    Y = _batched_regressor(robot)(params, jnp.asarray(q), jnp.asarray(qd), jnp.asarray(qdd))
    return Y.reshape(-1, Y.shape[-1])


# ---------------------------------------------------------------------------
# base parameters


@dataclasses.dataclass(frozen=True, eq=False)
class BaseParameters:
    """The identifiable combinations β = K θ of a robot's parameters.

    Attributes:
        rank: r, the rank of the stacked regressor.
        independent: indices of the r kept columns of Y (τ = Y[:, independent] β).
        K: the map β = K θ, shape ``(r, P)`` (identity on the kept columns).
        names: names of θ, length P.
        base_names: one readable combination per β, e.g. ``"Izz[l1] + 0.18·m[l2]"``.
        unidentifiable: names of the θ entries that enter no combination
            (their columns of Y are zero: they never affect the torque).
        singular_values: of the column-normalised stacked regressor, descending ``(P,)``.
    """

    rank: int
    independent: np.ndarray
    K: np.ndarray
    names: tuple[str, ...]
    base_names: tuple[str, ...]
    unidentifiable: tuple[str, ...]
    singular_values: np.ndarray

    def base(self, theta) -> Array:
        """β = K θ, shape ``(…, r)``."""
        return jnp.asarray(theta) @ jnp.asarray(self.K, jnp.asarray(theta).dtype).T

    def base_regressor(self, Y) -> Array:
        """Y_base = Y[..., independent], with Y θ = Y_base K θ."""
        return jnp.asarray(Y)[..., np.asarray(self.independent)]


def _combination_name(names, row, *, digits: int = 4) -> str:
    terms = []
    for name, w in zip(names, row, strict=True):
        if w == 0:
            continue
        if abs(w - 1) < 1e-12:
            terms.append(("+", name))
        elif abs(w + 1) < 1e-12:
            terms.append(("-", name))
        else:
            terms.append(("+" if w > 0 else "-", f"{abs(w):.{digits}g}·{name}"))
    text = terms[0][1] if terms[0][0] == "+" else "-" + terms[0][1]
    return text + "".join(f" {s} {t}" for s, t in terms[1:])


def base_parameters_from_regressor(W, names, *, rtol: float = 1e-8) -> BaseParameters:
    """Base parameters of a stacked regressor W ``(N, P)`` (NumPy; see module docstring).

    Column j is kept when the part of its unit-normalised column orthogonal to the
    kept ones has norm > ``rtol``; R is the least-squares W_1 R = W_2, with entries
    below 1e-9 relative set to zero.
    """
    W = np.asarray(W, float)
    N, P = W.shape
    if len(names) != P:
        raise ValueError(f"{len(names)} names for a regressor with {P} columns")
    if N < P:
        raise ValueError(f"the stacked regressor needs at least P = {P} rows, got {N}")
    norms = np.linalg.norm(W, axis=0)
    scale = norms.max()
    Wn = W / np.where(norms > 0, norms, 1.0)
    Q = np.zeros((N, 0))
    kept = []
    for j in range(P):
        if norms[j] <= rtol * scale:
            continue
        v = Wn[:, j] - Q @ (Q.T @ Wn[:, j])
        v = v - Q @ (Q.T @ v)  # re-orthogonalise
        nv = np.linalg.norm(v)
        if nv > rtol:
            kept.append(j)
            Q = np.concatenate([Q, (v / nv)[:, None]], 1)
    kept = np.asarray(kept, int)
    rest = np.setdiff1d(np.arange(P), kept)
    W1 = W[:, kept]
    R = np.linalg.lstsq(W1, W[:, rest], rcond=None)[0] if rest.size else np.zeros((len(kept), 0))
    R[np.abs(R) < 1e-9 * max(1.0, np.abs(R).max(initial=0.0))] = 0.0
    K = np.zeros((len(kept), P))
    K[np.arange(len(kept)), kept] = 1.0
    K[:, rest] = R
    used = np.abs(K).sum(0) > 0
    sv = np.linalg.svd(Wn, compute_uv=False)
    return BaseParameters(
        rank=len(kept),
        independent=kept,
        K=K,
        names=tuple(names),
        base_names=tuple(_combination_name(names, row) for row in K),
        unidentifiable=tuple(n for n, u in zip(names, used, strict=True) if not u),
        singular_values=sv,
    )


def random_robot_states(robot: Robot, n: int, *, seed: int = 0, rate: float = 1.0):
    """n random (q, q̇, q̈), each ``(n, n_q)``: q uniform within the joint limits (±π where
    unbounded), q̇ and q̈ uniform in [−rate, rate]."""
    rng = np.random.default_rng(seed)
    lo = np.where(np.isfinite(robot.limits.lower), robot.limits.lower, -np.pi)
    hi = np.where(np.isfinite(robot.limits.upper), robot.limits.upper, np.pi)
    q = rng.uniform(lo, hi, (n, robot.n_q))
    qd = rng.uniform(-rate, rate, (n, robot.n_q))
    qdd = rng.uniform(-rate, rate, (n, robot.n_q))
    return q, qd, qdd


def base_parameters(
    robot: Robot,
    params: RobotParams | None = None,
    *,
    n_samples: int = 200,
    seed: int = 0,
    rtol: float = 1e-8,
) -> BaseParameters:
    """Base parameters of a robot from its regressor at ``n_samples`` random states.

    Random states excite every combination that any motion can excite, so the
    result is the structural base set (it does not depend on a trajectory).
    Only ``params.gravity`` matters (default ``robot.params``).
    """
    params = robot.params if params is None else params
    q, qd, qdd = random_robot_states(robot, n_samples, seed=seed)
    W = stacked_regressor(robot, params, q, qd, qdd)
    if W.dtype != jnp.float64:
        raise ValueError(
            "base_parameters needs float64 (jax.config.update('jax_enable_x64', True)): "
            f"the rank decision at rtol={rtol:g} is below float32's resolution"
        )
    return base_parameters_from_regressor(np.asarray(W), parameter_names(robot), rtol=rtol)


# ---------------------------------------------------------------------------
# pseudo-inertia and log-Cholesky


def pseudo_inertia(pi) -> Array:
    """J = [[½ tr(I) 𝟙 − I, h], [hᵀ, m]] from π ``(…, 10)``, shape ``(…, 4, 4)``."""
    m, h, I = body_from_inertial(pi)
    eye = jnp.eye(3, dtype=I.dtype)
    S = 0.5 * jnp.trace(I, axis1=-2, axis2=-1)[..., None, None] * eye - I
    top = jnp.concatenate([S, h[..., :, None]], -1)
    bottom = jnp.concatenate([h, m[..., None]], -1)[..., None, :]
    return jnp.concatenate([top, bottom], -2)


def inertial_from_pseudo(J) -> Array:
    """π from the pseudo-inertia J ``(…, 4, 4)``: I = tr(Σ) 𝟙 − Σ, Σ = J[:3, :3]."""
    J = jnp.asarray(J)
    S = J[..., :3, :3]
    I = jnp.trace(S, axis1=-2, axis2=-1)[..., None, None] * jnp.eye(3, dtype=J.dtype) - S
    return inertial_from_body(J[..., 3, 3], J[..., :3, 3], I)


def inertial_from_log_cholesky(z) -> Array:
    """π from log-Cholesky coordinates z ``(…, 10)`` = [α, d₁, d₂, d₃, s₁₂, s₂₃, s₁₃, t₁,
    t₂, t₃]: J = U Uᵀ (see module docstring), always physically valid."""
    z = jnp.asarray(z)
    a, d1, d2, d3, s12, s23, s13, t1, t2, t3 = (z[..., k] for k in range(10))
    zero, one = jnp.zeros_like(a), jnp.ones_like(a)
    U = (
        jnp.stack(
            [
                jnp.stack([jnp.exp(d1), s12, s13, t1], -1),
                jnp.stack([zero, jnp.exp(d2), s23, t2], -1),
                jnp.stack([zero, zero, jnp.exp(d3), t3], -1),
                jnp.stack([zero, zero, zero, one], -1),
            ],
            -2,
        )
        * jnp.exp(a)[..., None, None]
    )
    return inertial_from_pseudo(U @ jnp.swapaxes(U, -1, -2))


# A massless body (π = 0, J = 0) has no log-Cholesky point (log 0); it maps to the
# point of J = MASSLESS_FLOOR · 𝟙₄: m = 1e-12 kg, c = 0, I = 2e-12 𝟙 kg·m² about
# the origin, z = [½ ln 1e-12, 0, …, 0] (finite, with finite derivatives).
MASSLESS_FLOOR = 1e-12


def log_cholesky_from_inertial(pi) -> Array:
    """z with :func:`inertial_from_log_cholesky` (z) = π, for π whose pseudo-inertia is
    positive definite, shape ``(…, 10)``.

    U Uᵀ = J with U upper triangular: U = X L X, L = chol(X J X), X the exchange matrix.
    A massless body (π = 0 exactly, physically consistent but not representable:
    e^α > 0) gets the finite z of J = ``MASSLESS_FLOOR`` · 𝟙₄ (m = 1e-12 kg,
    I = 2e-12 𝟙 kg·m²), with zero derivative with respect to π there. Any other π
    whose pseudo-inertia is not positive definite gives NaN.
    """
    J = pseudo_inertia(pi)
    massless = jnp.all(jnp.asarray(pi) == 0, axis=-1)
    J = jnp.where(massless[..., None, None], MASSLESS_FLOOR * jnp.eye(4, dtype=J.dtype), J)
    X = jnp.eye(4, dtype=J.dtype)[::-1]
    U = X @ jnp.linalg.cholesky(X @ J @ X) @ X
    e = U[..., 3, 3]
    a = jnp.log(e)
    Un = U / e[..., None, None]
    return jnp.stack(
        [
            a,
            jnp.log(Un[..., 0, 0]),
            jnp.log(Un[..., 1, 1]),
            jnp.log(Un[..., 2, 2]),
            Un[..., 0, 1],
            Un[..., 1, 2],
            Un[..., 0, 2],
            Un[..., 0, 3],
            Un[..., 1, 3],
            Un[..., 2, 3],
        ],
        -1,
    )


def is_physically_consistent(pi, *, tol: float = 0.0) -> np.ndarray:
    """Whether each body is physical: its pseudo-inertia is positive definite,
    λ_min(J) > tol·λ_max(J), or the body is massless (π = 0: no mass, no first
    moment, no inertia), shape ``(…,)``."""
    pi = np.asarray(pi)
    ev = np.linalg.eigvalsh(np.asarray(pseudo_inertia(pi)))
    return (ev[..., 0] > tol * np.abs(ev[..., -1])) | np.all(pi == 0, axis=-1)


# ---------------------------------------------------------------------------
# fits


class RobotFit(NamedTuple):
    """Equation-error fit of a robot's parameters.

    Attributes:
        estimate: least-squares base parameters β̂ with Gauss–Newton uncertainty
            (:class:`rbx.identification.Estimate`, shape ``(r,)``).
        lower, upper: 95 % (or ``level``) interval of β, each ``(r,)``.
        theta_consistent: a physically consistent θ ``(P,)`` (log-Cholesky bodies,
            non-negative joint terms) fitted to the same torques.
        base_consistent: K θ_consistent ``(r,)``.
        rms_ls, rms_consistent: torque RMS residual of each [N·m].
    """

    estimate: Estimate
    lower: Array
    upper: Array
    theta_consistent: Array
    base_consistent: Array
    rms_ls: Array
    rms_consistent: Array


def base_least_squares(Wb, tau, *, level: float = 0.95):
    """β̂ = argmin ‖τ − W_b β‖² with Gauss–Newton uncertainty (jit/vmap-able).

    Args:
        Wb: stacked base regressor ``(N, r)``; tau: stacked torques ``(N,)``.

    Returns:
        ``(Estimate, lower, upper)``: :func:`rbx.identification.gauss_newton_uncertainty`
        (σ̂² = ‖r‖²/(N − r), Cov = σ̂² (W_bᵀ W_b)⁻¹) and the ``level`` interval.
    """
    beta = jnp.linalg.lstsq(Wb, tau)[0]
    est = gauss_newton_uncertainty(tau - Wb @ beta, -Wb, beta)
    lo, hi = confidence_interval(est, level)
    return est, lo, hi


_SOFTPLUS_FLOOR = 0.5


def consistent_start(robot: Robot, params: RobotParams, *, eps: float = 1e-6):
    """Unconstrained start of the consistent fit from (possibly degenerate) params.

    Returns ``(z, w, s)``: log-Cholesky bodies z ``(B − 1, 10)`` (each pseudo-inertia
    shifted by eps·max(1, tr J)·𝟙 to be positive definite), and joint terms
    x = s softplus(w) ``(3 n_m,)`` with scales s = max(x₀, 0.01) and w at least
    softplus⁻¹(0.5) (so that a zero prior does not start on softplus's flat tail).
    """
    J = pseudo_inertia(inertial_parameters(robot, params))
    tr = jnp.maximum(jnp.trace(J, axis1=-2, axis2=-1), 1.0)
    J = J + eps * tr[:, None, None] * jnp.eye(4, dtype=J.dtype)
    z = log_cholesky_from_inertial(inertial_from_pseudo(J))
    x0 = jnp.concatenate([params.damping, params.friction, params.armature])
    s = jnp.maximum(x0, 0.01)
    u = jnp.maximum(x0 / s, _SOFTPLUS_FLOOR)
    return z, u + jnp.log(-jnp.expm1(-u)), s


def consistent_vector(z, w, s) -> Array:
    """θ from log-Cholesky bodies z ``(B − 1, 10)`` and joint terms s softplus(w)."""
    return jnp.concatenate([inertial_from_log_cholesky(z).reshape(-1), s * jax.nn.softplus(w)])


@functools.partial(jax.jit, static_argnames=("steps",))
def _consistent_fit(Rb, beta, K, z0, w0, s, prior, sigma, n_rows, *, steps):
    """LM on ‖R_b (K θ(x) − β̂)‖²/σ̂² + λ N ‖x − x₀‖² (= the torque cost up to a constant)."""
    nz = z0.size
    x0 = jnp.concatenate([z0.reshape(-1), w0])
    sq = jnp.sqrt(prior * n_rows)

    def residual(x):
        th = consistent_vector(x[:nz].reshape(z0.shape), x[nz:], s)
        return jnp.concatenate([Rb @ (K @ th - beta) / sigma, sq * (x - x0)])

    x, _ = least_squares(residual, x0, method="gauss_newton", steps=steps, learning_rate=0.0)
    return consistent_vector(x[:nz].reshape(z0.shape), x[nz:], s)


_base_least_squares = jax.jit(base_least_squares, static_argnames=("level",))


def fit_inertial_parameters(
    robot: Robot,
    basis: BaseParameters,
    q,
    qd,
    qdd,
    tau,
    *,
    prior: RobotParams | None = None,
    prior_weight: float = 1e-6,
    steps: int = 300,
    level: float = 0.95,
) -> RobotFit:
    """Equation-error fit of the base parameters and a physically consistent θ.

    1. Least squares β̂ = argmin ‖τ − Y_base β‖² over the stacked samples, with
       Gauss–Newton covariance σ̂² (Y_baseᵀ Y_base)⁻¹ and ``level`` intervals
       (:func:`base_least_squares`; calibrated for independent, equal-variance
       torque noise and exact states).
    2. Levenberg–Marquardt (``steps`` iterations) over log-Cholesky bodies and
       softplus joint terms x (:func:`consistent_start`) of
       ‖(τ − Y θ(x))/σ̂‖² + λ N ‖x − x₀‖², x₀ from ``prior`` (default
       ``robot.params``), λ = ``prior_weight``: a weak pull that fixes the
       directions the data leave free, so θ is physical and K θ fits the torques.
       Since ‖τ − Y θ‖² = ‖τ − Y_b β̂‖² + ‖R_b (K θ − β̂)‖² (Y_b = Q_b R_b), the
       iterations run on the r-dimensional second term.

    The joint springs (``prior.stiffness``, ``prior.spring_reference``) are
    known: their torque is subtracted from ``tau`` before the fit.

    Args:
        q, qd, qdd, tau: samples, each ``(T, n)`` [rad, rad/s, rad/s², N·m].
        basis: from :func:`base_parameters`.
    """
    q, qd, qdd, tau = (jnp.asarray(x) for x in (q, qd, qdd, tau))
    for name, x in (("qd", qd), ("qdd", qdd), ("tau", tau)):
        if x.shape != q.shape:
            raise ValueError(f"{name} has shape {x.shape}, q has {q.shape}")
    if q.ndim != 2 or q.shape[1] != robot.n_q:
        raise ValueError(f"q must have shape (T, {robot.n_q}), got {q.shape}")
    if q.shape[0] * robot.n_q <= basis.rank:
        raise ValueError(f"{q.shape[0]} samples are too few for {basis.rank} base parameters")
    for name, x in (("q", q), ("qd", qd), ("qdd", qdd), ("tau", tau)):
        if not np.all(np.isfinite(np.asarray(x))):
            raise ValueError(f"{name} has non-finite entries")
    prior = robot.params if prior is None else prior
    W = stacked_regressor(robot, prior, q, qd, qdd)
    springs = jax.vmap(lambda x: joint_spring_torque(robot, prior, x))(q.astype(W.dtype))
    t = (tau - springs).reshape(-1)  # the springs are known: Y θ = τ − τ_s
    est, lo, hi = _base_least_squares(basis.base_regressor(W), t, level=level)
    z0, w0, s = consistent_start(robot, prior)
    dt = W.dtype
    sigma = jnp.sqrt(jnp.maximum(est.sigma2, jnp.finfo(dt).tiny))
    Rb = jnp.linalg.qr(basis.base_regressor(W), mode="r")
    th = _consistent_fit(
        Rb,
        est.theta,
        jnp.asarray(basis.K, dt),
        z0.astype(dt),
        w0.astype(dt),
        s.astype(dt),
        jnp.asarray(prior_weight, dt),
        sigma,
        t.shape[0],
        steps=steps,
    )
    rms = lambda e: jnp.sqrt(jnp.mean(e**2))
    return RobotFit(
        estimate=est,
        lower=lo,
        upper=hi,
        theta_consistent=th,
        base_consistent=basis.base(th),
        rms_ls=rms(t - basis.base_regressor(W) @ est.theta),
        rms_consistent=rms(t - W @ th),
    )


# ---------------------------------------------------------------------------
# excitation


class RobotExcitation(NamedTuple):
    """Score of an excitation: log det(Y_bᵀ Y_b / T) of the base parameters, and the
    worst relative limit violation (0: within every limit)."""

    logdet: Array
    max_violation: Array


def _limits(robot: Robot, q_limits, qd_max, tau_max, dtype):
    lo = robot.limits.lower if q_limits is None else np.asarray(q_limits, float)[:, 0]
    hi = robot.limits.upper if q_limits is None else np.asarray(q_limits, float)[:, 1]
    qd_max = robot.limits.velocity if qd_max is None else np.broadcast_to(qd_max, (robot.n_q,))
    tau_max = robot.limits.effort if tau_max is None else np.broadcast_to(tau_max, (robot.n_q,))
    for name, x in (("q_limits", np.stack([lo, hi])), ("qd_max", qd_max), ("tau_max", tau_max)):
        if not np.all(np.isfinite(x)):
            raise ValueError(f"{name} must be finite for every joint, got {np.asarray(x).tolist()}")
    for name, x in (("qd_max", qd_max), ("tau_max", tau_max)):
        if not np.all(np.asarray(x) > 0):
            raise ValueError(f"{name} must be > 0 for every joint, got {np.asarray(x).tolist()}")
    if not np.all(hi > lo):
        raise ValueError("q_limits: every upper limit must exceed the lower one")
    return tuple(jnp.asarray(x, dtype) for x in (lo, hi, qd_max, tau_max))


def _excitation_terms(robot, params, idx, c, lims, base_frequency, n_samples):
    """log det(Y_bᵀ Y_b / T) and the relative violations (q, q̇, τ) of one period."""
    lo, hi, qd_max, tau_max = lims
    t = jnp.arange(n_samples, dtype=c.a.dtype) / (n_samples * base_frequency)
    q, qd, qdd = fourier_trajectory(c, t, base_frequency=base_frequency)
    Y = jax.vmap(lambda a, b, d: torque_regressor(robot, params, a, b, d))(q, qd, qdd)
    Yb = Y[..., np.asarray(idx)].reshape(-1, len(idx))
    sv = jnp.linalg.svd(Yb / jnp.sqrt(n_samples), compute_uv=False)
    logdet = 2 * jnp.sum(jnp.log(sv))
    tau = jnp.einsum("tnp,p->tn", Y, parameter_vector(robot, params))
    tau = tau + jax.vmap(lambda x: joint_spring_torque(robot, params, x))(q)
    half = 0.5 * (hi - lo)
    viol = (
        jnp.maximum(q - hi, lo - q) / half,
        jnp.abs(qd) / qd_max - 1,
        jnp.abs(tau) / tau_max - 1,
    )
    return logdet, viol


_STATIC = ("robot", "idx", "base_frequency", "n_samples")


@functools.partial(jax.jit, static_argnames=_STATIC)
def _score(robot, params, idx, c, alpha, lims, base_frequency, n_samples):
    """(log det, worst violation) of c with its harmonics scaled by alpha."""
    c = c._replace(a=alpha * c.a, b=alpha * c.b)
    logdet, viol = _excitation_terms(robot, params, idx, c, lims, base_frequency, n_samples)
    return logdet, jnp.max(jnp.stack([jnp.max(v) for v in viol]))


@functools.partial(jax.jit, static_argnames=_STATIC + ("steps", "learning_rate", "penalty"))
def _adam(robot, params, idx, c0, lims, base_frequency, n_samples, steps, learning_rate, penalty):
    def loss(c):
        logdet, viol = _excitation_terms(robot, params, idx, c, lims, base_frequency, n_samples)
        pen = sum(jnp.sum(jax.nn.relu(v) ** 2) for v in viol)
        return -logdet / len(idx) + penalty * pen / n_samples

    import optax  # imported where used: `import rbx` stays light

    d = descend(loss, c0, optax.adam(learning_rate), steps=steps)
    return d.x, d.history


def _coefficients(c, dt=None):
    dt = dt or jnp.asarray(c.a).dtype
    return FourierCoefficients(*(jnp.asarray(x, dt) for x in c))


def excitation_score(
    robot: Robot,
    params: RobotParams,
    basis: BaseParameters,
    coeffs: FourierCoefficients,
    *,
    base_frequency: float,
    n_samples: int,
    q_limits=None,
    qd_max=None,
    tau_max=None,
) -> RobotExcitation:
    """log det of the base parameters' information and the limit violation of a Fourier
    excitation sampled at ``n_samples`` points over one period (limits as in
    :func:`design_robot_excitation`)."""
    c = _coefficients(coeffs)
    lims = _limits(robot, q_limits, qd_max, tau_max, c.a.dtype)
    idx = tuple(int(i) for i in basis.independent)
    logdet, worst = _score(
        robot,
        params,
        idx,
        c,
        jnp.asarray(1.0, c.a.dtype),
        lims,
        float(base_frequency),
        int(n_samples),
    )
    return RobotExcitation(logdet, jnp.maximum(worst, 0.0))


def design_robot_excitation(
    robot: Robot,
    params: RobotParams,
    basis: BaseParameters,
    init: FourierCoefficients,
    *,
    base_frequency: float,
    n_samples: int,
    q_limits=None,
    qd_max=None,
    tau_max=None,
    penalty: float = 1e3,
    steps: int = 200,
    learning_rate: float = 0.02,
):
    """Fourier excitation (:func:`rbx.identification.fourier_trajectory`) maximising
    D-optimality of the base parameters within limits (optax Adam).

    Loss = −log det(Y_bᵀ Y_b / T)/r + μ Σ relu(v)² / T over the T = ``n_samples``
    samples of one period 1/``base_frequency``, with the relative violations v of
    the position limits ((q − q_max)/half-range), |q̇|/q̇_max − 1 and |τ|/τ_max − 1
    (τ from ``params``). Limits default to ``robot.limits`` (must be finite).
    The penalty leaves a small excess; the optimised harmonics (a, b) are then
    scaled by the largest factor in [0, 1] (bisection) that meets every limit, so
    the result lies within the limits at its samples. ``steps = 0`` only scales
    ``init`` into the limits.

    Returns:
        ``(coefficients, loss_history)``.
    """
    c = _coefficients(init)
    dt = c.a.dtype
    lims = _limits(robot, q_limits, qd_max, tau_max, dt)
    idx = tuple(int(i) for i in basis.independent)
    f, T = float(base_frequency), int(n_samples)
    hist = jnp.zeros(0, dt)
    if steps > 0:
        c, hist = _adam(
            robot, params, idx, c, lims, f, T, int(steps), float(learning_rate), float(penalty)
        )

    def violation(alpha):
        return float(_score(robot, params, idx, c, jnp.asarray(alpha, dt), lims, f, T)[1])

    if violation(1.0) > 0:  # the penalty leaves a small excess: shrink to fit
        if violation(0.0) > 0:
            raise ValueError("the mean posture q0 of the design already violates the limits")
        lo_a, hi_a = 0.0, 1.0
        for _ in range(40):
            mid = 0.5 * (lo_a + hi_a)
            lo_a, hi_a = (mid, hi_a) if violation(mid) <= 0 else (lo_a, mid)
        c = c._replace(a=lo_a * c.a, b=lo_a * c.b)
    return c, hist
