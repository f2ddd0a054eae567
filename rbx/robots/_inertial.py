"""The inertial parameters of a robot's bodies and their physically consistent
parameterisation.

**Inertial parameters.** Each moving body b (``robot.bodies[1:]``, links merged
by fixed joints) has ten, in its own frame and Pinocchio's order
(``Inertia.toDynamicParameters``),

    π_b = [m, h_x, h_y, h_z, I_xx, I_xy, I_yy, I_xz, I_yz, I_zz]

with h = m c the first moment [kg·m] and I the rotational inertia about the
body-frame origin [kg·m²]. Each moving joint j adds its viscous damping d_j,
Coulomb friction f_j and armature a_j. The full vector is

    θ = [π_1, …, π_{B−1}, d, f, a],   P = 10 (B − 1) + 3 n_m entries.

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
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np

from ..core import Array
from ._model import Robot, RobotParams, body_inertias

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
