"""Planar 2R arm of the coursework's Exercise 5, in its own notation.

Gravity is along −y and angles are measured from +x; joint 2 sits at the tip
of link 1 (length l1). Body j has mass m_j, first moment mx_j along its own x
axis (the link) and inertia zz_j about its joint axis. The energies are built
from each body's pose and velocity (the general rigid-body formula, planar
case),

    T_j = ½ m_j |v_Oj|² + ω_j (ms_j × v_Oj)·ẑ + ½ zz_j ω_j²,
    V_j = g (m_j y_Oj + (R_j ms_j)·ŷ),

with v_Oj and ω_j obtained by autodiff of the body poses, so M, C, G are
derived, never hand-written. Body 1 rotates about its fixed origin, so m1
does not enter. The closed forms (for the tests' reference) are

    M = [[zz1 + zz2 + m2 l1² + 2 mx2 l1 c2,  zz2 + mx2 l1 c2], [·, zz2]]
    G = [g (mx1 + m2 l1) c1 + g mx2 c12,  g mx2 c12].

Per-joint viscous damping b and Coulomb friction F_c enter as
Q_nc = −b ⊙ q̇ − F_c ⊙ σ(q̇).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..actuation import coulomb_friction, viscous_friction
from ..core import _trig, param
from ..core.internal import System, coriolis_matrix, gravity_vector, mass_matrix, params_dataclass
from ..identification import Parameterization


@params_dataclass
class Params:
    """2R arm parameters (SI units).

    Attributes:
        l1: length of link 1, joint 1 to joint 2 [m].
        m2: mass of body 2 [kg].
        mx1, mx2: first moments along each link [kg·m].
        zz1, zz2: inertias about each joint axis [kg·m²].
        gravity: g [m/s²] (acting along −y).
        damping: per-joint viscous b, shape ``(2,)`` [N·m·s/rad].
        coulomb_friction: per-joint Coulomb F_c, shape ``(2,)`` [N·m].
        l2: length of link 2, joint 2 to the end effector [m] (kinematics only).
        coulomb_velocity_scale: 0 for exact sign(q̇), > 0 for tanh(q̇/scale).
    """

    l1: float = param(1.0, gt=0, doc="link 1 length, joint 1 to joint 2 [m]")
    m2: float = param(1.0, gt=0, doc="mass of body 2 [kg]")
    mx1: float = param(0.5, doc="first moment of body 1 along link 1 [kg·m]")
    mx2: float = param(0.5, doc="first moment of body 2 along link 2 [kg·m]")
    zz1: float = param(1.0 / 3.0, gt=0, doc="inertia of body 1 about joint 1 [kg·m²]")
    zz2: float = param(1.0 / 3.0, gt=0, doc="inertia of body 2 about joint 2 [kg·m²]")
    gravity: float = param(9.81, ge=0, doc="g along −y [m/s²]")
    damping: tuple[float, float] | jax.Array = param(
        (0.0, 0.0), ge=0, doc="per-joint viscous b [N·m·s/rad]"
    )
    coulomb_friction: tuple[float, float] | jax.Array = param(
        (0.0, 0.0), ge=0, doc="per-joint Coulomb F_c [N·m]"
    )
    l2: float = param(1.0, gt=0, doc="link 2 length, joint 2 to the end effector [m]")
    coulomb_velocity_scale: float = param(
        0.0, ge=0, doc="0: exact sign(q̇); > 0: tanh(q̇/scale) [rad/s]"
    )


def _body_poses(params: Params, q):
    """Pose (x_Oj, y_Oj, θ_j) of each body's frame [m, m, rad], as scalars.

    Scalars rather than stacked arrays keep the derived dynamics one fused loop
    under ``vmap``.
    """
    zero = jnp.zeros_like(q[0])
    O2 = (params.l1 * _trig.cos(q[0]), params.l1 * _trig.sin(q[0]))
    return ((zero, zero, q[0]), (O2[0], O2[1], q[0] + q[1]))


def _inertias(params: Params):
    """(m_j, mx_j, zz_j) per body; body 1 turns about its fixed origin, so m1 drops out."""
    return ((None, params.mx1, params.zz1), (params.m2, params.mx2, params.zz2))


def kinetic_energy(params: Params, q, qd):
    """T = Σ_j ½ m_j |v_Oj|² + ω_j (ms_j × v_Oj) + ½ zz_j ω_j² [J]."""
    poses, twists = jax.jvp(lambda q_: _body_poses(params, q_), (q,), (qd,))
    T = 0.0
    for j, ((_, _, th), (vx, vy, w), (m, mx, zz)) in enumerate(
        zip(poses, twists, _inertias(params), strict=True)
    ):
        rot = 0.5 * zz * w**2
        if j == 0:  # fixed origin: v_O1 = 0
            T = T + rot
            continue
        msx, msy = mx * _trig.cos(th), mx * _trig.sin(th)
        T = T + 0.5 * m * (vx**2 + vy**2) + w * (msx * vy - msy * vx) + rot
    return T


def potential_energy(params: Params, q):
    """V = g Σ_j (m_j y_Oj + (R_j ms_j)_y) [J]."""
    V = 0.0
    for j, ((_, y, th), (m, mx, _)) in enumerate(
        zip(_body_poses(params, q), _inertias(params), strict=True)
    ):
        V = V + mx * _trig.sin(th) + (0.0 if j == 0 else m * y)
    return params.gravity * V


def generalized_force(params: Params, q, qd):
    """Q_nc = −b ⊙ q̇ − F_c ⊙ σ(q̇) [N·m]."""
    del q
    b = jnp.asarray(params.damping, qd.dtype)
    fc = jnp.asarray(params.coulomb_friction, qd.dtype)
    return -viscous_friction(qd, b) - coulomb_friction(
        qd, fc, velocity_scale=params.coulomb_velocity_scale
    )


system = System(
    kinetic_energy=kinetic_energy,
    potential_energy=potential_energy,
    generalized_force=generalized_force,
    n_q=2,
    coordinate_names=("theta1", "theta2"),
    name="planar_2r",
)


# ---------------------------------------------------------------- kinematics


# ------------------------------------------------------ facts the experiments read


def with_damping(params: Params, b) -> Params:
    """The same arm with viscous damping b [N·m·s/rad] on both joints."""
    return params.replace(damping=(b, b))


def hanging_configuration(params: Params):
    """The stable equilibrium q = (−π/2, 0): both links straight down (gravity along −y,
    angles from +x; the centres of mass on the links, mx1 + m2 l1 > 0 and mx2 > 0), shape
    ``(2,)`` [rad]."""
    del params
    return np.array([-np.pi / 2, 0.0])


def check_params(params: Params) -> None:
    """ValueError unless M(q) is positive definite for every q: zz2 (zz1 + m2 l1²) > (mx2 l1)²."""
    p = params
    if p.zz2 * (p.zz1 + p.m2 * p.l1**2) <= (p.mx2 * p.l1) ** 2:
        raise ValueError(
            "zz2 (zz1 + m2 l1²) must exceed (mx2 l1)² for a positive definite mass matrix "
            f"(zz1 = {p.zz1}, zz2 = {p.zz2}, m2 = {p.m2}, mx2 = {p.mx2}, l1 = {p.l1})"
        )


def fk(params: Params, q):
    """End-effector position x = (l1 c1 + l2 c12, l1 s1 + l2 s12) [m], shape ``(2,)``."""
    q12 = q[0] + q[1]
    return jnp.stack(
        [
            params.l1 * _trig.cos(q[0]) + params.l2 * _trig.cos(q12),
            params.l1 * _trig.sin(q[0]) + params.l2 * _trig.sin(q12),
        ]
    )


def points(params: Params, q):
    """Joint 1, joint 2 and the end effector in the plane, shape ``(3, 2)`` [m]:
    (0, 0), l1 (c1, s1) and :func:`fk` (gravity along −y)."""
    q = jnp.asarray(q)
    elbow = params.l1 * jnp.stack([_trig.cos(q[0]), _trig.sin(q[0])])
    return jnp.stack([jnp.zeros_like(elbow), elbow, fk(params, q)])


POINT_NAMES = ("joint 1", "joint 2", "end effector")
"""Names of :func:`points`, in order."""


def jacobian(params: Params, q):
    """End-effector Jacobian J = ∂x/∂q, shape ``(2, 2)``."""
    return jax.jacfwd(fk, argnums=1)(params, q)


def jacobian_dot(params: Params, q, qd):
    """Time derivative J̇ = Σ_k ∂J/∂q_k q̇_k, shape ``(2, 2)``."""
    return jax.jvp(lambda q_: jacobian(params, q_), (q,), (qd,))[1]


class OperationalSpaceDynamics(NamedTuple):
    """F = Λ ẍ + μ ẋ + p at one configuration.

    Attributes:
        Lambda: Λ = J⁻ᵀ M J⁻¹, shape ``(2, 2)`` [kg].
        mu: μ = J⁻ᵀ (C − M J⁻¹ J̇) J⁻¹, shape ``(2, 2)``.
        p: p = J⁻ᵀ G, shape ``(2,)`` [N].
        det_J: det J [m²]; |det J| below ``tol`` means singular.
        singular: whether the configuration is singular (outputs zeroed).
    """

    Lambda: jax.Array
    mu: jax.Array
    p: jax.Array
    det_J: jax.Array
    singular: jax.Array


class SingularConfigurationError(ValueError):
    """Raised when the operational-space dynamics are asked for at a singularity."""


def operational_space_dynamics(params: Params, q, qd, *, tol=1e-9):
    """Operational-space dynamics F = Λ ẍ + μ ẋ + p of the end effector.

        Λ = J⁻ᵀ M J⁻¹,  μ = J⁻ᵀ (C − M J⁻¹ J̇) J⁻¹,  p = J⁻ᵀ G

    J is singular where sin q2 = 0 (arm stretched or folded). Called on
    concrete values at such a configuration this raises
    :class:`SingularConfigurationError`; under ``jit``/``vmap`` it returns
    zeros there with ``singular=True`` (never NaN).

    Args:
        q, qd: joint state, shape ``(2,)``.
        tol: threshold on |det J| [m²].
    """
    J = jacobian(params, q)
    det = J[0, 0] * J[1, 1] - J[0, 1] * J[1, 0]
    singular = jnp.abs(det) < tol
    if not isinstance(singular, jax.core.Tracer) and bool(singular):
        raise SingularConfigurationError(
            f"operational-space dynamics undefined at q={list(map(float, q))}: "
            f"|det J| = {abs(float(det)):.3e} < tol={tol:g} (sin q2 = 0, arm stretched or folded)"
        )
    safe_det = jnp.where(singular, jnp.ones_like(det), det)
    J_inv = jnp.array([[J[1, 1], -J[0, 1]], [-J[1, 0], J[0, 0]]]) / safe_det
    M = mass_matrix(system, params, q)
    C = coriolis_matrix(system, params, q, qd)
    G = gravity_vector(system, params, q)
    Jd = jacobian_dot(params, q, qd)
    Lam = J_inv.T @ M @ J_inv
    mu = J_inv.T @ (C - M @ J_inv @ Jd) @ J_inv
    p = J_inv.T @ G
    zero = jnp.zeros_like
    return OperationalSpaceDynamics(
        Lambda=jnp.where(singular, zero(Lam), Lam),
        mu=jnp.where(singular, zero(mu), mu),
        p=jnp.where(singular, zero(p), p),
        det_J=det,
        singular=singular,
    )


__all__ = [
    "Params",
    "system",
    "fk",
    "jacobian",
    "jacobian_dot",
    "operational_space_dynamics",
    "OperationalSpaceDynamics",
    "SingularConfigurationError",
]


# ------------------------------------------------------ identification


def base_parameters(params) -> dict:
    """The base parameters of ``params``: ZZ1R = zz1 + m2 l1², zz2, MX1R = mx1 + m2 l1, mx2,
    b1, b2, Fc1, Fc2 (SI units)."""
    l1, m2 = float(params.l1), float(params.m2)
    b = np.asarray(params.damping, float)
    fc = np.asarray(params.coulomb_friction, float)
    return dict(
        ZZ1R=float(params.zz1) + m2 * l1**2,
        zz2=float(params.zz2),
        MX1R=float(params.mx1) + m2 * l1,
        mx2=float(params.mx2),
        b1=float(b[0]),
        b2=float(b[1]),
        Fc1=float(fc[0]),
        Fc2=float(fc[1]),
    )


def parameterization(base, *, initial: dict | None = None) -> Parameterization:
    """Base (identifiable) parameters of this arm.

        β = (zz1 + m2 l1², zz2, mx1 + m2 l1, mx2, b1, b2, Fc1, Fc2)

    M and G depend on (zz1, mx1, m2) only through zz1 + m2 l1² and
    mx1 + m2 l1 (l1 known), so m2 is kept at its base value and zz1, mx1 are
    solved from β. Inertias and frictions are positive, first moments free.
    """
    l1 = float(base.l1)
    m2 = float(base.m2)
    names = ("ZZ1R", "zz2", "MX1R", "mx2", "b1", "b2", "Fc1", "Fc2")
    defaults = base_parameters(base)
    for k in ("b1", "b2", "Fc1", "Fc2"):
        defaults[k] = defaults[k] if defaults[k] > 0 else 1e-2
    defaults.update(initial or {})

    def to_params(th):
        return base.replace(
            zz1=th[0] - m2 * l1**2,
            zz2=th[1],
            mx1=th[2] - m2 * l1,
            mx2=th[3],
            damping=th[4:6],
            coulomb_friction=th[6:8],
        )

    positive = (True, True, False, False, True, True, True, True)
    return Parameterization(names, to_params, tuple(float(defaults[n]) for n in names), positive)
