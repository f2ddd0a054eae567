"""The torque regressor Y(q, q̇, q̈) of a robot, and its base parameters.

θ is the vector of :mod:`rbx.robots._inertial` (ten inertial parameters per moving body,
then the joint terms).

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
"""

from __future__ import annotations

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..core import Array, eager_jit
from . import _spatial as sp
from ._inertial import body_from_inertial, parameter_names
from ._lagrangian import joint_spring_torque
from ._looped import newton_euler_motion
from ._model import Robot, RobotParams, require_fixed_base
from ._recursive import rnea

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


def _body_wrench(pi, V, A):
    """F = 𝕀 A + V ×* 𝕀 V ``(6,)`` in the body frame, for π ``(10,)`` and the body-frame
    twist V and acceleration A ``(6,)`` (𝕀 (ω, v) = (I ω + h × v, m v − h × ω))."""
    m, h, I = body_from_inertial(pi)
    w, v, dw, dv = V[:3], V[3:], A[:3], A[3:]
    Lw = I @ w + jnp.cross(h, v)
    Lv = m * v - jnp.cross(h, w)
    n = I @ dw + jnp.cross(h, dv) + jnp.cross(w, Lw) + jnp.cross(v, Lv)
    f = m * dv - jnp.cross(h, dw) + jnp.cross(w, Lv)
    return jnp.concatenate([n, f])


@eager_jit
def torque_regressor(robot: Robot, params: RobotParams, q, qd, qdd) -> Array:
    """Y(q, q̇, q̈) with τ = Y θ + τ_s (see :func:`motor_torque`; τ_s the joint
    springs' torque, known, not in θ), shape ``(n, P)``.

    From the looped Newton–Euler pass (:mod:`rbx.robots._looped`): the world twists
    V_b and spatial accelerations A_b (A_base = (0, −g)) do not depend on θ, and each
    body's wrench F_b = 𝕀_b A_b + V_b ×* 𝕀_b V_b, in its own frame, is linear in its π_b,
    F_b = Φ_b π_b with Φ_b = ∂F_b/∂π_b ``(6, 10)`` (forward-mode autodiff, exact); the
    joint force of body k is S_k · Σ_{b ⪰ k} F_b over its subtree (F_b taken to world
    coordinates), so

        Y_θ[k, b] = [b ⪰ k] S_k · Φ_b,   Y = Eᵀ [Y_θ | diag(θ̇) | diag(sign θ̇) | diag(θ̈)]

    (the damping, friction and armature columns). Only ``params.gravity`` is used.
    Batch over states with ``jax.vmap``; :func:`stacked_regressor` does it jitted.
    """
    require_fixed_base(robot, "rbx.robots.torque_regressor")
    q = jnp.asarray(q)
    dt = jnp.result_type(q, qd, qdd, params.gravity)
    q, qd, qdd = (jnp.asarray(x, dt) for x in (q, qd, qdd))
    t = robot.topology
    nm = t.n_moving
    R, p, S, V, A = newton_euler_motion(robot, params, q, qd, qdd)
    to_body = jax.vmap(sp.to_body)
    Vb, Ab = to_body(R, p, V), to_body(R, p, A)
    Phi = jax.vmap(jax.jacfwd(_body_wrench), in_axes=(None, 0, 0))(jnp.zeros(10, dt), Vb, Ab)
    Phi = jax.vmap(sp.wrench_to_world)(R, p, Phi)  # (n_m, 6, 10) in world coordinates
    mask = jnp.asarray(t.ancestor_mask, dt)  # [b, k]: body k + 1 is body b + 1 or above it
    Y_theta = jnp.einsum("bk,ki,bij->kbj", mask, S, Phi).reshape(nm, 10 * nm)
    E = jnp.asarray(t.mimic, dt)
    mult = jnp.asarray(t.multiplier, dt)
    rate, acc = qd[t.coordinate] * mult, qdd[t.coordinate] * mult
    joint = jnp.concatenate([jnp.diag(rate), jnp.diag(jnp.sign(rate)), jnp.diag(acc)], 1)
    return E.T @ jnp.concatenate([Y_theta, joint], 1)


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
    require_fixed_base(robot, "rbx.robots.base_parameters")
    params = robot.params if params is None else params
    q, qd, qdd = random_robot_states(robot, n_samples, seed=seed)
    W = stacked_regressor(robot, params, q, qd, qdd)
    if W.dtype != jnp.float64:
        raise ValueError(
            "base_parameters needs float64 (jax.config.update('jax_enable_x64', True)): "
            f"the rank decision at rtol={rtol:g} is below float32's resolution"
        )
    return base_parameters_from_regressor(np.asarray(W), parameter_names(robot), rtol=rtol)
