"""A robot's energies, written once for any tree, and its ``rbx.System``.

With V_b = (ω_b, v_b) the body twist of body b (in its own frame, v_b the
velocity of its origin) and (m_b, h_b = m_b c_b, I_b) its merged inertia about
that origin,

    T = Σ_b ½ V_bᵀ 𝒢_b V_b + ½ Σ_j a_j θ̇_j²
      = Σ_b ½ (ω_b·I_b ω_b + 2 ω_b·(h_b × v_b) + m_b v_b·v_b) + ½ Σ_j a_j θ̇_j²
    V = −g · Σ_b (m_b p_b + R_b h_b) + ½ Σ_j k_j (θ_j − θ_s,j)²

With a floating base (``robot.floating_base``) the base body moves too: its world
twist is X(q_b) v_b (v_b the base velocity in the base frame, Pinocchio's order) and it
enters T and V like every other body; the joints' twists add to it.

(a_j: armature of moving joint j, θ = E q + θ₀ and θ̇ = E q̇; k_j, θ_s,j its
spring's stiffness and rest value, so the springs' part of G is
Eᵀ (k ⊙ (θ − θ_s)), :func:`joint_spring_torque`). The non-conservative force is
viscous damping and Coulomb friction at every moving joint, mapped onto the
coordinates by the mimic matrix: Q = Eᵀ (−d ⊙ θ̇ − f ⊙ sign θ̇).
The rest — M, C, G, forward and inverse dynamics — the engine derives
(``robot.system`` also carries the recursive route to q̈ and τ, see
:mod:`rbx.robots._system`).
"""

from __future__ import annotations

import jax.numpy as jnp

from ..kinematics import free_flyer_rotation
from . import _scalar as s
from . import _spatial as sp
from ._model import Robot, RobotParams, body_inertias


def _joint_rates(robot: Robot, qd):
    return [s.mul(s.const(b.multiplier), qd[b.coordinate]) for b in robot.bodies[1:]]


def split_configuration(robot: Robot, q):
    """(base pose (R ``(3, 3)``, p ``(3,)``) or ``None`` for a fixed base, joint coordinates)."""
    q = jnp.asarray(q)
    if not robot.floating_base:
        return None, q
    return (free_flyer_rotation(q[:7]), q[:3]), q[7:]


def split_velocity(robot: Robot, v):
    """(base velocity (ν, ω) ``(6,)`` or ``None`` for a fixed base, joint rates)."""
    v = jnp.asarray(v)
    if not robot.floating_base:
        return None, v
    return v[:6], v[6:]


def with_base(robot: Robot, y, base=None):
    """A joint-space vector ``(n_joints,)`` as a velocity-space one ``(n_v,)``: the base part
    (``base``, zeros by default) in front for a floating base."""
    if not robot.floating_base:
        return y
    base = jnp.zeros(6, y.dtype) if base is None else base.astype(y.dtype)
    return jnp.concatenate([base, y])


def _frames(robot: Robot, q):
    """World rotation R_b ``(3, 3)``, origin p_b ``(3,)`` and joint axis a_b of every body
    (index 0: the base, axis None), by :func:`rbx.robots._spatial.child_frame`.

    Written with small array operations (not scalars): the Lagrangian path is
    differentiated twice by the engine, and a compact graph keeps that cheap
    to compile.
    """
    t = robot.topology
    dt = jnp.result_type(q)
    base, q = split_configuration(robot, q)
    if base is None:
        R, p, axis = [jnp.eye(3, dtype=dt)], [jnp.zeros(3, dt)], [None]
    else:
        R, p, axis = [base[0]], [base[1]], [None]
    for i in range(t.n_moving):
        par = t.parent[i + 1]
        th = float(t.multiplier[i]) * q[t.coordinate[i]] + float(t.offset[i])
        Rb, pb, aw = sp.child_frame(
            R[par],
            p[par],
            t.origin_rotation[i],
            t.origin_position[i],
            t.axis[i],
            th,
            t.revolute[i],
        )
        R.append(Rb)
        p.append(pb)
        axis.append(aw)
    return R, p, axis


def kinetic_energy(robot: Robot, params: RobotParams, q, qd):
    """T(q, q̇) [J] from the link twists (see module docstring)."""
    R, p, axis = _frames(robot, q)
    mass, h, I = body_inertias(robot, params)
    dt = jnp.result_type(q, qd)
    vb, qd = split_velocity(robot, qd)

    def body_energy(b, Vb):  # 2 T of body b from its body twist
        wb, vb = Vb[:3], Vb[3:]
        return wb @ (I[b] @ wb) + 2.0 * wb @ jnp.cross(h[b], vb) + mass[b] * (vb @ vb)

    if vb is None:
        W = [jnp.zeros(6, dt)]  # world twists (ω, v at the world origin)
        T = jnp.zeros((), dt)
    else:
        Vb = jnp.concatenate([vb[3:], vb[:3]]).astype(dt)
        W = [sp.from_body(R[0], p[0], Vb)]
        T = body_energy(0, Vb)
    rates = []
    t = robot.topology
    for i in range(t.n_moving):
        b = i + 1
        rate = float(t.multiplier[i]) * qd[t.coordinate[i]]
        rates.append(rate)
        W.append(W[t.parent[b]] + rate * sp.screw(p[b], axis[b], t.revolute[i]))
        T = T + body_energy(b, sp.to_body(R[b], p[b], W[b]))
    if rates:
        T = T + jnp.sum(params.armature * jnp.stack(rates) ** 2)
    return 0.5 * T


def potential_energy(robot: Robot, params: RobotParams, q):
    """V(q) = −g · Σ_b (m_b p_b + R_b h_b) + ½ Σ_j k_j (θ_j − θ_s,j)² [J]."""
    R, p, _ = _frames(robot, q)
    mass, h, _ = body_inertias(robot, params)
    start = 0 if robot.floating_base else 1
    first = sum(mass[b] * p[b] + R[b] @ h[b] for b in range(start, len(robot.bodies)))
    stretch = joint_values(robot, q) - params.spring_reference
    return -params.gravity @ first + 0.5 * jnp.sum(params.stiffness * stretch**2)


def joint_values(robot: Robot, q):
    """θ = E q + θ₀ of every moving joint, shape ``(n_m,)`` [rad or m] (q: the robot's
    whole configuration)."""
    _, q = split_configuration(robot, q)
    t = robot.topology
    return q[t.coordinate] * jnp.asarray(t.multiplier, q.dtype) + jnp.asarray(t.offset, q.dtype)


def to_coordinates(robot: Robot, y):
    """Eᵀ y: each moving joint's value ``(n_m,)`` summed onto its coordinate times its
    multiplier, shape ``(n,)``."""
    t = robot.topology
    mult = jnp.asarray(t.multiplier, y.dtype)
    return jnp.zeros(robot.n_joints, y.dtype).at[t.coordinate].add(mult * y)


def joint_spring_torque(robot: Robot, params: RobotParams, q):
    """τ_s = ∂V_s/∂q = Eᵀ (k ⊙ (θ − θ_s)), the torque that holds the joint springs
    (their part of G; the springs push with −τ_s), shape ``(n_v,)`` [N·m or N] (zero on a
    floating base)."""
    q = jnp.asarray(q)
    stretch = params.stiffness * (joint_values(robot, q) - params.spring_reference)
    return with_base(robot, to_coordinates(robot, stretch))


def joint_friction_force(robot: Robot, params: RobotParams, q, qd):
    """Q = Eᵀ (−d ⊙ θ̇ − f ⊙ sign θ̇), shape ``(n_v,)`` [N·m or N] (zero on a floating base)."""
    del q
    _, qd = split_velocity(robot, qd)
    rates = _joint_rates(robot, qd)
    Q = [0.0] * robot.n_joints
    for j, (body, r) in enumerate(zip(robot.bodies[1:], rates, strict=True)):
        tau = -params.damping[j] * r - params.friction[j] * jnp.sign(r)
        Q[body.coordinate] = s.add(Q[body.coordinate], s.mul(s.const(body.multiplier), tau))
    Q = [jnp.asarray(x, jnp.result_type(qd)) * jnp.ones((), qd.dtype) for x in Q]
    return with_base(robot, jnp.stack(Q) if Q else jnp.zeros(0, qd.dtype))
